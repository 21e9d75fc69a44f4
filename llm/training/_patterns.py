"""The computed kinds of request of phrase-bank edition 3: a function per ``compute`` name in its bank.

Each function fills one phrase of its pattern and returns the text and the
label's entries (JSON dicts). ``{a}`` ``{b}`` ``{c}`` are atoms (short
base-form phrases of the bank); a label holds them in letter order whatever
order the text names them in ("{b}, but {a} first" → a, b). Several Direct
entries run in parallel (``vocabulary.Direct``), so parallel requests and
two responses get one Direct entry per branch, sequences one entry.
"""

from __future__ import annotations

import random
import re
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, Protocol

from txrobot.shared.locations import DEFAULT_LOCATIONS

if TYPE_CHECKING:  # phrasebank checks pattern names against COMPUTE, so it imports this module
    from .phrasebank import Pattern, PhraseBank

__all__ = ["COMPUTE", "Draws", "compute"]

_LETTERS = re.compile(r"\{([abc])\}")
_ROOMS = sorted(name for name in DEFAULT_LOCATIONS if not re.fullmatch(r"T\d+", name))
_TABLES = sorted(name for name in DEFAULT_LOCATIONS if re.fullmatch(r"T\d+", name))
_ORDERS: dict[str, tuple[Callable[[Any], Any], bool]] = {
    "alpha": (lambda w: str(w).casefold(), False),
    "reverse": (lambda w: str(w).casefold(), True),
    "length": (lambda w: w if isinstance(w, int) else len(w), False),
    "length_desc": (lambda w: w if isinstance(w, int) else len(w), True),
}
Entries = list[dict[str, Any]]


class Draws(Protocol):
    """What a pattern draws from: the generator's random source, atoms, slot values and events."""

    rng: random.Random
    bank: PhraseBank

    def atom(self, names: Sequence[str]) -> tuple[str, list[Any]]:
        """A filled phrase of one of the atoms ``names`` and its instructions."""

    def values(self) -> dict[str, tuple[str, Any]]:
        """Every slot's (text, label value), as an instruction phrase draws them."""

    def distance(self, cm: int) -> str:
        """``cm`` written as a request would write it."""

    def event(self, actions: str) -> tuple[str, Any]:
        """An event phrase around ``actions`` (never a bad response) and the event's label."""


def compute(pattern: Pattern, draws: Draws) -> tuple[str, Entries]:
    """One phrase of ``pattern`` filled, and the label's entries."""
    return COMPUTE[pattern.compute](pattern, draws, draws.rng.choice(pattern.phrases))


def _repeat(pattern: Pattern, draws: Draws, phrase: str) -> tuple[str, Entries]:
    n = pattern.options.get("n", 2)
    slots = {}
    if "{times}" in phrase:
        times = draws.bank.values["times"]
        key = draws.rng.choice(sorted(times))
        n, slots["times"] = int(key), draws.rng.choice(times[key])
    text, atoms = _atoms(phrase, draws, slots, pool=pattern.options.get("atoms"))
    return text, [_direct([i for _ in range(n) for part in atoms for i in part])]


def _sequence(pattern: Pattern, draws: Draws, phrase: str) -> tuple[str, Entries]:
    text, atoms = _atoms(phrase, draws, {})
    return text, [_direct([i for part in atoms for i in part])]


def _parallel(pattern: Pattern, draws: Draws, phrase: str) -> tuple[str, Entries]:
    groups = pattern.options.get("groups")
    letters = _LETTERS.findall(phrase)
    picks = draws.rng.sample(groups, len(set(letters))) if groups else None
    text, branches = _atoms(phrase, draws, {}, groups=picks, chain=pattern.options.get("chain", 1))
    return text, [_direct(branch) for branch in branches]


