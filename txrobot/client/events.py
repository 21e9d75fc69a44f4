"""The live event stream: the gateway's ``/ws`` websocket as an async iterator.

:class:`EventStream` is what :meth:`TxRobotClient.events` returns::

    async with client.events(["transaction.*"]) as stream:
        await stream.publish("PersonDetected", {"person": "visitor"})
        async for event in stream:        # Event models, in publication order
            ...

Entering the ``async with`` connects and subscribes; once it returns, no
matching event published afterwards is missed. Iterating without ``async
with`` connects on the first event; then call :meth:`EventStream.aclose`.

A reader task takes every message off the socket: events go to a buffer of
``max_queue`` events (when it is full the reader stops reading, so the
server's own queue fills and it eventually closes a client too slow with
code 1013), and the answers to :meth:`subscribe`, :meth:`unsubscribe`,
:meth:`publish` and :meth:`ping` go back to their callers, in order. Those
answers queue behind the events, so a caller that never reads events and
lets the buffer fill waits for its answer too.

When the server closes the connection, the buffered events are still
delivered; then reading raises :class:`EventStreamClosed` with the close
``code`` and ``reason``. After :meth:`aclose`, iteration simply ends.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import socket
from collections import deque
from collections.abc import Iterable
from typing import Any

import websockets
from pydantic import ValidationError
from websockets.asyncio.client import ClientConnection
from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidStatus, InvalidURI

from txrobot.shared.models import Event

from .exceptions import (
    ApiError,
    AuthError,
    ConnectionFailed,
    EventStreamClosed,
    InvalidRequest,
    ServerError,
    error_for_status,
)

__all__ = ["EventStream", "connect_reason", "topic_list"]

#: Close codes with a readable meaning.
_CLOSE_MEANINGS = {
    1000: "closed normally",
    1001: "the server is going away",
    1006: "the connection was lost",
    1008: "policy violation",
    1011: "server error",
    1012: "the server is restarting",
    1013: "too slow: the client fell too far behind the events",
}


def topic_list(topics: str | Iterable[str]) -> list[str]:
    """``topics`` as a list of patterns (a single string is one pattern)."""
    listed = [topics] if isinstance(topics, str) else list(topics)
    if not all(isinstance(t, str) and t for t in listed):
        raise ValueError(f"topics must be non-empty strings, got {listed!r}")
    return listed


class EventStream:
    """Events from the gateway's websocket, with subscribe/unsubscribe/publish on the live connection."""

    def __init__(
        self,
        url: str,
        token: str | None,
        topics: str | Iterable[str] = ("**",),
        *,
        open_timeout: float = 10.0,
        max_queue: int = 1000,
    ) -> None:
        if max_queue < 1:
            raise ValueError(f"max_queue must be at least 1, got {max_queue}")
        self.url = url
        self._token = token
        self._initial = topic_list(topics)
        self._open_timeout = open_timeout
        self._max_queue = max_queue
        self.topics: list[str] = []
        """The patterns the server confirmed last."""
        self._ws: ClientConnection | None = None
        self._reader: asyncio.Task[None] | None = None
        self._buffer: deque[Event] = deque()
        self._ready = asyncio.Event()
        self._room = asyncio.Event()
        self._room.set()
        self._replies: deque[asyncio.Future[dict[str, Any]]] = deque()
        self._send_lock = asyncio.Lock()
        self._opening = asyncio.Lock()
        self._ended: EventStreamClosed | None = None
        self._closed_by_us = False

    def __repr__(self) -> str:
        state = "closed" if self._ended else "open" if self._ws else "not connected"
        return f"<EventStream {self.url} {state} topics={self.topics or self._initial}>"

    # -- lifecycle -------------------------------------------------------

    async def open(self) -> EventStream:
        """Connect and subscribe to the initial topics (idempotent)."""
        async with self._opening:
            if self._ws is not None or self._ended is not None:
                return self
            headers = {"Authorization": f"Bearer {self._token}"} if self._token else None
            try:
                self._ws = await websockets.connect(
                    self.url,
                    additional_headers=headers,
                    open_timeout=self._open_timeout,
                    max_size=4 << 20,
                )
            except InvalidStatus as exc:
                raise _refused(exc, self._token) from exc
            except InvalidURI as exc:
                raise ValueError(f"not a websocket URL: {self.url}") from exc
            except TimeoutError as exc:
                raise ConnectionFailed(
                    f"no websocket handshake from {self.url} within {self._open_timeout} s"
                ) from exc
            except (OSError, InvalidHandshake) as exc:
                raise ConnectionFailed(
                    f"cannot open the event stream at {self.url}: {connect_reason(exc)}"
                ) from exc
            self._reader = asyncio.create_task(self._read(self._ws), name="txrobot-events")
        if self._initial:
            try:
                await self.subscribe(self._initial)
            except BaseException:
                await self.aclose()
                raise
        return self

    async def aclose(self) -> None:
        """Close the connection (idempotent); iteration then ends."""
        self._closed_by_us = True
        self._buffer.clear()
        if self._ended is None:
            self._end(EventStreamClosed("the event stream was closed by the client", code=1000))
        if self._ws is not None:
            with contextlib.suppress(Exception):
                await self._ws.close()
        if self._reader is not None:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._reader

    async def __aenter__(self) -> EventStream:
        return await self.open()

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    @property
    def closed(self) -> bool:
        """Whether the connection has ended (buffered events may remain)."""
        return self._ended is not None

    # -- events ----------------------------------------------------------

    def __aiter__(self) -> EventStream:
        return self

    async def __anext__(self) -> Event:
        try:
            return await self.get()
        except EventStreamClosed:
            if self._closed_by_us:
                raise StopAsyncIteration from None
            raise

    async def get(self, timeout: float | None = None) -> Event:
        """The next event; raises :class:`EventStreamClosed` once the stream has ended and is drained.

        With ``timeout``, raises :class:`TimeoutError` when no event came in time.
        """
        if self._ws is None and self._ended is None:
            await self.open()
        async with asyncio.timeout(timeout):
            while not self._buffer:
                if self._ended is not None:
                    raise self._ended
                self._ready.clear()
                await self._ready.wait()
        event = self._buffer.popleft()
        if len(self._buffer) < self._max_queue:
            self._room.set()
        return event

    def pending(self) -> int:
        """Events received and not read yet."""
        return len(self._buffer)

    # -- operations on the live connection --------------------------------

    async def subscribe(self, topics: str | Iterable[str]) -> list[str]:
        """Add topic patterns; returns every current pattern."""
        reply = await self._call({"op": "subscribe", "topics": topic_list(topics)}, "subscribed")
        return list(reply["topics"])

    async def unsubscribe(self, topics: str | Iterable[str]) -> list[str]:
        """Drop topic patterns; returns the remaining ones."""
        reply = await self._call({"op": "unsubscribe", "topics": topic_list(topics)}, "subscribed")
        return list(reply["topics"])

    async def publish(self, type: str, payload: dict[str, Any] | None = None) -> int:
        """Publish an event through the websocket; returns its sequence number on the bus."""
        reply = await self._call({"op": "publish", "type": type, "payload": payload or {}}, "published")
        return int(reply["seq"])

    async def ping(self) -> float:
        """An application-level ping; returns the round trip in seconds."""
        loop = asyncio.get_running_loop()
        started = loop.time()
        await self._call({"op": "ping"}, "pong")
        return loop.time() - started

    async def _call(self, message: dict[str, Any], expect: str) -> dict[str, Any]:
        if self._ws is None and self._ended is None:
            await self.open()
        if self._ended is not None or self._ws is None:
            raise self._ended or EventStreamClosed("the event stream is not open")
        future: asyncio.Future[dict[str, Any]] = asyncio.get_running_loop().create_future()
        async with self._send_lock:  # replies come back in the order of the requests
            self._replies.append(future)
            try:
                await self._ws.send(json.dumps(message))
            except ConnectionClosed:
                with contextlib.suppress(ValueError):
                    self._replies.remove(future)
                await _settle_reader(self._reader)
                raise self._ended or EventStreamClosed("the event stream closed") from None
        reply = await future
        if reply.get("op") == "error":
            raise InvalidRequest(str(reply.get("message", "bad message")), type="WebSocketError")
        if reply.get("op") != expect:
            raise ServerError(f"expected {expect!r} from the event stream, got {reply!r}")
        if expect == "subscribed":
            self.topics = list(reply.get("topics", []))
        return reply

    # -- the reader -------------------------------------------------------

    async def _read(self, ws: ClientConnection) -> None:
        ended: EventStreamClosed | None = None
        try:
            async for raw in ws:
                message = json.loads(raw)
                op = message.get("op") if isinstance(message, dict) else None
                if op == "event":
                    event = Event.model_validate(message["event"])
                    while len(self._buffer) >= self._max_queue and not self._closed_by_us:
                        self._room.clear()
                        await self._room.wait()
                    self._buffer.append(event)
                    self._ready.set()
                elif op in ("subscribed", "published", "pong", "error"):
                    if op == "subscribed":
                        self.topics = list(message.get("topics", []))
                    if self._replies:
                        future = self._replies.popleft()
                        if not future.done():
                            future.set_result(message)
        except ConnectionClosed as exc:
            ended = _closed(exc)
        except (ValueError, KeyError, TypeError, ValidationError) as exc:
            ended = EventStreamClosed(f"the event stream sent something unreadable: {exc}", code=1002)
            with contextlib.suppress(Exception):
                await ws.close(1002, "unreadable message")
        else:
            ended = _closed_from(ws)
        finally:
            self._end(ended or EventStreamClosed("the event stream ended", code=ws.close_code))

    def _end(self, error: EventStreamClosed) -> None:
        if self._ended is None:
            self._ended = error
        while self._replies:
            future = self._replies.popleft()
            if not future.done():
                future.set_exception(self._ended)
                future.exception()  # retrieved: no "never retrieved" warning for abandoned calls
        self._ready.set()
        self._room.set()


