"""A scripted language model: canned answers, over the real Backend interface."""

from __future__ import annotations

import asyncio
from collections.abc import Iterable
from typing import Any

from txrobot.llm.backends import Backend, Message

KITCHEN = '[{"Direct":{"instructions":[{"LoomoDrivesTo":{"NamedLocation":"kitchen"}}]}}]'
BEDROOM = '[{"Direct":{"instructions":[{"LoomoDrivesTo":{"NamedLocation":"bedroom"}}]}}]'
GARAGE = '[{"Direct":{"instructions":[{"LoomoDrivesTo":{"NamedLocation":"garage"}}]}}]'
STOP = '[{"Direct":{"instructions":["StartingEmergencyStop"]}}]'
GREET_ON_PERSON = (
    '[{"EventBased":{"event":"PersonDetected","instructions":[{"LoomoSpeaks":"Hello!"}]}},'
    '{"Direct":{"instructions":[{"LoomoDrivesTo":{"NamedLocation":"kitchen"}}]}}]'
)


class ScriptedBackend(Backend):
    """Answers from a queue (or the same answers for every request, if ``cycle``)."""

    def __init__(self, answers: Iterable[str], *, cycle: bool = False, delay: float = 0.0) -> None:
        self.answers = list(answers)
        self.cycle = cycle
        self.delay = delay
        self.calls: list[dict[str, Any]] = []
        self._next = 0

    async def complete(
        self,
        messages: list[Message],
        *,
        temperature: float = 0.0,
        max_tokens: int = 512,
        schema: dict[str, Any] | None = None,
    ) -> str:
        self.calls.append({"messages": messages, "temperature": temperature, "schema": schema})
        if self.delay:
            await asyncio.sleep(self.delay)
        if self._next >= len(self.answers):
            if not self.cycle:
                raise AssertionError("the scripted backend ran out of answers")
            self._next = 0
        answer = self.answers[self._next]
        self._next += 1
        return answer


class GatedBackend(ScriptedBackend):
    """A scripted backend whose sampled rounds (every temperature > 0) wait until ``gate`` is set."""

    def __init__(self, answers: Iterable[str], **options: Any) -> None:
        super().__init__(answers, **options)
        self.gate = asyncio.Event()
        self.rounds: list[list[float]] = []

    async def complete_many(self, requests, *, max_tokens=512, schema=None) -> list[str]:
        self.rounds.append([r.temperature for r in requests])
        if all(r.temperature > 0 for r in requests):
            await self.gate.wait()
        return await super().complete_many(requests, max_tokens=max_tokens, schema=schema)