def _sorted(pattern: Pattern, draws: Draws, phrase: str) -> tuple[str, Entries]:
    rng, options = draws.rng, pattern.options
    key, reverse = _ORDERS[options["order"]]
    kind = options["items"]
    if kind == "words":
        items = _distinct_by(rng, rng.choice(draws.bank.values["sort_words"]), key, rng.randint(3, 4))
    elif kind == "angles":
        items = _distinct_by(rng, [d for d in draws.bank.values["turn_degrees"] if d <= 180], key, 3)
    else:
        items = rng.sample(
            _ROOMS if kind == "places" else _TABLES, rng.randint(3, 3 if kind == "tables" else 4)
        )
    ordered = sorted(items, key=key, reverse=reverse)
    listing = _listing(rng, [_with_article(rng, i) if kind == "places" else str(i) for i in items])
    text = phrase.replace("{list}", listing + (" degrees" if kind == "angles" else ""))
    if kind == "words":
        take = {"first": ordered[:1], "last": ordered[-1:]}.get(options.get("take", ""), ordered)
        return text, [_direct([{"LoomoSpeaks": ", ".join(take)}])]
    if kind == "angles":
        return text, [_direct([{"LoomoRotates": options.get("sign", 1) * a} for a in ordered])]
    return text, [_direct([_drive(name) for name in ordered])]


def _keyword(pattern: Pattern, draws: Draws, phrase: str) -> tuple[str, Entries]:
    values = draws.values()
    location = values["location"][1] or values["location"][0]
    spoken = pattern.options["speak"].format(kw=values["kw"][0], text=values["text"][0], location=location)
    text, atoms = _atoms(_slots(phrase, values), draws, {})
    first = [_drive(location)] if "{location}" in phrase else []
    return text, [_direct([*first, *(i for part in atoms for i in part), {"LoomoSpeaks": spoken}])]


def _polygon(pattern: Pattern, draws: Draws, phrase: str) -> tuple[str, Entries]:
    rng, options = draws.rng, pattern.options
    shape = rng.choice(sorted(options["shapes"]))
    side = rng.choice(sorted(options["turns"]))
    corners, sign = options["shapes"][shape], options["turns"][side]
    d1, d2 = rng.sample([d for d in draws.bank.values["distances_cm"] if 50 <= d <= 300], 2)
    sides = [d1, d2] * 2 if "{d2}" in phrase else [d1] * corners
    angle = sign * 360 // len(sides)
    text = _fill(phrase, {"shape": shape, "side": side, "d1": draws.distance(d1), "d2": draws.distance(d2)})
    steps = [s for d in sides for s in ({"LoomoDrivesTo": {"LocalCoordinateInCm": {"x": d, "y": 0}}},
                                         {"LoomoRotates": angle})]  # fmt: skip
    return text, [_direct(steps)]


def _place_clue(pattern: Pattern, draws: Draws, phrase: str) -> tuple[str, Entries]:
    clues = draws.bank.values["place_clues"]
    place = draws.rng.choice(sorted(clues))
    text, atoms = _atoms(phrase, draws, {"clue": draws.rng.choice(clues[place])})
    return text, [_direct([_drive(place), *(i for part in atoms for i in part)])]


def _extreme_place(pattern: Pattern, draws: Draws, phrase: str) -> tuple[str, Entries]:
    rng = draws.rng
    measure = rng.choice(draws.bank.values["measures"])
    sup = rng.choice(("max", "min"))
    if "{chain}" in phrase:  # p1 > p2 > p3
        rooms = rng.sample(_ROOMS, 3)
        more = measure["more"]
        chain = f"the {rooms[0]} is {more} than the {rooms[1]}, which is {more} than the {rooms[2]}"
        target, slots = rooms[0] if sup == "max" else rooms[2], {"chain": chain}
    else:
        rooms = rng.sample(_ROOMS, rng.randint(2, 4))
        readings = dict(
            zip(rooms, rng.sample(range(measure["low"], measure["high"] + 1), len(rooms)), strict=True)
        )
        target = (max if sup == "max" else min)(readings, key=readings.__getitem__)
        parts = [f"{_with_article(rng, room)} {value}{measure['unit']}" for room, value in readings.items()]
        slots = {"readings": f"{measure['noun']}: " + ", ".join(parts)}
    text, atoms = _atoms(phrase, draws, {**slots, "sup": measure[sup]})
    return text, [_direct([_drive(target), *(i for part in atoms for i in part)])]


