"""The LLM service: user text → choices → the user's pick → twin verdict → execution.

It owns the user requests and their choices. It reaches the rest of the
control plane only through the bus (events ``llm.*``) and the async APIs of
the transaction and trigger services, the world view (named locations) and,
where present, the evaluation service (the digital twin).
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
from collections import OrderedDict
from typing import Any

from txrobot.llm import BackendError, Environment, translate
from txrobot.llm.backends import Backend
from txrobot.llm.choices import ChoiceSet, ChoiceSettings, generate_choices
from txrobot.services.exceptions import InvalidArgument, ServiceError
from txrobot.shared.bus import Bus
from txrobot.shared.clock import Clock, MonotonicClock
from txrobot.shared.timestamps import wall_time

from ._plan import Plan, plan_of, register_plan
from .collaborators import Evaluator, Locations, Transactions, Triggers
from .config import LLMServiceConfig
from .exceptions import Busy, NoSuchChoice, TwinUnavailable, UnknownRequest
from .records import Execution, RequestRecord, RequestState

__all__ = ["LLMService"]


class LLMService:
    """Turns plain-language requests into choices and runs the chosen one."""

    def __init__(
        self,
        bus: Bus,
        backend: Backend,
        *,
        transactions: Transactions,
        triggers: Triggers,
        world: Locations,
        evaluator: Evaluator | None = None,
        clock: Clock | None = None,
        config: LLMServiceConfig | None = None,
    ) -> None:
        self._bus, self.backend = bus, backend
        self._transactions, self._triggers, self._world = transactions, triggers, world
        self.evaluator = evaluator
        self._clock = clock or MonotonicClock()
        self.config = config or LLMServiceConfig()
        self._records: OrderedDict[str, RequestRecord] = OrderedDict()
        self._results: dict[str, ChoiceSet] = {}
        self._generated: dict[str, asyncio.Event] = {}
        self._ids = itertools.count(1)
        self._pending = 0
        self._tasks: set[asyncio.Task] = set()

    def environment(self) -> Environment:
        """What answers are checked against now: the map's named locations."""
        return Environment.of(self._world.locations)

    async def submit(self, text: str, *, settings: ChoiceSettings | None = None) -> RequestRecord:
        """Accept a request and start generating its choices in the background."""
        text = self._check_text(text)
        if self._pending >= self.config.max_pending:
            raise Busy(f"{self._pending} requests are generating; try again later", limit=self._pending)
        record = RequestRecord(id=f"request-{next(self._ids)}", text=text, created_at=wall_time())
        self._remember(record)
        self._pending += 1
        await self._publish("llm.request.received", record)
        task = asyncio.create_task(self._generate(record, settings or self.config.choices))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return record

    async def request(self, text: str, *, settings: ChoiceSettings | None = None) -> RequestRecord:
        """Accept a request and wait for its choices."""
        record = await self.submit(text, settings=settings)
        return await self.wait(record.id)

    async def wait(self, request_id: str, timeout: float | None = None) -> RequestRecord:
        """The request once it has left ``generating`` (or as it is after ``timeout``)."""
        record = self.get(request_id)
        generated = self._generated.get(request_id)
        if record.state is RequestState.GENERATING and generated is not None:
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(timeout):
                    await generated.wait()
        return record

    def get(self, request_id: str) -> RequestRecord:
        """The request ``request_id``."""
        record = self._records.get(request_id)
        if record is None:
            raise UnknownRequest(f"no request {request_id!r}", request=request_id)
        return record

    def list(self, limit: int = 100) -> list[RequestRecord]:
        """The newest requests first."""
        return list(reversed(self._records.values()))[:limit]

    async def choose(self, request_id: str, index: int) -> Execution:
        """Evaluate choice ``index`` on the twin and, if it passes, register it."""
        record = self.get(request_id)
        result = self._results.get(request_id)
        if record.state is RequestState.READY and (result is None or not 0 <= index < len(result.choices)):
            raise NoSuchChoice(f"request {request_id} has no choice {index}", request=request_id, index=index)
        record.move(RequestState.EVALUATING, "choose")
        assert result is not None
        execution = Execution(request=request_id, choice=index)
        record.executions.append(execution)
        await self._publish("llm.choice.selected", record, choice=index)
        try:
            translation = translate(
                result.choices[index].response,
                priority=self.config.priority,
                label=request_id,
                trigger_mode=self.config.trigger_mode,
            )
            plan = plan_of(translation, self._transactions, self._triggers)
            if not await self._evaluate(record, execution, plan):
                record.move(RequestState.READY, "choose")
                return execution
            await register_plan(plan, execution, self._transactions, self._triggers)
        except BaseException:
            if record.state is RequestState.EVALUATING:
                record.move(RequestState.READY, "choose")
            raise
        record.move(RequestState.EXECUTED, "choose")
        await self._publish("llm.executed", record, execution=execution.model_dump(mode="json"))
        return execution

    async def stop(self) -> None:
        """Cancel generations in progress; idempotent."""
        for task in list(self._tasks):
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks.clear()

    # -- internals ----------------------------------------------------------

    def _check_text(self, text: object) -> str:
        if not isinstance(text, str) or not text.strip():
            raise InvalidArgument("the request text is empty", field="text")
        if len(text) > self.config.max_text_chars:
            raise InvalidArgument(
                f"the request text is longer than {self.config.max_text_chars} characters", field="text"
            )
        return text.strip()

    def _remember(self, record: RequestRecord) -> None:
        self._records[record.id] = record
        self._generated[record.id] = asyncio.Event()
        while len(self._records) > self.config.history:
            old, _ = self._records.popitem(last=False)
            self._results.pop(old, None)
            self._generated.pop(old, None)

    async def _generate(self, record: RequestRecord, settings: ChoiceSettings) -> None:
        try:
            result = await generate_choices(self.backend, record.text, self.environment(), settings)
        except (BackendError, ValueError) as exc:
            record.error = str(exc)
            record.message = f"The language model failed: {exc}"
            record.move(RequestState.FAILED, "generate")
            await self._publish("llm.failed", record, error=record.error)
            return
        finally:
            self._pending -= 1
            self._wake_waiters(record)
        self._results[record.id] = result
        record.fill(result)
        self._wake_waiters(record)
        data = record.model_dump(mode="json", by_alias=True, include={"choices", "rejected", "message"})
        await self._publish("llm.choices.ready", record, **data)

    def _wake_waiters(self, record: RequestRecord) -> None:
        generated = self._generated.get(record.id)
        if generated is not None and record.state is not RequestState.GENERATING:
            generated.set()

    async def _evaluate(self, record: RequestRecord, execution: Execution, plan: Plan) -> bool:
        if self.evaluator is None or not self.config.evaluate or plan.empty:
            return True  # no twin here, or nothing for it to run (an emergency stop alone)
        try:
            verdict = await self.evaluator.evaluate(plan.transaction, plan.triggers)
        except ServiceError:
            raise
        except Exception as exc:  # the twin itself broke: nothing runs
            raise TwinUnavailable(f"the twin could not evaluate the plan: {exc}", request=record.id) from exc
        execution.verdict = verdict
        payload = verdict.model_dump(mode="json")
        await self._publish("llm.verdict", record, choice=execution.choice, verdict=payload)
        return verdict.passed

    async def _publish(self, topic: str, record: RequestRecord, **extra: Any) -> None:
        payload = {"request": record.id, "state": record.state.value, "text": record.text, **extra}
        await self._bus.publish(topic, payload, source="llm")
