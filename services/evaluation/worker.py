"""Twin evaluations shared among worker processes: a queue group on the bus.

:func:`serve_evaluations` answers requests on :data:`EVALUATION_TOPIC` in the
queue group :data:`EVALUATION_GROUP`, so each request goes to one of however
many workers run (on a NATS bus: one of the processes), and adding a worker
adds throughput. :class:`RemoteEvaluator` is the caller's side: it is the LLM
service's ``Evaluator`` (:class:`txrobot.services.llm.collaborators.Evaluator`),
a bus request per evaluation.

Wire form: the request's payload is ``{"transaction": <Transaction JSON> | null,
"triggers": [<Trigger JSON>, ...]}``; the answer is ``{"verdict": <Verdict JSON>}``
or ``{"error": ...}`` in the RPC layer's error form
(:mod:`txrobot.services.remote.error_wire`): the worker's error, any exception,
is raised again by the caller as the same class, or its nearest base the caller
knows (a plan the worker refuses raises the same
:class:`~txrobot.services.exceptions.InvalidArgument`). No worker answering in
time is a :class:`~txrobot.shared.bus.RequestTimeout` that says so.

The worker evaluates on its own :class:`EvaluationService`, i.e. against the
world that service sees; a checked value arrives as plain JSON and is checked
there again.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from pydantic import BaseModel, ValidationError

from txrobot.services.checked import Checked
from txrobot.services.exceptions import InvalidArgument, ServiceError
from txrobot.services.remote import decode_error, encode_error
from txrobot.services.transaction import TransactionInput
from txrobot.services.trigger import TriggerInput
from txrobot.shared.bus import Bus, BusError, RequestTimeout
from txrobot.shared.models import Event
from txrobot.shared.verdict import Verdict

__all__ = [
    "EVALUATION_GROUP",
    "EVALUATION_TOPIC",
    "Evaluations",
    "RemoteEvaluator",
    "WorkerConfig",
    "serve_evaluations",
]

EVALUATION_TOPIC = "evaluation.evaluate"
"""The topic evaluation requests go to."""
EVALUATION_GROUP = "evaluation"
"""The queue group of the evaluation workers."""

_log = logging.getLogger(__name__)


class Evaluations(Protocol):
    """What a worker serves: the evaluation service's ``evaluate``."""

    async def evaluate(
        self, transaction: TransactionInput | None = None, triggers: Sequence[TriggerInput] = ()
    ) -> Verdict:
        """The twin's verdict."""


@runtime_checkable
class _Flushable(Protocol):
    async def flush(self, timeout: float = ...) -> None: ...


@dataclass(frozen=True)
class WorkerConfig:
    """How one evaluation worker takes requests."""

    concurrency: int = 2
    """Evaluations one worker runs at once (1..64); they share its event loop and CPU."""
    queue_size: int = 256
    """Requests waiting in one worker (1..100000); beyond, the oldest is dropped (its caller times out)."""

    def __post_init__(self) -> None:
        if not 1 <= self.concurrency <= 64:
            raise ValueError(f"concurrency must be within 1..64, got {self.concurrency}")
        if not 1 <= self.queue_size <= 100_000:
            raise ValueError(f"queue_size must be within 1..100000, got {self.queue_size}")


async def serve_evaluations(
    bus: Bus,
    service: Evaluations,
    *,
    config: WorkerConfig | None = None,
    started: asyncio.Event | None = None,
    source: str = EVALUATION_GROUP,
) -> None:
    """Answer evaluation requests on ``bus`` until cancelled (or the bus closes).

    ``started`` is set once the worker's subscription is in place (on NATS:
    known to the server, so other processes' requests reach it); ``source``
    names the worker in its answers.
    """
    config = config or WorkerConfig()
    slots = asyncio.Semaphore(config.concurrency)
    running: set[asyncio.Task[None]] = set()
    async with bus.subscribe(EVALUATION_TOPIC, group=EVALUATION_GROUP, maxsize=config.queue_size) as requests:
        if isinstance(bus, _Flushable):
            await bus.flush()
        if started is not None:
            started.set()
        try:
            async for request in requests:
                await slots.acquire()
                task = asyncio.create_task(_answer(bus, service, request, source))
                running.add(task)
                task.add_done_callback(lambda done: (running.discard(done), slots.release()))
        finally:
            for task in running:
                task.cancel()


