"""The evaluation metric of LLM responses (thesis section 5.1.3), exactly as defined there.

For instructions a, b, instruction lists A = (a_1..a_m), B = (b_1..b_n) and
responses AA = {A_1..A_p}, BB = {B_1..B_q}::

    S(a, b)    = 0 if type(a) != type(b), else by type (1 if the condition holds, else 0):
                 StartingEmergencyStop          1
                 LoomoSetsHeadRotationPitchYaw  |pitch(a) - pitch(b)| <= 50 deg
                                                and |yaw(a) - yaw(b)| <= 50 deg
                                                and sign(pitch(a)) = sign(pitch(b))
                                                and sign(yaw(a)) = sign(yaw(b))
                 LoomoDrivesTo                  ||pos(a) - pos(b)|| <= 0.5 m
                 LoomoRotates                   |rot(a) - rot(b)| <= 50 deg and sign(rot(a)) = sign(rot(b))
                 LoomoWaitsForUserResponse      label(a) = label(b)
                 LoomoSpeaks                    1 - d_DL(w(a), w(b)) / max(|w(a)|, |w(b)|)   (graded)
    C(A, B)    = 1 if both lists are direct or both wait for the same event, else 0
    S'(A, B)   = max over ascending injective partial sigma of (sum_i S(a_i, b_sigma(i)) / m) * min(1, m/n)
               = max_sigma sum_i S(a_i, b_sigma(i)) / max(m, n)
    S(A, B)    = C(A, B) * S'(A, B)
    S(AA, BB)  = max over injective partial tau of (sum_k S(A_k, B_tau(k)) / p) * min(1, p/q)
               = max_tau sum_k S(A_k, B_tau(k)) / max(p, q)

(an unmatched element contributes 0). Both maxima are found in polynomial time
(:mod:`._alignment`): sigma by dynamic programming, tau by a maximum-weight
assignment. Every function is symmetric in its two arguments.

What the thesis leaves implicit (docs/metric.md): speech, location names and
topics compare case-insensitively with whitespace collapsed; named locations
resolve to their map coordinates (``locations``) and then compare like global
coordinates; a name not on the map only matches the same name; a local
coordinate only compares to a local one; sign(0) = 0; angles are not
wrapped; a missing or unparsable prediction scores 0 (:func:`score`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from pydantic import ValidationError
from rapidfuzz.distance import DamerauLevenshtein

from txrobot.shared.locations import DEFAULT_LOCATIONS

from ._alignment import best_ascending_alignment, best_assignment
from .vocabulary import (
    EMERGENCY_STOP,
    Direct,
    Entry,
    EventBased,
    GlobalCoordinateInCm,
    Instruction,
    LocalCoordinateInCm,
    LoomoDrivesTo,
    LoomoRotates,
    LoomoSetsHeadRotationPitchYaw,
    LoomoSpeaks,
    LoomoWaitsForUserResponse,
    NamedLocation,
    Response,
    TopicEvent,
)

__all__ = [
    "ANGLE_TOLERANCE_DEG",
    "DISTANCE_TOLERANCE_CM",
    "Locations",
    "instruction_similarity",
    "list_compatibility",
    "list_similarity",
    "response_similarity",
    "score",
    "sequence_similarity",
]

#: "Within 50 degrees" (inclusive) for head pitch, head yaw and rotations.
ANGLE_TOLERANCE_DEG = 50
#: "Within 0.5 metres" (inclusive) for drive targets, in centimetres.
DISTANCE_TOLERANCE_CM = 50.0

#: Named locations of the map: name -> {"x_cm": ..., "y_cm": ...} (map frame), like ``DEFAULT_LOCATIONS``.
Locations = Mapping[str, Mapping[str, float]]

_INSTRUCTION_TYPES = (
    LoomoDrivesTo,
    LoomoRotates,
    LoomoSetsHeadRotationPitchYaw,
    LoomoSpeaks,
    LoomoWaitsForUserResponse,
)

# Internal form: an instruction becomes a tuple (type, parameters...) with names
# resolved and text normalised once, so that the O(m*n) comparisons are cheap.
_Key = tuple
_Places = dict[str, tuple[float, float]]


def instruction_similarity(
    a: Instruction, b: Instruction, *, locations: Locations = DEFAULT_LOCATIONS
) -> float:
    """S(a, b) in [0, 1]: 0 for different types, else the type's similarity (see the module)."""
    _check_instruction(a, "a")
    _check_instruction(b, "b")
    places = _places(locations)
    return _similarity(_key(a, places), _key(b, places))


