"""Random training prompts from the phrase banks (thesis §5.2.2).

A sample is one to three direct phrases joined by connection words, and/or
one or two event clauses ("when ..., {actions}") with one or more phrases
each. The label is built from the same draws, so text and label always
agree; the human-readable text is :func:`~txrobot.llm.sentences.describe`.
From edition 3 a share of the samples is one *pattern* (``_patterns.py``):
a kind of request whose label is computed from its draws (repeat N times,
sorted words, shapes, parallel branches, ...), sometimes inside an event.
Each phrase-bank edition has its settings (:data:`EDITION_SETTINGS`); a
setting's neutral value draws nothing, so older editions' data is unchanged.
"""

from __future__ import annotations

import random
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from txrobot.shared.locations import DEFAULT_LOCATIONS

from ..sentences import describe
from ..vocabulary import Response
from ._patterns import compute
from .phrasebank import PhraseBank, PhraseKind

__all__ = ["EDITION_SETTINGS", "GeneratorSettings", "Sample", "draw_sample"]

_SLOT = re.compile(r"\{(\w+)\}")
_JOINERS = (" and ", " and then ", ", then ")
_LOCATIONS = sorted(DEFAULT_LOCATIONS)
# the phrase kinds a LoomoBadUserResponseReceived event needs before it (a wait for an answer)
_WAITS = ("ask_yes", "ask_no", "wait_yes", "wait_no", "ask_whether_yes", "ask_whether_no")
_POLITE = ("please", "bitte")


@dataclass(frozen=True)
class GeneratorSettings:
    """How samples are put together."""

    max_direct: int = 3
    """Most direct phrases in one sample."""
    max_events: int = 2
    """Most event clauses in one sample."""
    event_share: float = 0.45
    """Probability that a sample has event clauses."""
    direct_with_events: float = 0.55
    """Probability that a sample with events also has direct phrases."""
    length_decay: float = 0.5
    """How much less likely each further direct phrase or event clause is (0.5: half as likely)."""
    max_event_actions: int = 2
    """Most phrases in one event clause."""
    german_share: float = 0.0
    """Probability that a sample is drawn from the bank's German bank (0: never; no draw is made)."""
    pattern_share: float = 0.0
    """Probability that an English sample is one pattern of the bank (0: never; no draw is made)."""
    pattern_event_share: float = 0.25
    """Probability that a pattern that allows it (``eventable``) is put inside an event clause."""
    strict_politeness: bool = False
    """Openers and endings never repeat a "please" / "bitte" the text has (edition 3 on; edition 1-2:
    only endings, and only "please", as their data was made)."""

    def __post_init__(self) -> None:
        for name, value, ok in (
            ("max_direct", self.max_direct, self.max_direct >= 1),
            ("max_events", self.max_events, self.max_events >= 1),
            ("max_event_actions", self.max_event_actions, self.max_event_actions >= 1),
            ("length_decay", self.length_decay, 0 < self.length_decay <= 1),
            ("event_share", self.event_share, 0 <= self.event_share <= 1),
            ("direct_with_events", self.direct_with_events, 0 <= self.direct_with_events <= 1),
            ("german_share", self.german_share, 0 <= self.german_share <= 1),
            ("pattern_share", self.pattern_share, 0 <= self.pattern_share <= 1),
            ("pattern_event_share", self.pattern_event_share, 0 <= self.pattern_event_share <= 1),
        ):
            if not ok:
                raise ValueError(f"GeneratorSettings.{name} is out of range: {value!r}")


@dataclass(frozen=True)
class Sample:
    """One training example: the request, its label and the sentences the user would see."""

    prompt: str
    """The request text."""
    label: Response
    """The wanted answer."""
    human: tuple[str, ...]
    """The human-readable sentences of the label."""

    def to_json(self) -> dict[str, Any]:
        """The JSON object of the sample's line."""
        return {"prompt": self.prompt, "label": self.label.model_dump(mode="json"), "human": list(self.human)}


#: The settings data of each phrase-bank edition is drawn with.
EDITION_SETTINGS = {
    1: GeneratorSettings(),
    2: GeneratorSettings(length_decay=0.7, max_event_actions=3, german_share=0.12),
    # about half new kinds (patterns, and the new phrase kinds among the rest), the rest as edition 2 draws
    3: GeneratorSettings(
        length_decay=0.7, max_event_actions=3, german_share=0.15, pattern_share=0.5, strict_politeness=True
    ),
}