async def _settle_reader(reader: asyncio.Task[None] | None) -> None:
    if reader is not None:
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await asyncio.wait_for(asyncio.shield(reader), 1.0)


def _closed(exc: ConnectionClosed) -> EventStreamClosed:
    frame = exc.rcvd or exc.sent
    code = frame.code if frame is not None else 1006
    reason = frame.reason if frame is not None else ""
    return _stream_closed(code, reason)


def _closed_from(ws: ClientConnection) -> EventStreamClosed:
    return _stream_closed(ws.close_code or 1006, ws.close_reason or "")


def _stream_closed(code: int, reason: str) -> EventStreamClosed:
    meaning = reason or _CLOSE_MEANINGS.get(code, "no reason given")
    return EventStreamClosed(
        f"the event stream was closed by the server ({code}: {meaning})", code=code, reason=reason
    )


def _refused(exc: InvalidStatus, token: str | None) -> ApiError:
    status = exc.response.status_code
    if status in (401, 403):
        hint = "no token was given" if not token else "the token was not accepted"
        return AuthError(
            f"the event stream needs a valid bearer token ({hint})", status=status, type="Unauthorized"
        )
    body = bytes(exc.response.body or b"")
    try:
        parsed = json.loads(body)
    except ValueError:
        parsed = None
    return error_for_status(status, parsed, body.decode(errors="replace"))


def connect_reason(exc: BaseException) -> str:
    """The most telling cause of a failed connect, e.g. "connection refused"."""
    reason = _reason(exc)
    seen: set[int] = set()
    cause: BaseException | None = exc
    while cause is not None and id(cause) not in seen:
        seen.add(id(cause))
        if isinstance(cause, socket.gaierror) and cause.strerror:
            reason = f"cannot resolve the host ({cause.strerror})"
        elif isinstance(cause, OSError) and isinstance(cause.errno, int) and cause.errno > 0:
            reason = os.strerror(cause.errno).lower()
        cause = cause.__cause__ or cause.__context__
    return reason


def _reason(exc: BaseException) -> str:
    return str(exc) or type(exc).__name__
