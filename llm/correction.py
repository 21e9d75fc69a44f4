"""Self-correction (beyond the thesis): the turn that tells the model why its answers failed.

When no answer to a request can run (it does not parse, an environment check
refuses it, or the twin rejects it), the chat is extended by one correction
turn: the model's previous answer as an assistant message, then a user
message listing, for every failed answer, why it failed in plain words, and
asking again for the original request. The LLM service and the evaluation
runner both build it here, so what is measured is what users get.

The reasons arrive as strings: this package knows nothing of the twin or the
services (``llm/`` depends on ``shared/`` only).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from .backends.base import Message

__all__ = ["MAX_ANSWER_CHARS", "FailedAnswer", "corrected_chat", "correction_turn", "plain_reasons"]

#: How much of a failed answer is repeated to the model; a runaway answer would crowd out the request.
MAX_ANSWER_CHARS = 1200
#: At most this many failed answers are listed per turn (the rest usually repeat the same reason).
_MAX_LISTED = 5


@dataclass(frozen=True)
class FailedAnswer:
    """One answer that cannot run, and why."""

    answer: str
    """What the model wrote, verbatim."""
    reason: str
    """Why it cannot run, in plain words (the parser's message, the twin's sentence)."""


def correction_turn(request: str, failures: Sequence[FailedAnswer]) -> tuple[Message, Message]:
    """The assistant's failed answer and the user's correction message for ``request``."""
    if not failures:
        raise ValueError("a correction turn needs at least one failed answer")
    listed = failures[:_MAX_LISTED]
    if len(listed) == 1:
        why = f"That answer cannot be used: {_sentence(listed[0].reason)}"
    else:
        lines = [f"{number}. {_sentence(f.reason)}" for number, f in enumerate(listed, start=1)]
        why = "None of your answers can be used:\n" + "\n".join(lines)
    ask = (
        f'Answer the original request again: "{request}". Fix what is wrong, use only the instructions '
        "and named locations given in the system prompt, and reply with the JSON document only."
    )
    return Message("assistant", _clip(listed[0].answer)), Message("user", f"{why}\n{ask}")


def corrected_chat(
    messages: Sequence[Message], request: str, turns: Sequence[Sequence[FailedAnswer]]
) -> tuple[Message, ...]:
    """``messages`` (system prompt and request) followed by one correction turn per entry of ``turns``."""
    chat = list(messages)
    for failures in turns:
        chat.extend(correction_turn(request, failures))
    return tuple(chat)


def plain_reasons(failures: Iterable[FailedAnswer]) -> list[str]:
    """The distinct reasons, in order of first appearance (what the record and the chat page show)."""
    return list(dict.fromkeys(f.reason for f in failures))


def _sentence(reason: str) -> str:
    reason = " ".join(reason.split())
    return reason if reason.endswith((".", "!", "?")) else reason + "."


def _clip(answer: str) -> str:
    answer = answer.strip() or "(an empty answer)"
    return answer if len(answer) <= MAX_ANSWER_CHARS else answer[:MAX_ANSWER_CHARS] + " …(cut)"