def draw_sample(bank: PhraseBank, rng: random.Random, settings: GeneratorSettings | None = None) -> Sample:
    """One random sample."""
    settings = settings or GeneratorSettings()
    if settings.german_share and bank.german is not None and rng.random() < settings.german_share:
        bank = bank.german
    if settings.pattern_share and bank.patterns and rng.random() < settings.pattern_share:
        return _pattern_sample(bank, rng, settings)
    has_events = rng.random() < settings.event_share
    wants_direct = not has_events or rng.random() < settings.direct_with_events
    n_direct = _count(rng, settings.max_direct, settings.length_decay) if wants_direct else 0
    direct = [_draw_kind(bank.instructions, rng) for _ in range(n_direct)]
    direct_texts, direct_label = (
        zip(*(_fill(kind, bank, rng) for kind in direct), strict=True) if direct else ((), ())
    )
    clauses, entries = [], []
    if direct:
        entries.append({"Direct": {"instructions": [i for part in direct_label for i in part]}})
    waits = any(kind.name in _WAITS for kind in direct)
    for _ in range(_count(rng, settings.max_events, settings.length_decay) if has_events else 0):
        text, entry = _event_clause(bank, rng, settings.max_event_actions, allow_bad_response=waits)
        clauses.append(text)
        entries.append(entry)
    prompt = _sentence(bank, rng, list(direct_texts), clauses, strict=settings.strict_politeness)
    label = Response.model_validate(entries)
    return Sample(prompt, label, tuple(describe(label)))


def _pattern_sample(bank: PhraseBank, rng: random.Random, settings: GeneratorSettings) -> Sample:
    """One pattern of the bank, filled; a single-entry one sometimes inside an event clause."""
    names = list(bank.patterns)
    pattern = bank.patterns[
        rng.choices(names, weights=[bank.patterns[n].options.get("weight", 1) for n in names])[0]
    ]
    draws = _Draws(rng, bank)
    text, entries = compute(pattern, draws)
    if pattern.options.get("eventable") and len(entries) == 1 and rng.random() < settings.pattern_event_share:
        text, event = draws.event(text)
        entries = [{"EventBased": {"event": event, "instructions": entries[0]["Direct"]["instructions"]}}]
    label = Response.model_validate(entries)
    # a pattern whose text is no request ("the kitchen is warmer than ...") is only addressed ("Loomo, ...")
    vocative = pattern.options.get("imperative", True) is False
    return Sample(
        _sentence(bank, rng, [text], [], strict=True, vocative=vocative), label, tuple(describe(label))
    )


@dataclass(frozen=True)
class _Draws:
    """The generator's side of :class:`~._patterns.Draws`."""

    rng: random.Random
    bank: PhraseBank

    def atom(self, names: Sequence[str]) -> tuple[str, list[Any]]:
        return _fill(self.bank.atoms[self.rng.choice(list(names))], self.bank, self.rng)

    def values(self) -> dict[str, tuple[str, Any]]:
        return _values(self.bank, self.rng)

    def distance(self, cm: int) -> str:
        return (_distance_de if self.bank.values.get("language") == "de" else _distance)(cm, self.rng)

    def event(self, actions: str) -> tuple[str, Any]:
        event = _draw_kind(self.bank.events, self.rng, ("bad_response",))
        values = _values(self.bank, self.rng)
        text = (
            self.rng.choice(event.phrases)
            .replace("{actions}", actions)
            .replace("{topic}", values["topic"][0])
        )
        return text, _resolve(event.label, values)


def _count(rng: random.Random, most: int, decay: float) -> int:
    """1..most, each one ``decay`` times as likely as the one before (short requests are the norm)."""
    weights = [decay**n for n in range(most)]
    return rng.choices(range(1, most + 1), weights=weights)[0]


def _draw_kind(kinds: dict[str, PhraseKind], rng: random.Random, exclude: tuple[str, ...] = ()) -> PhraseKind:
    names = [name for name in kinds if name not in exclude]
    return kinds[rng.choice(names)]


def _event_clause(
    bank: PhraseBank, rng: random.Random, most_actions: int, *, allow_bad_response: bool
) -> tuple[str, dict]:
    exclude = () if allow_bad_response else ("bad_response",)
    event = _draw_kind(bank.events, rng, exclude)
    kinds = [_draw_kind(bank.instructions, rng, _WAITS) for _ in range(rng.randint(1, most_actions))]
    parts = [_fill(kind, bank, rng) for kind in kinds]
    actions = rng.choice(bank.values.get("action_joiners", _JOINERS)).join(text for text, _ in parts)
    values = _values(bank, rng)
    phrase = rng.choice(event.phrases)
    text = phrase.replace("{actions}", actions).replace("{topic}", values["topic"][0])
    label = _resolve(event.label, values)
    instructions = [i for _, part in parts for i in part]
    return text, {"EventBased": {"event": label, "instructions": instructions}}


def _sentence(
    bank: PhraseBank,
    rng: random.Random,
    direct: list[str],
    clauses: list[str],
    *,
    strict: bool = False,
    vocative: bool = False,
) -> str:
    words = bank.values
    sentences = []
    said = " ".join([*direct, *clauses]).lower()
    openers = [o for o in words["openers"] if not _polite_twice(o, said)] if strict else words["openers"]
    if vocative:
        openers = [o for o in openers if re.fullmatch(r"((hey |hi |okay |hallo )?loomo, )?", o.lower())]
    if direct:
        chain = direct[0]
        for part in direct[1:]:
            chain += rng.choice(words["connectors"]) + part
        sentences.append(rng.choice(openers) + chain)
    elif clauses:
        clauses[0] = rng.choice(openers) + clauses[0]
    sentences.extend(clauses)
    text = sentences[0]
    for clause in sentences[1:]:
        separator = rng.choice(words["event_separators"])
        text += separator + (_capital(clause) if separator.rstrip().endswith(".") else clause)
    if strict:
        endings = [e for e in words["endings"] if not _polite_twice(e, text.lower())]
    else:  # editions 1-2, as their data was made
        endings = [e for e in words["endings"] if "please" not in e or "please" not in text.lower()]
    return _capital(text) + rng.choice(endings)


