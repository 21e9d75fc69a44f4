"""The transcript of a chat session: what the user said and what the bot answered."""

from __future__ import annotations

from enum import StrEnum
from typing import Literal

from pydantic import BaseModel, Field

from txrobot.llm.choices import Choice
from txrobot.services.llm import Execution

__all__ = ["ChatMessage", "MessageKind"]


class MessageKind(StrEnum):
    """How the page shows a message."""

    TEXT = "text"
    """Plain text (the user's lines, greetings, prompts)."""
    CHOICES = "choices"
    """The numbered choices to pick from."""
    VERDICT = "verdict"
    """The twin's verdict on a pick (and whether it was executed)."""
    ERROR = "error"
    """Something went wrong or the input was not valid."""


class ChatMessage(BaseModel):
    """One line of the transcript."""

    seq: int
    """Position in the session's transcript (1, 2, ...); the page renders what it has not seen."""
    role: Literal["user", "bot"]
    """Who said it."""
    kind: MessageKind = MessageKind.TEXT
    """How to show it."""
    text: str
    """Human-readable content."""
    note: str = ""
    """A small remark the page shows above the content, e.g. that the model was asked again and why."""
    request: str | None = None
    """The LLM request this message belongs to."""
    choices: list[Choice] = Field(default_factory=list)
    """For ``choices``: what is offered (numbered from 1 on the page)."""
    execution: Execution | None = None
    """For ``verdict``: the outcome of the pick (verdict, transaction, triggers)."""
