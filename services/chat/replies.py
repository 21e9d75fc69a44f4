"""What the bot says: the fixed lines of figure 4.2 and the summaries of outcomes."""

from __future__ import annotations

from txrobot.services.llm import Execution, RequestRecord

__all__ = [
    "GREETING",
    "QUIT_REPLY",
    "choose_prompt",
    "execution_text",
    "no_choices_text",
    "retry_note",
    "wrong_input_text",
]

GREETING = 'Tell the robots what to do, for example "drive to the kitchen".'
QUIT_REPLY = "Back to the start. What should the robots do?"


def choose_prompt(count: int, *, more: bool = False) -> str:
    """The line under the choices (``more``: others are still being generated and will join)."""
    numbers = "1" if count == 1 else f"1 to {count}"
    coming = " More are on the way; picking now drops them." if more else ""
    return f"Pick a choice: click it or type its number ({numbers}), or type q to go back.{coming}"


def wrong_input_text(text: str, count: int) -> str:
    """The short message for an input that is neither a number shown nor ``q``."""
    shown = text if len(text) <= 40 else text[:37] + "..."
    numbers = "1" if count == 1 else f"a number from 1 to {count}"
    return f'"{shown}" is not a choice. Type {numbers}, or q to go back.'


def no_choices_text(record: RequestRecord) -> str:
    """Why there is nothing to pick (no valid answer, or the model failed)."""
    detail = f" ({record.message})" if record.message else ""
    if record.error:
        return f"The language model failed{detail}. Try again."
    note = retry_note(record)
    asked = f" It was asked again with the reasons ({note})." if note else ""
    return f"No valid choice was generated{detail}.{asked} Try rephrasing the request."


_TIMES = {1: "once", 2: "twice"}


def retry_note(record: RequestRecord) -> str:
    """E.g. ``retried once: not JSON (...)`` when the model was asked again; empty otherwise."""
    retries = sum(1 for attempt in record.attempts if attempt.number > 1)
    if not retries:
        return ""
    times = _TIMES.get(retries, f"{retries} times")
    return f"retried {times}: {'; '.join(record.retry_reasons) or 'no reason recorded'}"


def execution_text(number: int, execution: Execution) -> str:
    """The twin's verdict on choice ``number`` and what was started."""
    verdict = execution.verdict
    if verdict is not None and not verdict.passed:
        reasons = "; ".join(reason.message for reason in verdict.reasons) or "no reason given"
        return f"The twin rejected choice {number}: {reasons}. Pick another choice or type q."
    checked = "The twin accepted" if verdict is not None else "No twin checked"
    started = [f"transaction {execution.transaction}"] if execution.transaction else []
    started += [f"trigger {t}" for t in execution.triggers]
    if execution.emergency_stop:
        started.insert(0, f"emergency stop {execution.emergency_stop}")
    return f"{checked} choice {number}; running: {', '.join(started) or 'nothing'}."
