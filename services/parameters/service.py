"""The parameter server: shared, typed, observable settings.

Each parameter is declared with a type (validated by pydantic), a default and
a description. ``set`` validates first and changes nothing on a bad value;
every change is published as ``parameter.changed`` with the name, the new
value and the previous one.
"""

from __future__ import annotations

import copy
import re
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from pydantic import TypeAdapter, ValidationError

from txrobot.services.exceptions import DuplicateId, InvalidArgument, InvalidParameterValue, UnknownParameter
from txrobot.shared.bus import Bus

__all__ = ["ParameterService", "ParameterSpec"]

_NAME = re.compile(r"^[a-z][a-z0-9_]*(\.[a-z0-9_]+)*$")


@dataclass(frozen=True)
class ParameterSpec:
    """The declaration of one parameter."""

    name: str
    """Dotted lower-case name, e.g. ``heartbeat.timeout``."""
    type: Any
    """A type pydantic can validate, e.g. ``float`` or ``dict[str, Location]``."""
    default: Any
    """The value before anyone sets it (must be valid for ``type``)."""
    description: str = ""
    """What the parameter means, for the API and docs."""


class ParameterService:
    """Holds parameter values; publishes ``parameter.changed``."""

    def __init__(self, bus: Bus, specs: Iterable[ParameterSpec] = ()) -> None:
        self._bus = bus
        self._specs: dict[str, ParameterSpec] = {}
        self._adapters: dict[str, TypeAdapter[Any]] = {}
        self._values: dict[str, Any] = {}
        for spec in specs:
            self.declare(spec)

    def declare(self, spec: ParameterSpec) -> None:
        """Add a parameter; its default is validated."""
        if not _NAME.match(spec.name):
            raise InvalidArgument(f"invalid parameter name {spec.name!r}", name=spec.name)
        if spec.name in self._specs:
            raise DuplicateId(f"parameter {spec.name!r} is already declared", name=spec.name)
        adapter = TypeAdapter(spec.type)
        value = self._validate(spec.name, adapter, spec.default)
        self._specs[spec.name] = spec
        self._adapters[spec.name] = adapter
        self._values[spec.name] = value

    async def get(self, name: str) -> Any:
        """The current value of ``name`` (a copy)."""
        self._spec(name)
        return copy.deepcopy(self._values[name])

    async def set(self, name: str, value: Any) -> Any:
        """Validate and store ``value``; returns the stored (validated) value."""
        self._spec(name)
        validated = self._validate(name, self._adapters[name], value)
        previous = self._values[name]
        self._values[name] = validated
        await self._bus.publish(
            "parameter.changed",
            {
                "name": name,
                "value": self._jsonable(name, validated),
                "previous": self._jsonable(name, previous),
            },
            source="parameters",
        )
        return copy.deepcopy(validated)

    async def list(self) -> dict[str, Any]:
        """Every parameter's current value, as JSON-compatible data."""
        return {name: self._jsonable(name, value) for name, value in self._values.items()}

    async def describe(self) -> list[dict[str, Any]]:
        """Every declaration: name, description, JSON schema and current value."""
        return [
            {
                "name": name,
                "description": spec.description,
                "schema": self._adapters[name].json_schema(),
                "value": self._jsonable(name, self._values[name]),
            }
            for name, spec in self._specs.items()
        ]

    def _spec(self, name: str) -> ParameterSpec:
        spec = self._specs.get(name)
        if spec is None:
            raise UnknownParameter(f"no parameter {name!r}", name=name)
        return spec

    def _jsonable(self, name: str, value: Any) -> Any:
        return self._adapters[name].dump_python(value, mode="json")

    @staticmethod
    def _validate(name: str, adapter: TypeAdapter[Any], value: Any) -> Any:
        try:
            return adapter.validate_python(value)
        except ValidationError as exc:
            error = exc.errors()[0]
            where = ".".join(str(p) for p in error["loc"])
            detail = f"{where}: {error['msg']}" if where else error["msg"]
            raise InvalidParameterValue(
                f"invalid value for parameter {name!r}: {detail}", name=name, errors=exc.errors()
            ) from exc
