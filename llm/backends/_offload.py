"""Running blocking model work in a daemon thread from asyncio, and the backends that do so."""

from __future__ import annotations

import asyncio
import contextlib
import threading
from abc import abstractmethod
from collections.abc import Callable, Sequence
from typing import Any

from .base import Backend, GenerationRequest, Message

__all__ = ["ThreadedBackend", "offload"]


async def offload(work: Callable[[], Any]) -> Any:
    """Run ``work`` in a daemon thread: a model load or a long generation must not hold up exit."""
    loop = asyncio.get_running_loop()
    future: asyncio.Future = loop.create_future()

    def deliver(setter: Callable[[Any], None], value: Any) -> None:
        if not future.done():
            setter(value)

    def run() -> None:
        try:
            outcome = (future.set_result, work())
        except BaseException as exc:
            outcome = (future.set_exception, exc)
        with contextlib.suppress(RuntimeError):  # the loop closed meanwhile: nobody waits
            loop.call_soon_threadsafe(deliver, *outcome)

    threading.Thread(target=run, name="txrobot-llm", daemon=True).start()
    return await future


class ThreadedBackend(Backend):
    """A backend whose blocking :meth:`generate` runs in a worker thread (the in-process engines)."""

    @abstractmethod
    def generate(
        self,
        requests: Sequence[GenerationRequest],
        *,
        max_tokens: int = 512,
        schema: dict[str, Any] | None = None,
    ) -> list[Any]:
        """Generations (with ``.text``) for ``requests``, in order; blocking."""

    async def complete(
        self,
        messages: list[Message],
        *,
        temperature: float = 0.0,
        max_tokens: int = 512,
        schema: dict[str, Any] | None = None,
    ) -> str:
        request = GenerationRequest(tuple(messages), temperature)
        return (await self.complete_many([request], max_tokens=max_tokens, schema=schema))[0]

    async def complete_many(
        self,
        requests: Sequence[GenerationRequest],
        *,
        max_tokens: int = 512,
        schema: dict[str, Any] | None = None,
    ) -> list[str]:
        generations = await offload(lambda: self.generate(requests, max_tokens=max_tokens, schema=schema))
        return [generation.text for generation in generations]
