"""Errors across the bus: what a worker raised, raised again by its caller as the same class.

The wire form is H1's RPC error form (``services/remote/_wire.py``): the class
and its bases, most derived first, the message and the context. The caller
raises the most derived class it knows: a txrobot error loaded in its process
(any :class:`~txrobot.shared.exceptions.TxrobotError`, rebuilt with its
context) or a built-in exception (``RuntimeError``, ``ValueError``, ...), so a
remote evaluation fails as a local one would. Class names are only looked up,
never imported: a worker cannot make its caller load code.
"""

from __future__ import annotations

import builtins
import json
from collections.abc import Mapping
from typing import Any

from txrobot.shared.exceptions import TxrobotError

__all__ = ["decode_error", "encode_error"]


def encode_error(exc: BaseException) -> dict[str, Any]:
    """``exc`` as JSON: its classes (``module.QualName``), message and context (non-JSON values as text)."""
    types = [
        f"{cls.__module__}.{cls.__qualname__}" for cls in type(exc).__mro__ if issubclass(cls, Exception)
    ]
    if isinstance(exc, TxrobotError):
        message, context = exc.message, json.loads(json.dumps(exc.context, default=str))
    else:
        message, context = str(exc), {}
    return {"types": types, "message": message, "context": context}


def decode_error(data: Any) -> Exception:
    """The error ``data`` describes, of the most derived class this process knows."""
    if not isinstance(data, Mapping) or not isinstance(data.get("types"), list):
        return RuntimeError(f"a malformed error answer: {str(data)[:200]}")
    message = str(data.get("message", ""))
    context = data.get("context")
    context = context if isinstance(context, Mapping) else {}
    known = _txrobot_errors()
    for name in data["types"]:
        cls = known.get(name) if isinstance(name, str) else None
        if cls is None and isinstance(name, str) and name.startswith("builtins."):
            found = getattr(builtins, name.removeprefix("builtins."), None)
            cls = found if isinstance(found, type) and issubclass(found, Exception) else None
        error = _build(cls, message, context) if cls is not None else None
        if error is not None:
            return error
    return RuntimeError(message)


def _build(cls: type[Exception], message: str, context: Mapping[str, Any]) -> Exception | None:
    """An instance, with the context where the class takes it; ``None`` if it cannot be built."""
    attempts = ((message,), {**context}), ((message,), {})
    for args, kwargs in attempts if issubclass(cls, TxrobotError) else attempts[1:]:
        try:
            return cls(*args, **kwargs)
        except (TypeError, ValueError):  # a class with another signature, or context it refuses
            continue
    return None


def _txrobot_errors() -> dict[str, type[Exception]]:
    found: dict[str, type[Exception]] = {}
    pending: list[type[Exception]] = [TxrobotError]
    while pending:
        cls = pending.pop()
        found[f"{cls.__module__}.{cls.__qualname__}"] = cls
        pending += cls.__subclasses__()
    return found
