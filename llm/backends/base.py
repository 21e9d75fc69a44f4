"""The interface every generation backend implements."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

__all__ = ["Backend", "Message"]


@dataclass(frozen=True)
class Message:
    """One chat message."""

    role: str
    """"system", "user" or "assistant"."""
    content: str
    """The text."""


class Backend(ABC):
    """Generates one answer for a chat, optionally constrained to a JSON schema."""

    @abstractmethod
    async def complete(
        self,
        messages: list[Message],
        *,
        temperature: float = 0.0,
        max_tokens: int = 512,
        schema: dict[str, Any] | None = None,
    ) -> str:
        """The assistant's answer text; raises :class:`~txrobot.llm.BackendError` on failure."""

    async def aclose(self) -> None:  # noqa: B027 - optional hook
        """Release connections (idempotent)."""