def list_compatibility(a: Entry, b: Entry) -> int:
    """C(A, B): 1 if both lists are direct or both wait for the same event, else 0."""
    _check_entry(a, "a")
    _check_entry(b, "b")
    return int(_event(a) == _event(b))


def sequence_similarity(
    a: Sequence[Instruction], b: Sequence[Instruction], *, locations: Locations = DEFAULT_LOCATIONS
) -> float:
    """S'(A, B) in [0, 1]: the best ascending, injective, partial mapping's sum of S / max(m, n)."""
    _check_instructions(a, "a")
    _check_instructions(b, "b")
    places = _places(locations)
    return _sequence(_keys(a, places), _keys(b, places))


def list_similarity(a: Entry, b: Entry, *, locations: Locations = DEFAULT_LOCATIONS) -> float:
    """S(A, B) = C(A, B) * S'(A, B) in [0, 1] for two entries (instruction lists) of responses."""
    _check_entry(a, "a")
    _check_entry(b, "b")
    places = _places(locations)
    return _list(_entry(a, places), _entry(b, places))


def response_similarity(
    prediction: Response, label: Response, *, locations: Locations = DEFAULT_LOCATIONS
) -> float:
    """S(AA, BB) in [0, 1]: the best injective partial mapping of lists, sum S(A_k, B_tau(k)) / max(p, q)."""
    _check_response(prediction, "prediction")
    _check_response(label, "label")
    places = _places(locations)
    return _response([_entry(e, places) for e in prediction.root], [_entry(e, places) for e in label.root])


def score(
    prediction: str | bytes | Response | None, label: Response, *, locations: Locations = DEFAULT_LOCATIONS
) -> float:
    """The similarity of an LLM output to its label; 0 when the output is missing or not a valid response.

    ``prediction`` is the raw JSON text (parsed strictly with
    :meth:`Response.model_validate_json`: no code fences, no trailing prose),
    an already parsed :class:`Response`, or ``None`` (no answer).
    """
    if prediction is not None and not isinstance(prediction, str | bytes | Response):
        raise TypeError(f"prediction must be text, a Response or None, not {type(prediction).__name__}")
    _check_response(label, "label")
    if prediction is None:
        return 0.0
    if not isinstance(prediction, Response):
        try:
            prediction = Response.model_validate_json(prediction)
        except ValidationError:
            return 0.0
    return response_similarity(prediction, label, locations=locations)


# --- validation -------------------------------------------------------------


def _check_instruction(value: object, name: str) -> None:
    if value != EMERGENCY_STOP and not isinstance(value, _INSTRUCTION_TYPES):
        raise TypeError(f"{name} must be an instruction of the vocabulary, not {value!r}")


def _check_instructions(values: object, name: str) -> None:
    if isinstance(values, str | bytes) or not isinstance(values, Sequence):
        raise TypeError(f"{name} must be a sequence of instructions, not {type(values).__name__}")
    if not values:
        raise ValueError(f"{name} is empty; the vocabulary's instruction lists are non-empty")
    for index, value in enumerate(values):
        _check_instruction(value, f"{name}[{index}]")


def _check_entry(value: object, name: str) -> None:
    if not isinstance(value, Direct | EventBased):
        raise TypeError(f"{name} must be a Direct or EventBased entry, not {type(value).__name__}")
    body = value.Direct if isinstance(value, Direct) else value.EventBased
    _check_instructions(body.instructions, f"{name}.instructions")


def _check_response(value: object, name: str) -> None:
    if not isinstance(value, Response):
        raise TypeError(f"{name} must be a Response, not {type(value).__name__}")
    if not value.root:
        raise ValueError(f"{name} is empty; a response has at least one instruction list")
    for index, entry in enumerate(value.root):
        _check_entry(entry, f"{name}[{index}]")


def _places(locations: Locations) -> _Places:
    """Validate the map's named locations and index them by normalised name."""
    if not isinstance(locations, Mapping):
        raise TypeError(f"locations must be a mapping of name to x_cm/y_cm, not {type(locations).__name__}")
    places: _Places = {}
    for name, point in locations.items():
        if not isinstance(name, str) or not isinstance(point, Mapping):
            raise TypeError(f"location {name!r} must map a name to {{'x_cm': ..., 'y_cm': ...}}")
        xy = (point.get("x_cm"), point.get("y_cm"))
        if not all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in xy):
            raise ValueError(f"location {name!r} needs finite numbers x_cm and y_cm, got {dict(point)!r}")
        key = _normalise(name)
        if places.get(key, xy) != xy:
            raise ValueError(f"locations {name!r} and another name normalise to {key!r} at different points")
        places[key] = (float(xy[0]), float(xy[1]))
    return places


# --- the internal form ------------------------------------------------------


