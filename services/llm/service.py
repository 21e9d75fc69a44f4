"""The LLM service: user text → choices → the user's pick → twin verdict → execution.

It owns the user requests and their choices. It reaches the rest of the
control plane only through the bus (events ``llm.*``) and the async APIs of
the transaction and trigger services, the world view (named locations) and,
where present, the evaluation service (the digital twin).

With a store, every request record (text, choices, rejected answers,
executions with their verdicts, state) is kept in the ``llm_requests``
collection as it changes; the API-facing calls return only once the change
is committed, and :meth:`LLMService.start` brings the records back. A request
a restart cut off (generating or evaluating) comes back ``failed`` with the
reason ``"gateway restarted"``.

Greedy first (issue 17): the first attempt's greedy answer is generated alone
and, once it has passed parsing and the environment checks, joins the
record's ``choices`` at once (``llm.choice.ready``, one choice with its
index) while the request is still ``generating``; the sampled answers follow
in one batch and join as they pass, then ``llm.choices.ready`` ends it. A
choice may be picked as soon as it is on offer: the answers still being
generated are then dropped (neither offered nor kept), and the offer is what
had arrived. Correction turns offer their choices together.

Self-correction: when no answer of a request can run (each failed parsing or
an environment check, or the twin rejected every choice on offer), the model
is asked again with the reasons (:mod:`txrobot.llm.correction`), at most
``config.retries`` times within ``config.retry_budget_s``; every attempt is
kept on the record and announced as ``llm.retry``.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import json
import logging
import time
from collections import OrderedDict
from typing import Any

from txrobot.llm import BackendError, Environment, translate
from txrobot.llm.backends import Backend
from txrobot.llm.choices import ChoiceSet, ChoiceSettings, generate_choices, stream_choices
from txrobot.llm.correction import FailedAnswer, plain_reasons
from txrobot.services.durable import Durable
from txrobot.services.exceptions import InvalidArgument, ServiceError
from txrobot.shared.bus import Bus
from txrobot.shared.clock import Clock, MonotonicClock
from txrobot.shared.store import Store
from txrobot.shared.timestamps import wall_time
from txrobot.shared.verdict import Verdict

from ._plan import Plan, plan_of, register_plan
from .collaborators import Evaluator, Locations, Transactions, Triggers
from .config import LLMServiceConfig
from .exceptions import Busy, NoSuchChoice, TwinUnavailable, UnknownRequest
from .records import Attempt, Execution, RequestRecord, RequestState
from .status import LLMStatus, backend_status

__all__ = ["COLLECTION", "RESTART_REASON", "LLMService"]

COLLECTION = "llm_requests"
RESTART_REASON = "gateway restarted"
_PREFIX = "request-"

log = logging.getLogger(__name__)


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
        store: Store | None = None,
    ) -> None:
        """``store``: where the request records are kept; :meth:`start` restores them."""
        self._bus, self.backend = bus, backend
        self._transactions, self._triggers, self._world = transactions, triggers, world
        self.evaluator = evaluator
        self._clock = clock or MonotonicClock()
        self.config = config or LLMServiceConfig()
        self._records: OrderedDict[str, RequestRecord] = OrderedDict()
        self._generated: dict[str, asyncio.Event] = {}
        self._offered: dict[str, asyncio.Event] = {}  # set once a choice is on offer (or generation ended)
        self._cut: set[str] = set()  # requests picked while their first attempt was still generating
        self._settings: dict[str, ChoiceSettings] = {}  # what each request generates with (for retries)
        self._ids = itertools.count(1)
        self._pending = 0
        self._tasks: set[asyncio.Task] = set()
        self._durable = Durable(store, COLLECTION)
        self._restored = False
        self._restoring = asyncio.Lock()

    async def start(self) -> None:
        """Bring back the stored requests (idempotent; the async calls do it too if nobody did)."""
        async with self._restoring:
            if self._restored:
                return
            self._restored = True
            if self._durable.kept:
                await self._restore()

    def environment(self) -> Environment:
        """What answers are checked against now: the map's named locations."""
        return Environment.of(self._world.locations)

    async def submit(
        self, text: str, *, settings: ChoiceSettings | None = None, fewshot: str | None = None
    ) -> RequestRecord:
        """Accept a request and start generating its choices in the background.

        ``fewshot``: the name of the few-shot set ``settings.examples`` holds, for the record ("": no
        examples; None: the configured set, ``config.fewshot``).
        """
        text = self._check_text(text)
        await self.start()
        if self._pending >= self.config.max_pending:
            raise Busy(f"{self._pending} requests are generating; try again later", limit=self._pending)
        n = next(self._ids)
        self._durable.count(n)  # ids are never reused, across restarts too
        named = self.config.fewshot if fewshot is None else fewshot
        record = RequestRecord(id=f"{_PREFIX}{n}", text=text, created_at=wall_time(), fewshot=named or None)
        self._remember(record)
        self._settings[record.id] = settings or self.config.choices
        self._pending += 1
        await self._publish("llm.request.received", record)
        task = asyncio.create_task(self._generate(record, settings or self.config.choices))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        await self._durable.commit()  # acknowledged only once committed
        return record

    async def request(
        self, text: str, *, settings: ChoiceSettings | None = None, fewshot: str | None = None
    ) -> RequestRecord:
        """Accept a request and wait for its choices (``fewshot`` as for :meth:`submit`)."""
        record = await self.submit(text, settings=settings, fewshot=fewshot)
        return await self.wait(record.id)

    async def wait(
        self, request_id: str, timeout: float | None = None, *, first: bool = False
    ) -> RequestRecord:
        """The request once it has left ``generating`` (or as it is after ``timeout``).

        ``first``: already once it offers a choice (the greedy one, while the rest are generated).
        """
        await self.start()
        record = self.get(request_id)
        done = (self._offered if first else self._generated).get(request_id)
        if record.state is RequestState.GENERATING and done is not None:
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(timeout):
                    await done.wait()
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

    # -- awaitable reads (what the gateway awaits, here or over the bus) ------

    async def record(self, request_id: str) -> RequestRecord:
        """The request ``request_id`` (:meth:`get`, awaitable)."""
        await self.start()
        return self.get(request_id)

    async def records(self, limit: int = 100) -> list[RequestRecord]:
        """The newest requests first (:meth:`list`, awaitable)."""
        if limit < 1:
            raise InvalidArgument(f"limit must be at least 1, got {limit}", field="limit")
        await self.start()
        return self.list(limit)

    async def defaults(self) -> ChoiceSettings:
        """What a request generates with unless it says otherwise (``config.choices``)."""
        return self.config.choices

    async def status(self) -> LLMStatus:
        """The backend (its readiness too) and the defaults, as ``GET /llm`` shows them.

        A backend whose generation runs elsewhere (:class:`~txrobot.services.remote.RemoteBackend`)
        says itself how it stands (``describe()``): the workers' backend, not the proxy.
        """
        describe = getattr(self.backend, "describe", None)
        backend = await describe() if describe is not None else backend_status(self.backend)
        settings = self.config.choices
        return LLMStatus(
            **backend.model_dump(),
            settings={
                "n": settings.n,
                "temperature": settings.temperature,
                "max_tokens": settings.max_tokens,
                "guided": settings.guided,
                "prompt": settings.prompt,
                "fewshot": self.config.fewshot or None,
                "examples": len(settings.examples),
            },
        )

    async def choose(self, request_id: str, index: int) -> Execution:
        """Evaluate choice ``index`` on the twin and, if it passes, register it."""
        await self.start()
        record = self.get(request_id)
        offering = record.state is RequestState.READY or record.offering
        if offering and not 0 <= index < len(record.choices):
            raise NoSuchChoice(f"request {request_id} has no choice {index}", request=request_id, index=index)
        early = record.state is RequestState.GENERATING
        record.move(RequestState.EVALUATING, "choose")
        if early:  # picked while the rest were generated: they are dropped, the offer is what arrived
            self._cut.add(record.id)
            record.message = _offered_message(record, "picked before the rest were generated")
            self._wake_waiters(record)
        execution = Execution(request=request_id, choice=index, attempt=record.attempt)
        record.executions.append(execution)
        try:
            return await self._run_choice(record, execution)
        finally:
            await self._durable.commit()  # every outcome (executed, refused, failed) is kept first

    async def _run_choice(self, record: RequestRecord, execution: Execution) -> Execution:
        self._save(record)
        await self._publish("llm.choice.selected", record, choice=execution.choice)
        try:
            translation = translate(
                record.choices[execution.choice].response,
                priority=self.config.priority,
                label=record.id,
                trigger_mode=self.config.trigger_mode,
            )
            plan = plan_of(translation, self._transactions, self._triggers)
            if not await self._evaluate(record, execution, plan):
                if self._twin_rejected_all(record) and self._may_correct(record):
                    await self._correct_after_twin(record)
                else:
                    record.move(RequestState.READY, "choose")
                    self._save(record)
                return execution
            await register_plan(plan, execution, self._transactions, self._triggers)
        except BaseException:
            if record.state in (RequestState.EVALUATING, RequestState.GENERATING):
                record.move(RequestState.READY, "choose")
                self._save(record)
                self._wake_waiters(record)
            raise
        record.move(RequestState.EXECUTED, "choose")
        self._save(record)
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
        self._offered[record.id] = asyncio.Event()
        self._save(record)
        self._forget_oldest()

    def _forget_oldest(self) -> None:
        while len(self._records) > self.config.history:
            old, _ = self._records.popitem(last=False)
            self._generated.pop(old, None)
            self._offered.pop(old, None)
            self._settings.pop(old, None)
            self._durable.drop(old)

    def _save(self, record: RequestRecord) -> None:
        """Submit the record as it is now (call it right before the event announcing the change)."""
        if record.id in self._records:  # a record the history already forgot stays forgotten
            self._durable.save(record.id, record.model_dump(mode="json"))

    async def _generate(self, record: RequestRecord, settings: ChoiceSettings) -> None:
        try:
            await self._produce(record, settings)
        finally:
            self._cut.discard(record.id)
            try:
                await self._durable.commit()  # a waiter answers only once the outcome is committed
            finally:
                self._wake_waiters(record)

    async def _produce(self, record: RequestRecord, settings: ChoiceSettings) -> None:
        try:
            attempt, started = self._begin(record, "first", []), _now()
            try:
                result = await self._stream(record, attempt, settings)
            except (BackendError, ValueError) as exc:
                self._end(attempt, started, error=str(exc))
                record.error = str(exc)
                record.message = f"The language model failed: {exc}"
                record.move(RequestState.FAILED, "generate")
                self._save(record)
                await self._publish("llm.failed", record, error=record.error)
                return
            self._end(attempt, started, result)
            if record.id in self._cut:
                self._save(record)  # picked early: the choice runs; nothing more is offered
                return
            if not result.choices and self._may_correct(record):
                result = await self._correct(record, settings, "generation") or result
        finally:
            self._pending -= 1
        record.fill(result)
        await self._announce_choices(record)

    async def _stream(self, record: RequestRecord, attempt: Attempt, settings: ChoiceSettings) -> ChoiceSet:
        """The first attempt: each choice joins the record as soon as it passed (``llm.choice.ready``).

        A failure after a choice was offered ends the attempt with what was offered; a pick ends
        it too (the answers of the call in progress are dropped).
        """
        result = ChoiceSet(request=record.text)
        stream = stream_choices(self.backend, record.text, self.environment(), settings)
        try:
            async with contextlib.aclosing(stream):
                async for result in stream:
                    if record.id in self._cut:
                        break
                    await self._offer(record, attempt, result)
                    if record.id in self._cut:
                        break
        except (BackendError, ValueError) as exc:
            if not attempt.choices:
                raise
            attempt.error = f"the language model failed after {len(attempt.choices)} choice(s): {exc}"
            log.warning("request %s: %s", record.id, attempt.error)
        del result.choices[len(attempt.choices) :]  # what was not offered is dropped
        return result

    async def _offer(self, record: RequestRecord, attempt: Attempt, result: ChoiceSet) -> None:
        """Put the choices of ``result`` the record does not have yet on offer, one event each."""
        new = [choice.model_copy(deep=True) for choice in result.choices[len(record.choices) :]]
        if not new:
            return
        record.choices.extend(new)
        attempt.choices = [choice.model_copy(deep=True) for choice in record.choices]  # the attempt on offer
        record.message = _offered_message(record, "more are being generated")
        self._save(record)  # kept and announced in the same step
        for choice in new:
            await self._publish(
                "llm.choice.ready",
                record,
                index=choice.index,
                choice=choice.model_dump(mode="json", by_alias=True),
                attempt=attempt.number,
            )
        self._offered[record.id].set()

    async def _announce_choices(self, record: RequestRecord) -> None:
        self._save(record)  # kept and announced in the same step
        data = record.model_dump(mode="json", by_alias=True, include={"choices", "rejected", "message"})
        await self._publish("llm.choices.ready", record, **data, attempt=record.attempt)

    # -- self-correction ----------------------------------------------------

    def _begin(self, record: RequestRecord, cause: str, reasons: list[str]) -> Attempt:
        attempt = Attempt(number=len(record.attempts) + 1, cause=cause, reasons=reasons)
        record.attempts.append(attempt)
        return attempt

    def _end(
        self, attempt: Attempt, started: float, result: ChoiceSet | None = None, *, error: str | None = None
    ) -> None:
        attempt.seconds = round(_now() - started, 3)
        attempt.error = error or attempt.error  # a failure after a choice was offered stays told
        if result is not None:
            attempt.choices = [choice.model_copy(deep=True) for choice in result.choices]
            attempt.rejected = [rejected.model_copy() for rejected in result.rejected]

    def _may_correct(self, record: RequestRecord) -> bool:
        """Whether a correction turn is left: retries and time, and reasons to give."""
        corrections = [a for a in record.attempts if a.number > 1]
        if len(corrections) >= self.config.retries or any(a.error for a in record.attempts):
            return False
        failures = self._failures(record)
        return self._budget_left(record) > 0 and bool(failures and failures[-1])

    def _budget_left(self, record: RequestRecord) -> float:
        spent = sum(a.seconds or 0.0 for a in record.attempts if a.number > 1)
        return self.config.retry_budget_s - spent

    def _failures(self, record: RequestRecord) -> list[list[FailedAnswer]]:
        """Per attempt, its answers that failed and why: the parser's or a check's reason, the twin's."""
        return [
            [FailedAnswer(r.text, r.reason) for r in attempt.rejected] + _twin_failures(record, attempt)
            for attempt in record.attempts
        ]

    def _twin_rejected_all(self, record: RequestRecord) -> bool:
        """Whether the twin rejected every choice on offer (each was picked and failed there)."""
        current = record.attempt
        rejected = {
            e.choice
            for e in record.executions
            if e.attempt == current and e.verdict is not None and not e.verdict.passed
        }
        return bool(record.choices) and rejected >= set(range(len(record.choices)))

    async def _correct(self, record: RequestRecord, settings: ChoiceSettings, cause: str) -> ChoiceSet | None:
        """Correction turns until one offers a choice or none is left; the last finished result, if any."""
        result = None
        while self._may_correct(record):
            turns = [failed for failed in self._failures(record) if failed]
            budget = self._budget_left(record)
            attempt, started = self._begin(record, cause, plain_reasons(turns[-1])), _now()
            self._save(record)
            await self._publish(
                "llm.retry", record, attempt=attempt.number, cause=cause, reasons=attempt.reasons
            )
            try:
                async with asyncio.timeout(budget):
                    result = await generate_choices(
                        self.backend, record.text, self.environment(), settings, corrections=turns
                    )
            except TimeoutError:
                bound = f"{self.config.retry_budget_s:g} s"
                self._end(attempt, started, error=f"cut off: the corrections' time bound of {bound} passed")
                break
            except (BackendError, ValueError) as exc:
                self._end(attempt, started, error=f"the language model failed: {exc}")
                break
            self._end(attempt, started, result)
            if result.choices:
                break
        self._save(record)
        return result

    async def _correct_after_twin(self, record: RequestRecord) -> None:
        """The twin rejected every choice on offer: a correction turn in place of the choices."""
        record.move(RequestState.GENERATING, "choose")
        self._generated[record.id] = asyncio.Event()  # waiters wait for the new choices
        self._offered[record.id] = asyncio.Event()
        self._pending += 1
        try:
            settings = self._settings.get(record.id, self.config.choices)
            result = await self._correct(record, settings, "twin")
        finally:
            self._pending -= 1
        record.take_correction(result or ChoiceSet(request=record.text))
        await self._announce_choices(record)
        self._wake_waiters(record)

    async def _restore(self) -> None:
        """Bring back the kept records, oldest first; a request a restart cut off becomes failed."""
        last = await self._durable.counter()
        records = []
        for key, doc in (await self._durable.load()).items():
            try:
                records.append(RequestRecord.model_validate(doc))
            except ValueError as exc:
                log.warning("stored LLM request %s is not readable and was dropped: %s", key, exc)
                self._durable.drop(key)
        records.sort(key=lambda r: _number(r.id))
        for record in records:
            last = max(last, _number(record.id))
            self._records[record.id] = record
            if record.interrupted:
                record.fail_restarted(RESTART_REASON)
                self._save(record)
        self._forget_oldest()
        self._ids = itertools.count(last + 1)
        await self._durable.commit()

    def _wake_waiters(self, record: RequestRecord) -> None:
        if record.state is RequestState.GENERATING:
            return
        for waiting in (self._generated, self._offered):
            event = waiting.get(record.id)
            if event is not None:
                event.set()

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


