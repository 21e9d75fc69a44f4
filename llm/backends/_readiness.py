"""Whether a backend is warm: the model loaded and the system prompt's prefix computed.

A local model takes seconds to warm (llama.cpp: ~2 s from its cache on disk,
15-40 s cold; transformers: ~30 s), and a request during that time would wait
behind it, so :func:`warm_backend` records the state per backend and the gateway
answers 503 with ``Retry-After`` while it is ``warming``. Backends without a
``load`` (servers, fakes) have nothing to warm: they are ``ready``.
"""

from __future__ import annotations

import asyncio
import time
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

from .base import Backend, Message

__all__ = ["Readiness", "WarmUp", "readiness_of", "warm_backend"]


class Readiness(StrEnum):
    """Where a backend's warm-up stands."""

    COLD = "cold"
    """Not warmed (yet): the first request loads the model."""
    WARMING = "warming"
    """Loading and computing the prefix now; requests are refused until it ends."""
    READY = "ready"
    """Warm: requests are answered at full speed."""
    FAILED = "failed"
    """The warm-up failed (``error`` says why); requests try again and report the failure."""


@dataclass(frozen=True)
class WarmUp:
    """A backend's readiness and how it came about."""

    state: Readiness
    seconds: float | None = None
    """How long the warm-up took (READY, FAILED) or has taken so far (WARMING)."""
    error: str | None = None
    """Why it failed (FAILED)."""


#: Per backend, while it lives: (state, monotonic start, seconds taken, error).
_STATES: weakref.WeakKeyDictionary[Backend, tuple[Readiness, float, float | None, str | None]] = (
    weakref.WeakKeyDictionary()
)


def readiness_of(backend: Backend) -> WarmUp:
    """The backend's readiness; one :func:`warm_backend` never saw is ready if loaded or loadless."""
    entry = _STATES.get(backend)
    if entry is None:
        if getattr(backend, "load", None) is None or getattr(backend, "loaded", True):
            return WarmUp(Readiness.READY)
        return WarmUp(Readiness.COLD)
    state, started, seconds, error = entry
    if state is Readiness.WARMING:
        seconds = time.monotonic() - started
    return WarmUp(state, seconds, error)


async def warm_backend(
    backend: Backend, messages: Sequence[Message], schema: dict[str, Any] | None
) -> WarmUp:
    """Load ``backend`` and compute (or restore) the prefix of ``messages``, recording the state.

    A backend with ``warm(messages, schema)`` does it itself (llama.cpp restores the prefix from disk
    and compiles the guide); one with only ``load`` is warmed by a one-token answer. A failure is
    recorded (FAILED) and raised; a cancellation leaves the backend COLD.
    """
    load = getattr(backend, "load", None)
    if load is None:
        return readiness_of(backend)
    started = time.monotonic()
    _STATES[backend] = (Readiness.WARMING, started, None, None)
    try:
        own = getattr(backend, "warm", None)
        if own is not None:
            await own(list(messages), schema)
        else:
            await load()
            await backend.complete(list(messages), max_tokens=1, schema=schema)
    except asyncio.CancelledError:
        _STATES[backend] = (Readiness.COLD, started, None, None)
        raise
    except Exception as exc:
        _STATES[backend] = (Readiness.FAILED, started, time.monotonic() - started, str(exc))
        raise
    _STATES[backend] = (Readiness.READY, started, time.monotonic() - started, None)
    return readiness_of(backend)
