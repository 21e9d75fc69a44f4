"""Serving an object's async methods to other processes over the bus's request/reply."""

from __future__ import annotations

import asyncio
import contextlib
import logging
from typing import Any

from txrobot.services.exceptions import ServiceError
from txrobot.shared.bus import Bus, BusError, Subscription, SubscriptionClosed
from txrobot.shared.models import Event

from ._wire import MethodSpec, methods_of, rpc_topic
from .error_wire import encode_error
from .exceptions import BadRemoteCall, RemoteFailure

__all__ = ["RpcServer"]

log = logging.getLogger(__name__)


class RpcServer:
    """Answers ``rpc.<service>.<method>`` requests by calling ``target``'s method of that name.

    Only the methods of ``api`` (a Protocol of :mod:`txrobot.services.remote.api`) are served;
    arguments are validated against its hints before the call, so a malformed call reaches no
    service. Calls run concurrently (at most ``concurrency`` at once; the rest wait in the
    subscription's queue). :meth:`start` subscribes at once: a request published after it
    returns is answered (on NATS, once the server has the subscription: ``flush`` the bus).

    ``group``: a queue group (``bus.subscribe(..., group=)``): each call goes to one of the servers
    of the group, so servers side by side share the calls (the ``txrobot serve llm`` workers).
    ``errors``: further error classes that cross to the caller as themselves (service errors always
    do; anything else is a :class:`RemoteFailure`).
    """

    def __init__(
        self,
        bus: Bus,
        service: str,
        target: object,
        api: type[Any],
        *,
        concurrency: int = 64,
        group: str | None = None,
        errors: tuple[type[Exception], ...] = (),
    ) -> None:
        if concurrency < 1:
            raise ValueError(f"concurrency must be at least 1, got {concurrency}")
        if group is not None and not group.strip():
            raise ValueError("group must be a name or None, got an empty one")
        self.service = service
        self.group = group
        self._errors: tuple[type[Exception], ...] = (ServiceError, *errors)
        self._bus = bus
        self._target = target
        self._methods = methods_of(api)
        missing = [name for name in self._methods if not callable(getattr(target, name, None))]
        if missing:
            raise TypeError(f"{type(target).__name__} lacks {', '.join(missing)} of {api.__name__}")
        self._slots = asyncio.Semaphore(concurrency)
        self._calls: set[asyncio.Task[None]] = set()
        self._subscription: Subscription | None = None
        self._loop: asyncio.Task[None] | None = None

    async def start(self) -> None:
        """Subscribe and serve (idempotent)."""
        if self._loop is None:
            self._subscription = self._bus.subscribe(
                rpc_topic(self.service), maxsize=65536, owner=None, group=self.group
            )
            self._loop = asyncio.create_task(self._serve(self._subscription), name=f"rpc-{self.service}")

    async def close(self) -> None:
        """Stop serving; calls in progress are cancelled (idempotent)."""
        if self._subscription is not None:
            self._subscription.close()
        for task in [*self._calls, *([self._loop] if self._loop else [])]:
            task.cancel()
        pending = [*self._calls, *([self._loop] if self._loop else [])]
        if pending:
            await asyncio.wait(pending, timeout=2)
        self._subscription, self._loop = None, None

    async def __aenter__(self) -> RpcServer:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def _serve(self, subscription: Subscription) -> None:
        with contextlib.suppress(SubscriptionClosed):
            async for request in subscription:
                await self._slots.acquire()
                task = asyncio.create_task(self._answer(request))
                self._calls.add(task)
                task.add_done_callback(self._done)

    def _done(self, task: asyncio.Task[None]) -> None:
        self._calls.discard(task)
        self._slots.release()

    async def _answer(self, request: Event) -> None:
        if not request.reply_to:
            return  # a call nobody waits for is not made
        try:
            answer = {"result": await self._call(request)}
        except self._errors as exc:
            answer = {"error": encode_error(exc)}
        except Exception as exc:  # a bug: logged here, a RemoteFailure for the caller
            log.exception("rpc %s failed", request.type)
            failure = RemoteFailure(f"the remote service failed: {type(exc).__name__}: {exc}")
            answer = {"error": encode_error(failure)}
        with contextlib.suppress(BusError):  # the caller may have gone
            await self._bus.reply(request, answer, source=f"rpc.{self.service}")

    async def _call(self, request: Event) -> Any:
        name = request.type.rsplit(".", 1)[-1]
        spec: MethodSpec | None = self._methods.get(name)
        if spec is None:
            raise BadRemoteCall(
                f"the {self.service} service serves no method {name!r}", service=self.service, method=name
            )
        arguments = spec.load_arguments(request.payload.get("args", {}))
        result = await getattr(self._target, name)(**arguments)
        return spec.dump_result(result)
