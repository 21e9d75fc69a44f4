"""Derive pydantic models and Enums from thriftpy2 structs.

The rule is mechanical so the IDL stays the single source:

* a Thrift enum becomes a ``str`` Enum whose values are the lower-case names;
* a struct field keeps its name and type, except that a string field named
  ``*_json`` (a JSON document on the wire) becomes a field without the suffix
  holding the parsed JSON object;
* a double field named ``*_at`` is a moment: wall-clock epoch seconds in Python
  and on the wire, RFC 3339 (UTC) in JSON (:data:`~txrobot.shared.timestamps.Timestamp`);
* required fields have no default; the others keep the IDL default.
"""

from __future__ import annotations

import enum
import json
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, create_model
from thriftpy2.thrift import TType

from .timestamps import Timestamp

__all__ = ["JSON_SUFFIX", "derive_enum", "derive_model", "input_model", "model_to_thrift", "thrift_to_model"]

JSON_SUFFIX = "_json"
TIMESTAMP_SUFFIX = "_at"

_SCALARS: dict[int, type] = {
    TType.STRING: str,
    TType.BOOL: bool,
    TType.BYTE: int,
    TType.I16: int,
    TType.I32: int,
    TType.I64: int,
    TType.DOUBLE: float,
}

_enums: dict[type, type[enum.Enum]] = {}
_models: dict[type, type[BaseModel]] = {}
_thrift_of: dict[type[BaseModel], type] = {}


