"""Multi-response choices (thesis §5.2.4): several answers, the user picks one.

The first answer is greedy (temperature 0), the rest are sampled at a higher
temperature; answers that mean the same plan are merged, answers that do
not parse or cannot run here are filtered out (and reported with their
reason), and if none is left the result says so plainly.

Order of generation (issue 17): the greedy answer is generated alone first
and the sampled ones follow in one batch, so :func:`stream_choices` can hand
out the greedy choice while the others are still being generated. On the
llama.cpp engine (2 cores, docs/benchmarks.md) the greedy answer alone is
ready in 0.55x the time a batch of three takes (a batch ends all its rows
together), and all three take 1.3x as long. ``ChoiceSettings.greedy_first=False``
asks for all of them in one call, as before.
"""

from __future__ import annotations

import json
from collections.abc import AsyncIterator, Sequence
from dataclasses import dataclass, field

from pydantic import AliasChoices, BaseModel, ConfigDict, Field

from .backends.base import Backend, GenerationRequest, Message
from .correction import FailedAnswer, corrected_chat
from .exceptions import InvalidResponse
from .parsing import Environment, check_response, parse_response
from .prompts import FewShotExample, system_prompt
from .sentences import describe
from .vocabulary import Response, response_schema

__all__ = ["Choice", "ChoiceSet", "ChoiceSettings", "Rejected", "generate_choices", "stream_choices"]


@dataclass(frozen=True)
class ChoiceSettings:
    """How choices are generated."""

    n: int = 3
    """Answers generated per request."""
    temperature: float = 0.7
    """Temperature of every answer after the first (the first is greedy)."""
    max_tokens: int = 384
    """Token limit per answer."""
    guided: bool = True
    """Constrain generation to the vocabulary's JSON schema."""
    prompt: str = "default"
    """System prompt variant (see :data:`~txrobot.llm.PROMPTS`)."""
    examples: tuple[FewShotExample, ...] = ()
    """Few-shot examples appended to the system prompt."""
    greedy_first: bool = True
    """Generate the greedy answer alone, then the sampled ones in one call (False: all in one call)."""

    def __post_init__(self) -> None:
        if not 1 <= self.n <= 10:
            raise ValueError(f"n must be within 1..10, got {self.n}")
        if not 0.0 < self.temperature <= 2.0:
            raise ValueError(f"temperature must be within (0, 2], got {self.temperature}")
        if not 1 <= self.max_tokens <= 4096:
            raise ValueError(f"max_tokens must be within 1..4096, got {self.max_tokens}")


class Choice(BaseModel):
    """One valid, distinct answer (as the API and the chat page show it: ``json`` is the answer)."""

    model_config = ConfigDict(populate_by_name=True)

    index: int
    """Position among the choices (0 = the greedy answer, if valid)."""
    response: Response = Field(validation_alias=AliasChoices("json", "response"), serialization_alias="json")
    """The parsed answer (``json`` in the API)."""
    sentences: list[str]
    """One human-readable sentence per entry."""
    temperatures: list[float]
    """The temperature of every generated answer merged into this one."""


class Rejected(BaseModel):
    """An answer that was filtered out."""

    text: str
    """What the model wrote."""
    reason: str
    """Why it cannot run."""
    kind: str
    """The error class: NotJSON, SchemaViolation, UnknownLocation, OutOfRange."""
    temperature: float
    """The temperature it was generated at."""


@dataclass
class ChoiceSet:
    """What one user request produced."""

    request: str
    """The user's text."""
    choices: list[Choice] = field(default_factory=list)
    """Valid distinct answers, greedy first."""
    rejected: list[Rejected] = field(default_factory=list)
    """Answers filtered out, with reasons."""

    @property
    def failures(self) -> list[FailedAnswer]:
        """The filtered-out answers with their reasons (what a correction turn tells the model)."""
        return [FailedAnswer(r.text, r.reason) for r in self.rejected]

    @property
    def message(self) -> str:
        """A plain summary, e.g. for the chat page."""
        if self.choices:
            merged = sum(len(c.temperatures) for c in self.choices) - len(self.choices)
            extra = f", {merged} duplicate(s) merged" if merged else ""
            dropped = f", {len(self.rejected)} invalid answer(s) filtered" if self.rejected else ""
            return f"{len(self.choices)} choice(s){extra}{dropped}"
        reasons = "; ".join(sorted({r.reason for r in self.rejected})) or "no answer"
        return f"The model gave no usable answer ({reasons}). Try rephrasing the request."


