"""The phrase banks (thesis §5.2.2): example phrases per flat instruction and event, and the values.

``phrases/instructions.json`` and ``phrases/events.json`` map a kind to its
label template and phrases; ``{slot}`` in a phrase is filled with a value and
``"$slot"`` / ``"-$slot"`` in the label becomes the same value (negated).
``phrases/values.json`` holds what slots draw from (texts, questions,
topics, distances, angles) and the connection words.

The banks come in editions so that every committed data file stays
reproducible: edition 1 is the three files above; edition 2 adds
``phrases/edition2.json`` (more kinds, phrases and values, merged into
edition 1's) and a German bank, ``phrases/german.json`` (its own kinds; its
value lists replace edition 1's, the numbers are inherited). Edition 3 merges
``phrases/edition3.json`` on edition 2 the same way and ``phrases/german3.json``
on the German bank, and adds *atoms* (short base-form phrases) and *patterns*
(requests whose label is computed from what they draw, ``_patterns.py``).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from importlib import resources
from typing import Any

from ._patterns import COMPUTE
from .exceptions import PhraseBankError

__all__ = [
    "EDITIONS",
    "LATEST_EDITION",
    "PATTERN_SLOTS",
    "SLOTS",
    "Pattern",
    "PhraseBank",
    "PhraseKind",
    "load_phrase_bank",
]

#: Slots a phrase may use.
SLOTS = (
    "location",
    "location2",
    "d1",
    "d2",
    "x",
    "y",
    "deg",
    "hdeg",
    "pitch",
    "yaw",
    "text",
    "question",
    "iq",
    "topic",
    "actions",
    "kw",
)
#: Slots a pattern phrase may use besides :data:`SLOTS` ({a} {b} {c} are atoms, in label order).
PATTERN_SLOTS = (
    "a",
    "b",
    "c",
    "times",
    "list",
    "shape",
    "side",
    "clue",
    "readings",
    "chain",
    "sup",
    "taken",
    "event",
)
#: The editions :func:`load_phrase_bank` knows.
EDITIONS = (1, 2, 3)
#: The edition new data is made from.
LATEST_EDITION = 3
_SLOT = re.compile(r"\{(\w+)\}")
_VALUE_LISTS = (
    "texts",
    "questions",
    "topics",
    "openers",
    "connectors",
    "event_separators",
    "endings",
    "distances_cm",
    "map_cm",
    "turn_degrees",
    "head_degrees",
)


@dataclass(frozen=True)
class PhraseKind:
    """One flat instruction (or instruction pair) or event with its phrases."""

    name: str
    """The key in the bank, e.g. ``drive_named``."""
    label: Any
    """The label template: a list of instructions, or an event."""
    phrases: tuple[str, ...]
    """Example phrases with ``{slot}`` placeholders."""


@dataclass(frozen=True)
class PhraseBank:
    """Every instruction and event kind and the values their slots draw from."""

    instructions: dict[str, PhraseKind]
    """Instruction kinds by name."""
    events: dict[str, PhraseKind]
    """Event kinds by name; their phrases hold an ``{actions}`` slot."""
    values: dict[str, Any]
    """Slot values and connection words (``values.json``); ``language`` names a bank's language."""
    german: PhraseBank | None = None
    """The German bank drawn from for a share of the samples (edition 2 on), or None."""
    atoms: dict[str, PhraseKind] = field(default_factory=dict)
    """Short base-form phrases that patterns combine (edition 3 on)."""
    patterns: dict[str, Pattern] = field(default_factory=dict)
    """Requests whose label is computed from their draws (edition 3 on)."""


@dataclass(frozen=True)
class Pattern:
    """A kind of request whose label a function of ``_patterns.py`` computes from the drawn values."""

    name: str
    """The key in the bank, e.g. ``repeat``."""
    compute: str
    """The name of the function that fills a phrase and computes its label."""
    phrases: tuple[str, ...]
    """Example phrases with ``{slot}`` placeholders (:data:`SLOTS` and :data:`PATTERN_SLOTS`)."""
    options: dict[str, Any]
    """The pattern's other fields (e.g. ``order``, ``shapes``), read by its function."""


