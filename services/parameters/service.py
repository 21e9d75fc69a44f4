"""The parameter server: shared, typed, observable settings.

Each parameter is declared with a type (validated by pydantic), a default and
a description. ``set`` validates first and changes nothing on a bad value;
every change is published as ``parameter.changed`` with the name, the new
value and the previous one.
"""

from __future__ import annotations

import copy
import logging
import re
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from pydantic import TypeAdapter, ValidationError

from txrobot.services.durable import Durable
from txrobot.services.exceptions import DuplicateId, InvalidArgument, InvalidParameterValue, UnknownParameter
from txrobot.shared.bus import Bus
from txrobot.shared.store import Store

__all__ = ["ParameterService", "ParameterSpec"]

log = logging.getLogger(__name__)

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

    def __init__(self, bus: Bus, specs: Iterable[ParameterSpec] = (), *, store: Store | None = None) -> None:
        """``store``: where changed values are kept; :meth:`restore` brings them back."""
        self._bus = bus
        self._durable = Durable(store, "parameters")
        self._restored: set[str] = set()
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
        await self._change(name, validated)
        await self._durable.commit()  # acknowledged only once committed
        return copy.deepcopy(validated)

    async def restore(self) -> list[str]:
        """Bring back the stored values (each announced as ``parameter.changed``); returns their names.

        A stored value the declaration no longer accepts is left out (logged), the default stays.
        """
        restored = []
        for name, doc in (await self._durable.load()).items():
            if name not in self._specs:
                continue
            try:
                validated = self._validate(name, self._adapters[name], doc["value"])
            except InvalidParameterValue as exc:
                log.warning("stored value of %s is no longer valid and was not restored: %s", name, exc)
                continue
            await self._change(name, validated, keep=False)
            restored.append(name)
        self._restored.update(restored)
        return restored

    def was_restored(self, name: str) -> bool:
        """Whether :meth:`restore` brought back a stored value of ``name``."""
        return name in self._restored

    async def _change(self, name: str, validated: Any, *, keep: bool = True) -> None:
        previous = self._values[name]
        self._values[name] = validated
        value = self._jsonable(name, validated)
        if keep:
            self._durable.save(name, {"value": value})  # with the event, in the same commit
        await self._bus.publish(
            "parameter.changed",
            {"name": name, "value": value, "previous": self._jsonable(name, previous)},
            source="parameters",
        )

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