def _normalise(text: str) -> str:
    """Case-insensitive, whitespace-collapsed form of speech, location names and topics."""
    return " ".join(text.split()).casefold()


def _key(instruction: Instruction, places: _Places) -> _Key:
    if isinstance(instruction, str):
        return (EMERGENCY_STOP,)
    if isinstance(instruction, LoomoSpeaks):
        return ("LoomoSpeaks", _normalise(instruction.LoomoSpeaks))
    if isinstance(instruction, LoomoRotates):
        return ("LoomoRotates", instruction.LoomoRotates)
    if isinstance(instruction, LoomoSetsHeadRotationPitchYaw):
        head = instruction.LoomoSetsHeadRotationPitchYaw
        return ("LoomoSetsHeadRotationPitchYaw", head.pitch, head.yaw)
    if isinstance(instruction, LoomoWaitsForUserResponse):
        return ("LoomoWaitsForUserResponse", instruction.LoomoWaitsForUserResponse)
    return ("LoomoDrivesTo", *_target(instruction.LoomoDrivesTo, places))


def _target(target: LocalCoordinateInCm | GlobalCoordinateInCm | NamedLocation, places: _Places) -> _Key:
    """(frame, x, y): a named location on the map becomes its global point; an unknown one stays a name."""
    if isinstance(target, LocalCoordinateInCm):
        return ("local", target.LocalCoordinateInCm.x, target.LocalCoordinateInCm.y)
    if isinstance(target, GlobalCoordinateInCm):
        return ("global", target.GlobalCoordinateInCm.x, target.GlobalCoordinateInCm.y)
    name = _normalise(target.NamedLocation)
    return ("global", *places[name]) if name in places else ("name", name, None)


def _keys(instructions: Sequence[Instruction], places: _Places) -> list[_Key]:
    return [_key(i, places) for i in instructions]


def _event(entry: Entry) -> str | tuple[str, str] | None:
    """The list type: None for direct, else the event (a topic by its normalised name)."""
    if isinstance(entry, Direct):
        return None
    event = entry.EventBased.event
    if isinstance(event, TopicEvent):
        return ("Topic", _normalise(event.Topic))
    return event


def _entry(entry: Entry, places: _Places) -> tuple[str | tuple[str, str] | None, list[_Key]]:
    body = entry.Direct if isinstance(entry, Direct) else entry.EventBased
    return _event(entry), _keys(body.instructions, places)


# --- the definitions on the internal form -----------------------------------


def _sign(value: float) -> int:
    return (value > 0) - (value < 0)


def _angle_close(a: int, b: int) -> bool:
    return abs(a - b) <= ANGLE_TOLERANCE_DEG and _sign(a) == _sign(b)


def _speech(a: str, b: str) -> float:
    longer = max(len(a), len(b))
    return 1.0 if longer == 0 else 1.0 - DamerauLevenshtein.distance(a, b) / longer


def _similarity(a: _Key, b: _Key) -> float:
    """S(a, b) on the internal form."""
    kind = a[0]
    if kind != b[0]:
        return 0.0
    if kind == "LoomoSpeaks":
        return _speech(a[1], b[1])
    if kind == "LoomoRotates":
        match = _angle_close(a[1], b[1])
    elif kind == "LoomoSetsHeadRotationPitchYaw":
        match = _angle_close(a[1], b[1]) and _angle_close(a[2], b[2])
    elif kind == "LoomoDrivesTo":
        match = a[1] == b[1] and (
            a[2] == b[2] if a[1] == "name" else math.hypot(a[2] - b[2], a[3] - b[3]) <= DISTANCE_TOLERANCE_CM
        )
    else:  # StartingEmergencyStop, LoomoWaitsForUserResponse
        match = a == b
    return 1.0 if match else 0.0


def _sequence(a: list[_Key], b: list[_Key]) -> float:
    """S'(A, B) = max_sigma sum S / m * min(1, m/n) = max_sigma sum S / max(m, n)."""
    return best_ascending_alignment(a, b, _similarity) / max(len(a), len(b))


def _list(a: tuple[object, list[_Key]], b: tuple[object, list[_Key]]) -> float:
    """S(A, B) = C(A, B) * S'(A, B)."""
    return _sequence(a[1], b[1]) if a[0] == b[0] else 0.0


def _response(a: list[tuple[object, list[_Key]]], b: list[tuple[object, list[_Key]]]) -> float:
    """S(AA, BB) = max_tau sum S(A_k, B_tau(k)) / p * min(1, p/q) = max_tau sum / max(p, q)."""
    weights = [[_list(x, y) for y in b] for x in a]
    return best_assignment(weights) / max(len(a), len(b))