def _now() -> float:
    """Monotonic seconds (the attempts' durations and the corrections' time bound)."""
    return time.monotonic()


def _offered_message(record: RequestRecord, then: str) -> str:
    """E.g. ``1 choice(s) so far; more are being generated``."""
    return f"{len(record.choices)} choice(s) so far; {then}"


def _twin_failures(record: RequestRecord, attempt: Attempt) -> list[FailedAnswer]:
    """The choices of ``attempt`` the twin rejected, each with the twin's reasons."""
    failed: dict[int, FailedAnswer] = {}  # a choice picked twice is told once
    for execution in record.executions:
        verdict = execution.verdict
        if execution.attempt != attempt.number or verdict is None or verdict.passed:
            continue
        if execution.choice < len(attempt.choices):
            answer = json.dumps(attempt.choices[execution.choice].response.model_dump(mode="json"))
            failed[execution.choice] = FailedAnswer(answer, _twin(verdict))
    return list(failed.values())


def _twin(verdict: Verdict) -> str:
    """The twin's reasons in plain words, with their failure codes."""
    parts = [f"{reason.message} ({reason.code.value})" for reason in verdict.reasons] or ["no reason given"]
    return "the digital twin rejected it: " + "; ".join(parts)


def _number(request_id: str) -> int:
    """The sequence number in ``request-N`` (0 for anything else)."""
    tail = request_id.removeprefix(_PREFIX)
    return int(tail) if tail.isdigit() else 0
