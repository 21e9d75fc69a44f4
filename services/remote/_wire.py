"""The RPC wire format: topics and typed method specs.

A call is a bus request on ``rpc.<service>.<method>`` whose payload is ``{"args": {name: value}}``
(every argument by name, as JSON); the answer is ``{"result": value}`` or ``{"error": {...}}``, a
service error in the form of :mod:`.error_wire` (the caller raises the same class, or the nearest
base it knows).
"""

from __future__ import annotations

import inspect
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from pydantic import TypeAdapter, ValidationError

from .exceptions import BadRemoteCall

__all__ = ["MethodSpec", "methods_of", "rpc_topic"]

_PREFIX = "rpc"


def rpc_topic(service: str, method: str = "*") -> str:
    """The topic of ``service``'s ``method`` (``*``: every method, the server's pattern)."""
    return f"{_PREFIX}.{service}.{method}"


@dataclass(frozen=True)
class MethodSpec:
    """One served method: its signature and the adapters of its arguments and result."""

    name: str
    signature: inspect.Signature
    arguments: Mapping[str, TypeAdapter[Any]]
    result: TypeAdapter[Any]

    def dump_arguments(self, args: tuple[Any, ...], kwargs: Mapping[str, Any]) -> dict[str, Any]:
        """The call's arguments by name, as JSON data (defaults left to the server)."""
        try:
            bound = self.signature.bind(None, *args, **kwargs)  # None stands for self
        except TypeError as exc:
            raise BadRemoteCall(f"{self.name}: {exc}", method=self.name) from exc
        return {
            name: self.arguments[name].dump_python(value, mode="json")
            for name, value in list(bound.arguments.items())[1:]
        }

    def load_arguments(self, data: Any) -> dict[str, Any]:
        """Validate a request's arguments; :class:`BadRemoteCall` names the first misfit."""
        if not isinstance(data, Mapping):
            raise BadRemoteCall(f"{self.name}: the arguments must be a JSON object", field="args")
        unknown = sorted(set(data) - set(self.arguments))
        if unknown:
            raise BadRemoteCall(f"{self.name}: unknown argument {unknown[0]!r}", field=unknown[0])
        loaded = {}
        for name, value in data.items():
            try:
                loaded[name] = self.arguments[name].validate_python(value)
            except ValidationError as exc:
                first = exc.errors()[0]
                where = ".".join(str(part) for part in (name, *first["loc"]))
                raise BadRemoteCall(f"{self.name}: {where}: {first['msg']}", field=where) from exc
        try:
            self.signature.bind(None, **loaded)
        except TypeError as exc:
            raise BadRemoteCall(f"{self.name}: {exc}", method=self.name) from exc
        return loaded

    def dump_result(self, value: Any) -> Any:
        return self.result.dump_python(value, mode="json")

    def load_result(self, data: Any) -> Any:
        try:
            return self.result.validate_python(data)
        except ValidationError as exc:
            raise BadRemoteCall(f"{self.name}: the answer does not fit: {exc}", method=self.name) from exc


def methods_of(api: type[Any]) -> dict[str, MethodSpec]:
    """The specs of ``api``'s public async methods (a Protocol class), built from its type hints."""
    specs = {}
    for name, function in vars(api).items():
        if name.startswith("_") or not inspect.iscoroutinefunction(function):
            continue
        hints = typing.get_type_hints(function)
        signature = inspect.signature(function)
        parameters = list(signature.parameters.values())[1:]
        missing = [n for n in (*(p.name for p in parameters), "return") if n not in hints]
        if missing:
            raise TypeError(f"{api.__name__}.{name}: no type hint for {', '.join(missing)}")
        specs[name] = MethodSpec(
            name=name,
            signature=signature,
            arguments={p.name: TypeAdapter(hints[p.name]) for p in parameters},
            result=TypeAdapter(hints["return"]),
        )
    return specs