async def _answer(bus: Bus, service: Evaluations, request: Event, source: str) -> None:
    if not request.reply_to:  # a plain publish: nobody would hear the verdict
        _log.warning("an evaluation request without a reply topic from %r", request.source)
        return
    try:
        transaction, triggers = _arguments(request.payload)
        verdict = await service.evaluate(transaction, triggers)
        answer: dict[str, Any] = {"verdict": verdict.model_dump(mode="json")}
    except Exception as exc:  # every failure goes back to the caller, raised there again
        if not isinstance(exc, ServiceError):  # the twin broke, not the plan: worth a trace here
            _log.exception("an evaluation failed")
        answer = {"error": encode_error(exc)}
    try:
        await bus.reply(request, answer, source=source)
    except BusError as exc:  # the bus is closing: the caller times out
        _log.warning("could not answer an evaluation request: %r", exc)


def _arguments(payload: Mapping[str, Any]) -> tuple[Mapping[str, Any] | None, list[Mapping[str, Any]]]:
    transaction, triggers = payload.get("transaction"), payload.get("triggers", [])
    if transaction is not None and not isinstance(transaction, Mapping):
        raise InvalidArgument("an evaluation request's transaction must be an object", field="transaction")
    if not isinstance(triggers, list) or not all(isinstance(t, Mapping) for t in triggers):
        raise InvalidArgument("an evaluation request's triggers must be a list of objects", field="triggers")
    return transaction, triggers


class RemoteEvaluator:
    """The evaluation service's ``evaluate`` on whichever evaluation worker the bus picks."""

    def __init__(self, bus: Bus, *, timeout: float = 60.0, source: str = "") -> None:
        if not 0 < timeout <= 3600:
            raise ValueError(f"timeout must be within (0, 3600] seconds, got {timeout}")
        self._bus = bus
        self.timeout = timeout
        """Seconds to wait for a worker's answer (an evaluation may take ``max_wall_s`` per run)."""
        self._source = source

    async def evaluate(
        self, transaction: TransactionInput | None = None, triggers: Sequence[TriggerInput] = ()
    ) -> Verdict:
        """A worker's verdict; its error raised as the same class; :class:`RequestTimeout` if none answers."""
        payload = {"transaction": _json(transaction), "triggers": [_json(t) for t in triggers]}
        try:
            answer = await self._bus.request(
                EVALUATION_TOPIC, payload, timeout=self.timeout, source=self._source
            )
        except RequestTimeout as exc:
            raise RequestTimeout(
                f"no evaluation worker answered on {EVALUATION_TOPIC!r} within {self.timeout} s "
                f"(is one running on this bus?): {exc.message}",
                topic=EVALUATION_TOPIC,
                timeout=self.timeout,
            ) from exc
        if "error" in answer.payload:
            raise decode_error(answer.payload["error"], within=Exception, fallback=RuntimeError)
        try:
            return Verdict.model_validate(answer.payload.get("verdict"))
        except ValidationError as exc:
            raise BusError(
                f"a malformed evaluation answer from {answer.source!r}: {exc}", topic=answer.type
            ) from exc


def _json(value: Any) -> Any:
    """A transaction or trigger (checked, a model, or a mapping) as JSON data."""
    if isinstance(value, Checked):
        value = value.value
    if isinstance(value, BaseModel):
        return value.model_dump(mode="json")
    if value is None or isinstance(value, Mapping):
        return None if value is None else dict(value)
    raise TypeError(f"cannot send a {type(value).__name__} for evaluation: give a model or a mapping")
