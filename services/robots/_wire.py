"""What the robot port accepts from the wire: text, finite numbers, bounded JSON, known enum values.

thriftpy2 hands a handler whatever the bytes decode to: ``bytes`` where a
string was not valid UTF-8, ``None`` for a missing argument, any double
(NaN, ±Infinity), any i32 for an enum. Each check here raises
:class:`~txrobot.services.exceptions.InvalidArgument` (answered as
``ProtocolError``) before anything is changed.
"""

from __future__ import annotations

import json
import math
from typing import Any

from thriftpy2.thrift import TType

from txrobot.services.exceptions import InvalidArgument
from txrobot.shared._derive import JSON_SUFFIX

__all__ = ["MAX_JSON_BYTES", "MAX_JSON_DEPTH", "check_struct", "finite", "json_object", "text"]

#: Deepest JSON nesting accepted in a ``*_json`` field.
MAX_JSON_DEPTH = 32
#: Largest ``*_json`` field accepted (bytes of UTF-8).
MAX_JSON_BYTES = 64 << 10
#: Longest string argument accepted.
MAX_TEXT = 64 << 10


def text(value: object, what: str) -> str:
    """``value`` if it is valid Unicode text (no lone surrogates, not overlong)."""
    if not isinstance(value, str):
        detail = "is not valid UTF-8" if isinstance(value, bytes) else "is missing or not text"
        raise InvalidArgument(f"{what} {detail}", field=what)
    if len(value) > MAX_TEXT:
        raise InvalidArgument(f"{what} is longer than {MAX_TEXT} characters", field=what)
    try:
        value.encode("utf-8")
    except UnicodeEncodeError as exc:
        raise InvalidArgument(f"{what} is not valid Unicode: {exc.reason}", field=what) from exc
    return value


def finite(value: object, what: str) -> float:
    """``value`` if it is a finite number."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InvalidArgument(f"{what} is missing or not a number", field=what)
    if not math.isfinite(value):
        raise InvalidArgument(f"{what} must be a finite number, got {value!r}", field=what)
    return float(value)


def _refuse_constant(name: str) -> Any:
    raise InvalidArgument(f"JSON {name} is not a finite number")


def json_object(raw: object, what: str) -> dict[str, Any]:
    """The JSON object in ``raw``: finite numbers, valid text, at most :data:`MAX_JSON_DEPTH` deep."""
    document = text(raw, what) or "{}"
    if len(document.encode("utf-8")) > MAX_JSON_BYTES:
        raise InvalidArgument(f"{what} is larger than {MAX_JSON_BYTES} bytes", field=what)
    try:
        value = json.loads(document, parse_constant=_refuse_constant)
    except InvalidArgument as exc:
        raise InvalidArgument(f"{what}: {exc}", field=what) from exc
    except (ValueError, RecursionError) as exc:
        raise InvalidArgument(f"{what} is not valid JSON: {exc}", field=what) from exc
    if not isinstance(value, dict):
        raise InvalidArgument(f"{what} must be a JSON object", field=what)
    _check_json(value, what, MAX_JSON_DEPTH)
    return value


def _check_json(value: Any, what: str, depth: int) -> None:
    if isinstance(value, str):
        text(value, what)
    elif isinstance(value, float):
        finite(value, what)  # "1e999" parses as inf
    elif isinstance(value, dict | list):
        if depth <= 0:
            raise InvalidArgument(f"{what} is nested deeper than {MAX_JSON_DEPTH}", field=what)
        items = value.items() if isinstance(value, dict) else enumerate(value)
        for key, item in items:
            if isinstance(key, str):
                text(key, what)
            _check_json(item, what, depth - 1)


def check_struct(obj: object, struct: type, what: str) -> None:
    """Check a thriftpy2 struct instance field by field (nested structs and lists too)."""
    if not isinstance(obj, struct):
        raise InvalidArgument(f"{what} is missing", field=what)
    for spec in struct.thrift_spec.values():
        ttype, name, required = spec[0], spec[1], spec[-1]
        value = getattr(obj, name)
        where = f"{what}.{name}"
        if value is None:
            if required:
                raise InvalidArgument(f"{where} is required", field=where)
            continue
        _check_value(value, (ttype, *spec[2:-1]), where, name)


def _check_value(value: Any, spec: tuple, where: str, name: str) -> None:
    ttype = spec[0]
    if ttype == TType.STRING and name.endswith(JSON_SUFFIX):
        json_object(value, where)
    elif ttype == TType.STRING:
        text(value, where)
    elif ttype == TType.DOUBLE:
        finite(value, where)
    elif ttype == TType.STRUCT:
        check_struct(value, spec[1], where)
    elif ttype in (TType.LIST, TType.SET):
        element = spec[1] if isinstance(spec[1], tuple) else (spec[1],)
        for index, item in enumerate(value):
            _check_value(item, element, f"{where}[{index}]", "")
    elif ttype == TType.MAP:
        key_spec, value_spec = (s if isinstance(s, tuple) else (s,) for s in spec[1])
        for key, item in value.items():
            _check_value(key, key_spec, f"{where} key", "")
            _check_value(item, value_spec, f"{where}[{key!r}]", "")
    elif _is_enum(spec) and value not in spec[1]._VALUES_TO_NAMES:
        raise InvalidArgument(f"{where}: {value!r} is not a {spec[1].__name__}", field=where)


def _is_enum(spec: tuple) -> bool:
    return len(spec) > 1 and isinstance(spec[1], type) and hasattr(spec[1], "_VALUES_TO_NAMES")