def chat_for(text: str, environment: Environment, settings: ChoiceSettings) -> tuple[Message, ...]:
    """The system prompt for ``environment`` and the user's ``text``."""
    locations = sorted(environment.locations)
    prompt = system_prompt(settings.prompt, locations=locations, examples=settings.examples)
    return (Message("system", prompt), Message("user", text))


async def generate_choices(
    backend: Backend,
    text: str,
    environment: Environment,
    settings: ChoiceSettings | None = None,
    *,
    corrections: Sequence[Sequence[FailedAnswer]] = (),
) -> ChoiceSet:
    """Generate, validate, merge and filter the answers to ``text``.

    ``corrections``: one entry per earlier attempt whose answers all failed, with why
    (:mod:`~txrobot.llm.correction`); each becomes a correction turn after the request.
    """
    result = ChoiceSet(request=text)
    async for partial in stream_choices(backend, text, environment, settings, corrections=corrections):
        result = partial
    return result


async def stream_choices(
    backend: Backend,
    text: str,
    environment: Environment,
    settings: ChoiceSettings | None = None,
    *,
    corrections: Sequence[Sequence[FailedAnswer]] = (),
) -> AsyncIterator[ChoiceSet]:
    """:func:`generate_choices` step by step: the result so far after each backend call.

    With ``settings.greedy_first`` (and ``n > 1``) it yields twice: after the greedy answer
    alone, then after the sampled ones; otherwise once. The same :class:`ChoiceSet` grows:
    choices already yielded keep their index, new ones are appended (a sampled answer equal to
    an earlier choice only adds its temperature to it).
    """
    settings = settings or ChoiceSettings()
    if not text.strip():
        raise ValueError("the request text is empty")
    messages = corrected_chat(chat_for(text, environment, settings), text, corrections)
    temperatures = [0.0] + [settings.temperature] * (settings.n - 1)
    schema = response_schema(bounded=True, locations=environment.locations) if settings.guided else None
    rounds = [temperatures[:1], temperatures[1:]] if settings.greedy_first else [temperatures]
    collector = _Collector(text, environment)
    for batch in filter(None, rounds):
        requests = [GenerationRequest(messages, t) for t in batch]
        answers = await backend.complete_many(requests, max_tokens=settings.max_tokens, schema=schema)
        for answer, temperature in zip(answers, batch, strict=True):
            collector.add(answer, temperature)
        yield collector.result


def collect_choices(
    text: str, answers: Sequence[str], temperatures: Sequence[float], environment: Environment
) -> ChoiceSet:
    """Validate ``answers`` (one per temperature), merge duplicates, keep the order."""
    collector = _Collector(text, environment)
    for answer, temperature in zip(answers, temperatures, strict=True):
        collector.add(answer, temperature)
    return collector.result


class _Collector:
    """Validates answers one at a time into a growing :class:`ChoiceSet` (duplicates merged)."""

    def __init__(self, text: str, environment: Environment) -> None:
        self.result = ChoiceSet(request=text)
        self._environment = environment
        self._by_key: dict[str, int] = {}

    def add(self, answer: str, temperature: float) -> None:
        try:
            response = parse_response(answer)
            check_response(response, self._environment)
        except InvalidResponse as exc:
            kind = type(exc).__name__
            self.result.rejected.append(
                Rejected(text=answer, reason=exc.message, kind=kind, temperature=temperature)
            )
            return
        key = json.dumps(response.model_dump(mode="json"), sort_keys=True)
        choices = self.result.choices
        if key in self._by_key:
            choices[self._by_key[key]].temperatures.append(temperature)
            return
        self._by_key[key] = len(choices)
        choices.append(
            Choice(
                index=len(choices),
                response=response,
                sentences=describe(response),
                temperatures=[temperature],
            )
        )