def _free_table(pattern: Pattern, draws: Draws, phrase: str) -> tuple[str, Entries]:
    free = draws.rng.choice(_TABLES)
    taken = " and ".join(t for t in _TABLES if t != free)
    text, atoms = _atoms(phrase, draws, {"taken": taken})
    return text, [_direct([_drive(free), *(i for part in atoms for i in part)])]


def _event_then_direct(pattern: Pattern, draws: Draws, phrase: str) -> tuple[str, Entries]:
    actions, instructions = draws.atom(sorted(draws.bank.atoms))
    clause, event = draws.event(actions)
    text, atoms = _atoms(phrase, draws, {"event": clause})
    direct = _direct([i for part in atoms for i in part])
    return text, [{"EventBased": {"event": event, "instructions": instructions}}, direct]


def _atoms(
    phrase: str,
    draws: Draws,
    slots: dict[str, str],
    *,
    groups: Sequence[Sequence[str]] | None = None,
    chain: int = 1,
    pool: Sequence[str] | None = None,
) -> tuple[str, list[list[Any]]]:
    """``phrase`` with ``slots`` and atoms (of ``groups[n]`` for the n-th letter, else of ``pool``, else any)
    for its letters; the atoms' instructions in letter order."""
    letters = sorted(set(_LETTERS.findall(phrase)))
    names, parts = pool or sorted(draws.bank.atoms), []
    for n, letter in enumerate(letters):
        chosen = [draws.atom(groups[n] if groups else names) for _ in range(draws.rng.randint(1, chain))]
        slots[letter] = " and then ".join(text for text, _ in chosen)
        parts.append([i for _, part in chosen for i in part])
    return _fill(phrase, slots), parts


def _fill(phrase: str, slots: dict[str, str]) -> str:
    return re.sub(r"\{(\w+)\}", lambda m: slots.get(m.group(1), m.group(0)), phrase)


def _slots(phrase: str, values: dict[str, tuple[str, Any]]) -> str:
    """The bank slots of ``phrase`` filled ("go to T1", not "the T1"); atoms and pattern slots are left."""
    if re.fullmatch(r"T\d+", values["location"][0]):
        phrase = phrase.replace("the {location}", "{location}")
    return _fill(phrase, {name: text for name, (text, _) in values.items()})


def _distinct_by(rng: random.Random, pool: Sequence[Any], key: Callable[[Any], Any], count: int) -> list[Any]:
    """``count`` items of ``pool`` whose sort keys all differ (so the order is unambiguous), shuffled."""
    by_key: dict[Any, list[Any]] = {}
    for item in pool:
        by_key.setdefault(key(item), []).append(item)
    keys = rng.sample(sorted(by_key), min(count, len(by_key)))
    return [rng.choice(by_key[k]) for k in keys]


def _listing(rng: random.Random, items: Sequence[str]) -> str:
    if rng.random() < 0.5:
        return ", ".join(items)
    return ", ".join(items[:-1]) + " and " + items[-1]


def _with_article(rng: random.Random, room: str) -> str:
    return f"the {room}" if rng.random() < 0.6 else room


def _drive(name: str) -> dict[str, Any]:
    return {"LoomoDrivesTo": {"NamedLocation": name}}


def _direct(instructions: list[Any]) -> dict[str, Any]:
    return {"Direct": {"instructions": instructions}}


#: The pattern functions by the ``compute`` name ``edition3.json`` gives them.
COMPUTE: dict[str, Callable[[Pattern, Draws, str], tuple[str, Entries]]] = {
    "repeat": _repeat,
    "sequence": _sequence,
    "parallel": _parallel,
    "sorted": _sorted,
    "keyword": _keyword,
    "polygon": _polygon,
    "place_clue": _place_clue,
    "extreme_place": _extreme_place,
    "free_table": _free_table,
    "event_then_direct": _event_then_direct,
}