def _polite_twice(addition: str, text: str) -> bool:
    """Whether ``addition`` says a "please" / "bitte" that ``text`` already says."""
    return any(word in addition.lower() and word in text for word in _POLITE)


def _capital(text: str) -> str:
    return text[:1].upper() + text[1:]


def _fill(kind: PhraseKind, bank: PhraseBank, rng: random.Random) -> tuple[str, list[Any]]:
    """A phrase of ``kind`` with drawn values, and its label instructions."""
    values = _values(bank, rng)
    phrase = rng.choice(kind.phrases)
    for slot in ("location", "location2"):
        if slot in values and re.fullmatch(r"T\d+", values[slot][0]):
            phrase = phrase.replace(f"the {{{slot}}}", f"{{{slot}}}")  # "go to T1", not "the T1"
    text = _SLOT.sub(lambda m: values[m.group(1)][0] if m.group(1) in values else m.group(0), phrase)
    return text, _resolve(kind.label, values)


def _values(bank: PhraseBank, rng: random.Random) -> dict[str, tuple[str, Any]]:
    """Every slot's (text, label value) for one phrase."""
    v = bank.values
    german = v.get("language") == "de"
    distance, degrees = (_distance_de, _degrees_de) if german else (_distance, _degrees)
    d1, d2 = rng.choice(v["distances_cm"]), rng.choice(v["distances_cm"])
    x, y = rng.choice(v["map_cm"]), rng.choice(v["map_cm"])
    deg, hdeg = rng.choice(v["turn_degrees"]), rng.choice(v["head_degrees"])
    pitch, yaw = rng.randint(-6, 6) * 5, rng.randint(-12, 12) * 5
    text = rng.choice(v["texts"])
    location = tuple(rng.choice(v["locations"])) if "locations" in v else (rng.choice(_LOCATIONS), None)
    values = {
        "location": location,
        "d1": (distance(d1, rng), d1),
        "d2": (distance(d2, rng), d2),
        "x": (str(x), x),
        "y": (str(y), y),
        "deg": (degrees(deg, rng), deg),
        "hdeg": (degrees(hdeg, rng), hdeg),
        "pitch": (str(pitch), pitch),
        "yaw": (str(yaw), yaw),
        "text": (text, text),
        "question": (rng.choice(v["questions"]), None),
        "topic": (rng.choice(v["topics"]), None),
    }
    if "indirect_questions" in v:  # edition 2 on: later slots, so edition 1's draws stay as they were
        values["iq"] = tuple(rng.choice(v["indirect_questions"]))
        values["location2"] = (rng.choice([n for n in _LOCATIONS if n not in location]), None)
    if "keywords" in v:  # edition 3 on, likewise
        keyword = rng.choice(v["keywords"])
        values["kw"] = (keyword, keyword)
    return values


def _resolve(template: Any, values: dict[str, tuple[str, Any]]) -> Any:
    """The label template with ``$slot`` replaced by the slot's value (``-$slot`` negated)."""
    if isinstance(template, list):
        return [_resolve(item, values) for item in template]
    if isinstance(template, dict):
        return {key: _resolve(item, values) for key, item in template.items()}
    if isinstance(template, str) and "$" in template:
        negate, name = template.startswith("-"), template.lstrip("-$")
        text, number = values[name]
        value = number if number is not None else text
        return -value if negate else value
    return template


def _distance(cm: int, rng: random.Random) -> str:
    options = [f"{cm} cm", f"{cm} centimetres", f"{cm} centimeters"]
    if cm % 100 == 0:
        metres = cm // 100
        options += [f"{metres} m", f"{metres} metre" + ("s" if metres > 1 else "")]
        if metres == 1:
            options += ["one metre", "a meter"]
    if cm == 50:
        options.append("half a metre")
    return rng.choice(options)


def _degrees(degrees: int, rng: random.Random) -> str:
    return rng.choice((f"{degrees} degrees", f"{degrees}°", f"{degrees} deg", f"{degrees} degrees"))


def _distance_de(cm: int, rng: random.Random) -> str:
    options = [f"{cm} cm", f"{cm} Zentimeter"]
    if cm % 100 == 0:
        options += [f"{cm // 100} Meter", f"{cm // 100} m"] + (["einen Meter"] if cm == 100 else [])
    if cm == 50:
        options.append("einen halben Meter")
    return rng.choice(options)


def _degrees_de(degrees: int, rng: random.Random) -> str:
    return rng.choice((f"{degrees} Grad", f"{degrees}°", f"{degrees} Grad"))
