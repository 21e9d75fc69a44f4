"""A language model in other processes: generation shared among the ``txrobot serve llm`` workers.

Each worker serves its own :class:`~txrobot.llm.backends.Backend` with a :class:`BackendServer` on
``rpc.generation.<method>`` in the queue group :data:`LLM_GROUP`, so each call goes to one of
however many run and adding a worker adds throughput. :class:`RemoteBackend` is the caller's side:
a ``Backend`` (the leader's LLM service generates through it as through a local one) whose failures
are :class:`~txrobot.llm.BackendError`, as a backend's are, and whose ``describe()`` is a worker's
status (``GET /llm``: the workers' backend, loaded, warm).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from txrobot.llm import BackendError
from txrobot.llm.backends import Backend, GenerationRequest, Message, Readiness
from txrobot.services.exceptions import InvalidArgument
from txrobot.services.llm.status import BackendStatus, backend_status
from txrobot.shared.bus import Bus
from txrobot.shared.exceptions import TxrobotError

from .api import GenerationApi
from .exceptions import ServiceUnreachable
from .proxy import DEFAULT_TIMEOUT, LONG_TIMEOUT, SlowRemoteService
from .server import RpcServer

__all__ = ["GENERATION", "LLM_GROUP", "BackendServer", "RemoteBackend"]

#: The service name of the workers' generation (topics ``rpc.generation.<method>``).
GENERATION = "generation"
#: The queue group of the ``txrobot serve llm`` workers.
LLM_GROUP = "llm"
#: Longest answer a call may ask for (as :class:`~txrobot.llm.choices.ChoiceSettings` allows).
MAX_TOKENS = 4096
_NO_WORKER = "no language model worker answers: start one with `txrobot serve llm`"


def check_generation(messages: Sequence[Message], temperature: float, max_tokens: int) -> None:
    """Refuse what no backend can answer: a ``ValueError`` naming the misfit (as GenerationRequest's)."""
    if not messages or not all(isinstance(message, Message) for message in messages):
        raise ValueError("a generation needs at least one message, each a Message")
    if not 0.0 <= temperature <= 2.0:
        raise ValueError(f"temperature must be within 0..2, got {temperature}")
    if not 1 <= max_tokens <= MAX_TOKENS:
        raise ValueError(f"max_tokens must be within 1..{MAX_TOKENS}, got {max_tokens}")


def _refused(messages: Sequence[Message], temperature: float, max_tokens: int) -> None:
    """:func:`check_generation` at the worker: a misfit crosses back as :class:`InvalidArgument`."""
    try:
        check_generation(messages, temperature, max_tokens)
    except ValueError as exc:
        raise InvalidArgument(str(exc)) from exc


class ServedBackend:
    """What a worker serves of its backend (:class:`~.api.GenerationApi`): checked calls, its status."""

    def __init__(self, backend: Backend) -> None:
        self.backend = backend

    async def complete(
        self,
        messages: list[Message],
        *,
        temperature: float = 0.0,
        max_tokens: int = 512,
        schema: dict[str, Any] | None = None,
    ) -> str:
        _refused(messages, temperature, max_tokens)
        return await self.backend.complete(
            messages, temperature=temperature, max_tokens=max_tokens, schema=schema
        )

    async def complete_many(
        self,
        requests: list[GenerationRequest],
        *,
        max_tokens: int = 512,
        schema: dict[str, Any] | None = None,
    ) -> list[str]:
        if not requests:
            raise InvalidArgument("complete_many needs at least one request", field="requests")
        for request in requests:
            _refused(request.messages, request.temperature, max_tokens)
        return await self.backend.complete_many(requests, max_tokens=max_tokens, schema=schema)

    async def describe(self) -> BackendStatus:
        return backend_status(self.backend)


class BackendServer(RpcServer):
    """Serves ``backend``'s generation in the queue group ``group`` (its :class:`BackendError` crosses)."""

    def __init__(self, bus: Bus, backend: Backend, *, group: str = LLM_GROUP, concurrency: int = 64) -> None:
        super().__init__(
            bus,
            GENERATION,
            ServedBackend(backend),
            GenerationApi,
            concurrency=concurrency,
            group=group,
            errors=(BackendError,),
        )


class _Generation(SlowRemoteService):
    """:class:`~.api.GenerationApi` over the bus (its answers may raise a :class:`BackendError`)."""

    api = GenerationApi
    service = GENERATION
    within = TxrobotError

    async def complete(
        self,
        messages: list[Message],
        *,
        temperature: float = 0.0,
        max_tokens: int = 512,
        schema: dict[str, Any] | None = None,
    ) -> str:
        return await self._call_within(
            self.long_timeout,
            "complete",
            messages,
            temperature=temperature,
            max_tokens=max_tokens,
            schema=schema,
        )

    async def complete_many(
        self,
        requests: list[GenerationRequest],
        *,
        max_tokens: int = 512,
        schema: dict[str, Any] | None = None,
    ) -> list[str]:
        return await self._call_within(
            self.long_timeout, "complete_many", requests, max_tokens=max_tokens, schema=schema
        )

    async def describe(self) -> BackendStatus:
        return await self._call("describe")


class RemoteBackend(Backend):
    """A :class:`Backend` whose calls go to one of the ``txrobot serve llm`` workers on ``bus``.

    ``generation_timeout``: seconds a generation may take (queueing at a busy worker included);
    ``timeout``: seconds ``describe`` may take. Bad arguments are refused here, before any call (a
    ``ValueError``, as a :class:`GenerationRequest` refuses them); a worker's failure, or none
    answering, is a :class:`BackendError` saying so. ``bus`` stays the caller's to close.
    """

    def __init__(
        self, bus: Bus, *, timeout: float = DEFAULT_TIMEOUT, generation_timeout: float = LONG_TIMEOUT
    ) -> None:
        self._workers = _Generation(bus, timeout=timeout, long_timeout=generation_timeout)

    async def complete(
        self,
        messages: list[Message],
        *,
        temperature: float = 0.0,
        max_tokens: int = 512,
        schema: dict[str, Any] | None = None,
    ) -> str:
        messages = list(messages)
        check_generation(messages, temperature, max_tokens)
        try:
            return await self._workers.complete(
                messages, temperature=temperature, max_tokens=max_tokens, schema=schema
            )
        except BackendError:
            raise
        except TxrobotError as exc:
            raise _backend_error(exc) from exc

    async def complete_many(
        self,
        requests: Sequence[GenerationRequest],
        *,
        max_tokens: int = 512,
        schema: dict[str, Any] | None = None,
    ) -> list[str]:
        requests = list(requests)
        if not requests:
            return []
        for request in requests:
            if not isinstance(request, GenerationRequest):
                raise ValueError(
                    f"complete_many takes GenerationRequest values, got {type(request).__name__}"
                )
            check_generation(request.messages, request.temperature, max_tokens)
        try:
            answers = await self._workers.complete_many(requests, max_tokens=max_tokens, schema=schema)
        except BackendError:
            raise
        except TxrobotError as exc:
            raise _backend_error(exc) from exc
        if len(answers) != len(requests):
            raise BackendError(f"a worker answered {len(answers)} of {len(requests)} requests", kind="body")
        return answers

    async def describe(self) -> BackendStatus:
        """One worker's status; with none answering: failed, saying to start one."""
        try:
            return await self._workers.describe()
        except TxrobotError as exc:
            reason = _NO_WORKER if isinstance(exc, ServiceUnreachable) else f"a worker failed: {exc}"
            return BackendStatus(backend=type(self).__name__, state=Readiness.FAILED, warm_error=reason)


def _backend_error(exc: TxrobotError) -> BackendError:
    """A failed call (not the worker's BackendError) as a backend's failure: none answering, or another."""
    if isinstance(exc, ServiceUnreachable):
        return BackendError(f"{_NO_WORKER} ({exc.message})", kind="connection")
    return BackendError(f"the language model worker failed: {exc}", kind="worker")
