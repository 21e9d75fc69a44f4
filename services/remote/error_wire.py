"""Errors across the bus: what one process raised, raised again by its caller as the same class.

The wire form: ``{"types": [...], "message": ..., "context": {...}}``, the qualified names
(``module.QualName``) of the error's class and its bases, most derived first, its message and (for a
:class:`~txrobot.shared.exceptions.TxrobotError`) its context as JSON. The caller raises the most
derived class it knows among those it accepts (``within``): a txrobot error loaded in its process,
rebuilt with its context as unpickling would (the context need not fit ``__init__``), or a built-in
exception (``RuntimeError``, ``LookupError``, ...). Class names are only looked up, never imported:
a remote process cannot make its caller load code.

Both the RPC layer (:mod:`.server`, :mod:`.proxy`: service errors only, anything else crosses as
:class:`~.exceptions.RemoteFailure`) and the evaluation workers
(:mod:`txrobot.services.evaluation.worker`: any error, as in one process) use it.
"""

from __future__ import annotations

import builtins
import json
from collections.abc import Mapping
from typing import Any, TypeVar

from txrobot.shared.exceptions import TxrobotError

__all__ = ["decode_error", "encode_error"]

E = TypeVar("E", bound=Exception)

_RESERVED = frozenset({"message", "context", "args"})


def encode_error(exc: BaseException) -> dict[str, Any]:
    """``exc`` as JSON: its classes, message and context (context values that are not JSON: as text)."""
    types = [_name(cls) for cls in type(exc).__mro__ if issubclass(cls, Exception)]
    if isinstance(exc, TxrobotError):
        message, context = exc.message, json.loads(json.dumps(exc.context, default=str))
    else:
        message, context = str(exc), {}
    return {"types": types, "message": message, "context": context}


def decode_error(data: Any, *, within: type[E], fallback: type[E]) -> E:
    """The error ``data`` describes, of the most derived class this process knows that is a ``within``.

    ``fallback`` (a ``within`` taking one message) stands for a class that is not known here, and
    for a malformed ``data``.
    """
    if not isinstance(data, Mapping) or not isinstance(data.get("types"), list):
        return fallback(f"a malformed error answer: {str(data)[:200]}")
    message = str(data.get("message", ""))
    context = data.get("context")
    context = dict(context) if isinstance(context, Mapping) else {}
    known = _txrobot_errors()
    for name in data["types"]:
        cls = _known_class(name, known)
        if cls is None or not issubclass(cls, within):
            continue
        error = _build(cls, message, context)
        if error is not None:
            return error
    return fallback(message)


def _known_class(name: object, known: Mapping[str, type[Exception]]) -> type[Exception] | None:
    if not isinstance(name, str):
        return None
    if name in known:
        return known[name]
    if name.startswith("builtins."):
        found = getattr(builtins, name.removeprefix("builtins."), None)
        if isinstance(found, type) and issubclass(found, Exception):
            return found
    return None


def _build(cls: type[E], message: str, context: Mapping[str, Any]) -> E | None:
    """An instance of ``cls``; ``None`` if it cannot be built from a message alone."""
    if issubclass(cls, TxrobotError):
        error = cls.__new__(cls, message)  # as unpickling does: the context need not fit __init__
        error.args = (message,)
        error.message = message
        error.context = dict(context)
        for key, value in context.items():
            if key not in _RESERVED and not key.startswith("__") and not hasattr(cls, key):
                setattr(error, key, value)  # never shadow a method or property
        return error
    try:
        return cls(message)
    except (TypeError, ValueError):  # a built-in with another signature (UnicodeDecodeError...)
        return None


def _name(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def _txrobot_errors() -> dict[str, type[Exception]]:
    """Every txrobot error class loaded in this process, by its qualified name."""
    found: dict[str, type[Exception]] = {}
    pending: list[type[Exception]] = [TxrobotError]
    while pending:
        cls = pending.pop()
        found[_name(cls)] = cls
        pending += cls.__subclasses__()
    return found