class IdlModel(BaseModel):
    """Base of every model derived from the IDL."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    def assign_trusted(self, **values: Any) -> None:
        """Set fields to values the caller made itself, of the fields' types (a service's own state on
        a hot path: a lease's epoch, a transaction's state), without ``validate_assignment``'s check
        (about 5 µs a field, a quarter of a transaction's start once it is planned)."""
        self.__dict__.update(values)
        self.__pydantic_fields_set__.update(values)


def derive_enum(thrift_enum: type) -> type[enum.Enum]:
    """The Python Enum of a Thrift enum (cached)."""
    if thrift_enum not in _enums:
        members = {name: name.lower() for name in thrift_enum._NAMES_TO_VALUES}
        _enums[thrift_enum] = enum.Enum(thrift_enum.__name__, members, type=str)
        _enums[thrift_enum].__doc__ = f"Derived from the IDL enum {thrift_enum.__name__}."
    return _enums[thrift_enum]


def _field_type(spec: tuple) -> Any:
    ttype = spec[0]
    if ttype in _SCALARS:
        if len(spec) > 1 and isinstance(spec[1], type):
            return derive_enum(spec[1])
        return _SCALARS[ttype]
    if ttype == TType.STRUCT:
        return derive_model(spec[1])
    if ttype in (TType.LIST, TType.SET):
        return list[_field_type(_as_spec(spec[1]))]
    if ttype == TType.MAP:
        key, value = spec[1]
        return dict[_field_type(_as_spec(key)), _field_type(_as_spec(value))]
    raise TypeError(f"unsupported Thrift type {ttype}")


def _as_spec(elem: Any) -> tuple:
    return elem if isinstance(elem, tuple) else (elem,)


def _python_default(value: Any, annotation: Any) -> Any:
    if isinstance(annotation, type) and issubclass(annotation, enum.Enum) and value is not None:
        thrift_enum = next(k for k, v in _enums.items() if v is annotation)
        return annotation[thrift_enum._VALUES_TO_NAMES[value]]
    return value


def derive_model(struct: type) -> type[BaseModel]:
    """The pydantic model of a thriftpy2 struct (cached)."""
    if struct in _models:
        return _models[struct]
    defaults = dict(struct.default_spec)
    fields: dict[str, Any] = {}
    for spec in struct.thrift_spec.values():
        ttype, name, required = spec[0], spec[1], spec[-1]
        annotation = _field_type((ttype, *spec[2:-1]))
        if ttype == TType.STRING and name.endswith(JSON_SUFFIX):
            name, annotation = name[: -len(JSON_SUFFIX)], dict[str, Any]
            default: Any = Field(default_factory=dict)
        elif required:
            default = ...
        else:
            default = _python_default(defaults.get(name), annotation)
            if default is None:
                annotation = annotation | None
        if ttype == TType.DOUBLE and name.endswith(TIMESTAMP_SUFFIX):
            annotation = Timestamp
        fields[name] = (annotation, default)
    model = create_model(struct.__name__, __base__=IdlModel, **fields)
    model.__doc__ = f"Derived from the IDL struct {struct.__name__}."
    _models[struct] = model
    _thrift_of[model] = struct
    return model


def input_model(
    model: type[BaseModel],
    exclude: tuple[str, ...],
    *,
    name: str,
    examples: list[dict[str, Any]] | None = None,
) -> type[BaseModel]:
    """``model`` without the fields a server sets (e.g. ``state``), for request bodies."""
    unknown = set(exclude) - set(model.model_fields)
    if unknown:
        raise ValueError(f"{model.__name__} has no fields {sorted(unknown)}")
    fields = {
        field: (info.annotation, info) for field, info in model.model_fields.items() if field not in exclude
    }
    config = ConfigDict(extra="forbid", json_schema_extra={"examples": examples} if examples else None)
    derived = create_model(name, __config__=config, **fields)
    derived.__doc__ = f"{model.__name__} as a client sends it (derived from the IDL; server fields left out)."
    return derived


def model_to_thrift(model: BaseModel) -> Any:
    """The thriftpy2 struct instance equal to ``model``."""
    struct = _thrift_of[type(model)]
    kwargs = {}
    for spec in struct.thrift_spec.values():
        name = spec[1]
        if spec[0] == TType.STRING and name.endswith(JSON_SUFFIX):
            kwargs[name] = json.dumps(getattr(model, name[: -len(JSON_SUFFIX)]))
        else:
            kwargs[name] = _to_wire(getattr(model, name))
    return struct(**kwargs)


def _to_wire(value: Any) -> Any:
    if isinstance(value, BaseModel):
        return model_to_thrift(value)
    if isinstance(value, enum.Enum):
        thrift_enum = next(k for k, v in _enums.items() if v is type(value))
        return thrift_enum._NAMES_TO_VALUES[value.name]
    if isinstance(value, list):
        return [_to_wire(v) for v in value]
    if isinstance(value, dict):
        return {_to_wire(k): _to_wire(v) for k, v in value.items()}
    return value


def thrift_to_model(obj: Any) -> BaseModel:
    """The derived model of a thriftpy2 struct instance; JSON fields are parsed.

    Raises ``ValueError`` (pydantic's ``ValidationError`` or a JSON error) on
    a value the model does not accept.
    """
    model = derive_model(type(obj))
    data: dict[str, Any] = {}
    for spec in type(obj).thrift_spec.values():
        name, value = spec[1], getattr(obj, spec[1])
        if spec[0] == TType.STRING and name.endswith(JSON_SUFFIX):
            data[name[: -len(JSON_SUFFIX)]] = json.loads(value) if value else {}
        else:
            data[name] = _from_wire(value, spec)
    return model.model_validate(data)


def _from_wire(value: Any, spec: tuple) -> Any:
    if value is None:
        return None
    ttype = spec[0]
    if ttype == TType.STRUCT:
        return thrift_to_model(value)
    if ttype in _SCALARS and len(spec) > 3 and isinstance(spec[2], type):
        return derive_enum(spec[2])[spec[2]._VALUES_TO_NAMES[value]]
    if ttype in (TType.LIST, TType.SET):
        elem = _as_spec(spec[2])
        return [_from_wire(v, (elem[0], None, *elem[1:], False)) for v in value]
    if ttype == TType.MAP:
        key, val = (_as_spec(s) for s in spec[2])
        return {
            _from_wire(k, (key[0], None, *key[1:], False)): _from_wire(v, (val[0], None, *val[1:], False))
            for k, v in value.items()
        }
    return value