def load_phrase_bank(edition: int = LATEST_EDITION) -> PhraseBank:
    """The packaged banks of ``edition``, checked (unknown slots, empty lists, no ``{actions}``)."""
    if edition not in EDITIONS:
        raise PhraseBankError(f"unknown phrase bank edition {edition!r}; known: {EDITIONS}", edition=edition)
    instructions, events, values = _read("instructions.json"), _read("events.json"), _read("values.json")
    german, atoms, patterns = None, {}, {}
    if edition >= 2:
        instructions, events, values = _merged(instructions, events, values, "edition2.json")
        de = _read("german.json")
        de_instructions, de_events, de_values = (
            de.get("instructions", {}),
            de.get("events", {}),
            de.get("values", {}),
        )
        if edition >= 3:
            instructions, events, values = _merged(instructions, events, values, "edition3.json")
            de_instructions, de_events, de_values = _merged(
                de_instructions, de_events, de_values, "german3.json"
            )
            extra = _read("edition3.json")
            atoms, patterns = _kinds(extra.get("atoms", {}), "atoms"), _patterns(extra.get("patterns", {}))
        german = _bank(de_instructions, de_events, {**values, **de_values}, None)
    return _bank(instructions, events, values, german, atoms, patterns)


def _merged(instructions: dict, events: dict, values: dict[str, Any], file: str) -> tuple[dict, dict, dict]:
    """Edition ``file``'s kinds and values merged into the given ones."""
    extra = _read(file)
    return (
        _merged_kinds(instructions, extra.get("instructions", {}), file),
        _merged_kinds(events, extra.get("events", {}), file),
        _merged_values(values, extra.get("values", {})),
    )


def _bank(
    instructions: dict,
    events: dict,
    values: dict[str, Any],
    german: PhraseBank | None,
    atoms: dict[str, PhraseKind] | None = None,
    patterns: dict[str, Pattern] | None = None,
) -> PhraseBank:
    kinds = _kinds(instructions, "instructions"), _kinds(events, "events")
    if not kinds[0] or not kinds[1]:
        raise PhraseBankError(
            "a phrase bank needs instruction and event kinds", language=values.get("language")
        )
    for kind in kinds[1].values():
        missing = [p for p in kind.phrases if "{actions}" not in p]
        if missing:
            raise PhraseBankError(f"event phrases without {{actions}}: {missing[:3]}", kind=kind.name)
    absent = [name for name in _VALUE_LISTS if not values.get(name)]
    if absent:
        raise PhraseBankError(f"values lack non-empty lists {absent}", missing=absent)
    return PhraseBank(*kinds, values, german, atoms or {}, patterns or {})


def _merged_kinds(base: dict[str, Any], extra: dict[str, Any], file: str) -> dict[str, Any]:
    """``base`` with ``extra``'s kinds added; a kind in both keeps its label and gains the phrases."""
    merged = dict(base)
    for name, entry in extra.items():
        if name in merged and merged[name].get("label") != entry.get("label"):
            raise PhraseBankError(f"{file}: kind {name!r} changes its label", file=file, kind=name)
        phrases = [*merged.get(name, {}).get("phrases", []), *entry.get("phrases", [])]
        merged[name] = {"label": entry.get("label"), "phrases": phrases}
    return merged


def _merged_values(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    """Lists in both are joined; anything else in ``extra`` is added."""
    merged = dict(base)
    for name, value in extra.items():
        merged[name] = [*base[name], *value] if isinstance(base.get(name), list) else value
    return merged


def _read(name: str) -> dict[str, Any]:
    path = resources.files("txrobot.llm.training").joinpath("phrases", name)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise PhraseBankError(f"cannot read phrase bank {name}: {exc}", file=name) from exc
    if not isinstance(data, dict):
        raise PhraseBankError(f"{name} must hold a JSON object", file=name)
    return data


def _kinds(data: dict[str, Any], file: str) -> dict[str, PhraseKind]:
    kinds = {}
    for name, entry in data.items():
        phrases = tuple(entry.get("phrases") or ())
        if not phrases or "label" not in entry:
            raise PhraseBankError(f"{file}: kind {name!r} needs a label and phrases", file=file, kind=name)
        unknown = {slot for p in phrases for slot in _SLOT.findall(p)} - set(SLOTS)
        if unknown:
            raise PhraseBankError(f"{file}: kind {name!r} uses unknown slots {sorted(unknown)}", kind=name)
        kinds[name] = PhraseKind(name, entry["label"], phrases)
    return kinds


def _patterns(data: dict[str, Any]) -> dict[str, Pattern]:
    patterns = {}
    for name, entry in data.items():
        phrases, compute = tuple(entry.get("phrases") or ()), entry.get("compute")
        if not phrases or compute not in COMPUTE:
            raise PhraseBankError(
                f"pattern {name!r} needs phrases and a known compute, not {compute!r}", kind=name
            )
        unknown = {slot for p in phrases for slot in _SLOT.findall(p)} - set(SLOTS) - set(PATTERN_SLOTS)
        if unknown:
            raise PhraseBankError(f"pattern {name!r} uses unknown slots {sorted(unknown)}", kind=name)
        options = {key: value for key, value in entry.items() if key not in ("phrases", "compute")}
        patterns[name] = Pattern(name, compute, phrases, options)
    return patterns
