"""What the LLM service keeps per user request, and its lifecycle."""

from __future__ import annotations

from enum import StrEnum

from pydantic import BaseModel, Field

from txrobot.llm.choices import Choice, ChoiceSet, Rejected
from txrobot.shared.timestamps import Timestamp
from txrobot.shared.verdict import Verdict

from .exceptions import InvalidTransition

__all__ = ["Attempt", "Execution", "RequestRecord", "RequestState"]


class RequestState(StrEnum):
    """generating → ready | no_choices | failed; ready → evaluating → executed | ready (twin said no).

    generating → evaluating: a choice picked while the rest are still generated (greedy first).
    """

    GENERATING = "generating"
    READY = "ready"
    NO_CHOICES = "no_choices"
    FAILED = "failed"
    EVALUATING = "evaluating"
    EXECUTED = "executed"


_ALLOWED = {
    RequestState.GENERATING: {
        RequestState.READY,
        RequestState.NO_CHOICES,
        RequestState.FAILED,
        RequestState.EVALUATING,  # only while a choice is on offer (RequestRecord.offering)
    },
    RequestState.READY: {RequestState.EVALUATING},
    RequestState.EVALUATING: {RequestState.EXECUTED, RequestState.READY, RequestState.GENERATING},
}
# evaluating → generating: the twin rejected the last choice on offer and a correction turn runs


class Attempt(BaseModel):
    """One round of generation for a request: the first, or a correction turn (self-correction)."""

    number: int
    """1: the first generation; 2, 3, ...: the correction turns."""
    cause: str = "first"
    """What made it necessary: ``first``; ``generation`` (no answer could run) or ``twin`` (the twin
    rejected every choice on offer)."""
    reasons: list[str] = Field(default_factory=list)
    """Why the previous attempt's answers failed, in plain words, as the model was told (empty: first)."""
    choices: list[Choice] = Field(default_factory=list)
    """The valid, distinct answers it produced."""
    rejected: list[Rejected] = Field(default_factory=list)
    """The answers it filtered out, with their reasons."""
    seconds: float | None = None
    """How long it took (None: still running, or cut off by a restart)."""
    error: str | None = None
    """Why it produced nothing (the backend failed, the time bound cut it off), or None."""


class Execution(BaseModel):
    """The outcome of choosing an answer: the twin's verdict, then what was registered."""

    request: str
    choice: int
    attempt: int = 1
    """The attempt whose choices ``choice`` indexes (a correction turn offers new choices)."""
    verdict: Verdict | None = None
    """The twin's verdict (None: not evaluated, no twin present)."""
    executed: bool = False
    """Whether the answer was registered with the control plane."""
    emergency_stop: str | None = None
    transaction: str | None = None
    triggers: list[str] = Field(default_factory=list)


class RequestRecord(BaseModel):
    """A user request: its choices and what became of them."""

    id: str
    text: str
    state: RequestState = RequestState.GENERATING
    created_at: Timestamp
    """When it was received (wall clock; RFC 3339 in JSON)."""
    message: str = ""
    choices: list[Choice] = Field(default_factory=list)
    rejected: list[Rejected] = Field(default_factory=list)
    executions: list[Execution] = Field(default_factory=list)
    """Every choice tried, in order (a twin rejection lets the user pick again)."""
    attempts: list[Attempt] = Field(default_factory=list)
    """Every generation round, first and correction turns, in order (empty in records from before)."""
    fewshot: str | None = None
    """The few-shot set its prompt carried, by the name it was asked for (None: no examples, or a
    record from before this field)."""
    error: str | None = None

    def move(self, target: RequestState, call: str) -> None:
        """Change state, or :class:`InvalidTransition` naming ``call``."""
        early = self.state is RequestState.GENERATING and target is RequestState.EVALUATING
        if target not in _ALLOWED.get(self.state, set()) or (early and not self.offering):
            raise InvalidTransition(
                f"{call}: request {self.id} is {self.state.value}, cannot become {target.value}",
                request=self.id,
                state=self.state.value,
                call=call,
            )
        self.state = target

    @property
    def offering(self) -> bool:
        """Generating, and the attempt in progress already offers a choice (its greedy one)."""
        return (
            self.state is RequestState.GENERATING
            and bool(self.attempts)
            and bool(self.attempts[-1].choices)
            and self.attempts[-1].seconds is None
        )

    @property
    def interrupted(self) -> bool:
        """Whether work on it was in progress (generating or evaluating), so a restart cut it off."""
        return self.state in (RequestState.GENERATING, RequestState.EVALUATING)

    def fail_restarted(self, reason: str) -> None:
        """Mark a request a restart cut off as failed (outside the lifecycle: its work is lost)."""
        self.state = RequestState.FAILED
        self.error = reason
        self.message = f"The request was cut off: {reason}. Send it again."

    @property
    def attempt(self) -> int:
        """The number of the attempt whose choices are on offer (1 in records from before attempts)."""
        offering = [a.number for a in self.attempts if a.choices]
        return offering[-1] if offering else 1

    @property
    def retry_reasons(self) -> list[str]:
        """Every distinct reason the model was given in a correction turn, in order."""
        return list(dict.fromkeys(r for a in self.attempts for r in a.reasons))

    def fill(self, result: ChoiceSet) -> None:
        """Take the generated choices."""
        self.choices = [choice.model_copy(deep=True) for choice in result.choices]
        self.rejected = [rejected.model_copy() for rejected in result.rejected]
        self.message = result.message
        self.move(RequestState.READY if result.choices else RequestState.NO_CHOICES, "generate")

    def take_correction(self, result: ChoiceSet) -> None:
        """After a twin-triggered correction turn: offer its choices, or keep the rejected ones."""
        if result.choices:
            self.fill(result)
        else:
            self.move(RequestState.READY, "choose")  # nothing new runs; the user may still quit
