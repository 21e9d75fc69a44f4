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

Resuming: every event carries its id (``event.seq``, the gateway's event-log
id); :attr:`EventStream.last_id` is the last one received. ``after=ID`` opens
the stream with the events logged after ``ID`` replayed first, then live
ones. With ``reconnect=SECONDS`` a dropped connection (the gateway restarted,
the network failed, the client fell too far behind) is opened again with
``after=`` the last id, retrying for up to that many seconds, so no logged
event is missed or delivered twice; ``on_notice`` hears about each step
("reconnecting", "resumed ... N missed events replayed", events lost to
retention). Liveness events (poses, task progress) are not logged, so those
sent while disconnected are not replayed.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import socket
from collections import deque
from collections.abc import Awaitable, Callable, Iterable
from typing import Any
from urllib.parse import urlencode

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

#: Close codes after which reconnecting cannot help (refused: a bad or revoked token).
_FINAL_CODES = frozenset({1008})
#: Seconds without a further replayed event after which a resume counts as caught up.
_REPLAY_SETTLE_S = 0.3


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
        after: int | None = None,
        reconnect: float | None = None,
        on_notice: Callable[[str], None] | None = None,
        origin: Callable[[], Awaitable[int]] | None = None,
    ) -> None:
        """``after``: replay the events logged after this id first; ``reconnect``: seconds to keep
        reopening a dropped connection (resuming after :attr:`last_id`; None: never);
        ``on_notice``: called with a line for each reconnect, resume and loss; ``origin``: the
        gateway's newest event id, asked at :meth:`open` so that a reconnect resumes from there even
        before the first event."""
        if max_queue < 1:
            raise ValueError(f"max_queue must be at least 1, got {max_queue}")
        if after is not None and after < 0:
            raise ValueError(f"after must be an event id (0 or more), got {after}")
        if reconnect is not None and reconnect <= 0:
            raise ValueError(f"reconnect must be a positive number of seconds, got {reconnect}")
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
        self.last_id: int | None = after
        """The id of the last event received (``after`` until one arrives)."""
        self.reconnects = 0
        """How many times a dropped connection was opened again."""
        self.replayed = 0
        """Events replayed by the last resume (``after=``)."""
        self.expired: str | None = None
        """Set when the gateway said events after the resume id were dropped by retention."""
        self._reconnect = reconnect
        self._notice = on_notice
        self._floor: int | None = None
        self._settle: asyncio.TimerHandle | None = None
        self._reopening: asyncio.Task[None] | None = None
        self._origin = origin
        self._abandoned: ClientConnection | None = None
        self._announce = False

    def __repr__(self) -> str:
        state = "closed" if self._ended else "open" if self._ws else "not connected"
        return f"<EventStream {self.url} {state} topics={self.topics or self._initial}>"

    # -- lifecycle -------------------------------------------------------

    async def open(self) -> EventStream:
        """Connect and subscribe to the initial topics (idempotent)."""
        announce = self.last_id is not None  # asked for: say what was replayed (not for the origin's)
        if self.last_id is None and self._reconnect is not None and self._origin is not None:
            with contextlib.suppress(ApiError):  # no event log there: reconnects cannot resume
                self.last_id = await self._origin()
        if self.last_id is not None:  # resuming: the topics go in the URL, replayed before live ones
            async with self._opening:
                if self._ws is None and self._ended is None:
                    try:
                        await self._resume(self._initial, announce=announce)
                    except BaseException:
                        await self.aclose()
                        raise
            return self
        async with self._opening:
            if self._ws is not None or self._ended is not None:
                return self
            self._ws = await self._connect(self.url)
            self._reader = asyncio.create_task(self._read(self._ws), name="txrobot-events")
        if self._initial:
            try:
                await self.subscribe(self._initial)
            except BaseException:
                await self.aclose()
                raise
        return self

    async def _resume(self, topics: list[str], *, announce: bool = True) -> None:
        """Connect with ``?topics=...&after=last_id`` and wait for the server's subscription answer."""
        query = urlencode({"topics": ",".join(topics), "after": str(self.last_id)})
        ws = await self._connect(f"{self.url}?{query}")
        self._floor, self.replayed = self.last_id, 0
        answer: asyncio.Future[dict[str, Any]] = asyncio.get_running_loop().create_future()
        self._replies.append(answer)  # the server answers the URL's topics like a subscribe
        self._ws = ws
        self._reader = asyncio.create_task(self._read(ws), name="txrobot-events")
        try:
            async with asyncio.timeout(self._open_timeout):
                reply = await answer
            if reply.get("op") != "subscribed":
                raise InvalidRequest(f"the gateway refused to resume: {reply.get('message', reply)}")
        except BaseException:
            await self._abandon()
            raise
        self.topics = list(reply.get("topics", []))
        self._announce = announce
        if announce:
            self._arm_settle()

    async def _abandon(self) -> None:
        """Drop a connection that did not get going (its reader then neither ends nor reopens the stream)."""
        ws, self._ws = self._ws, None
        self._abandoned = ws
        self._replies.clear()
        if ws is not None:
            with contextlib.suppress(Exception):
                await ws.close()
        await _settle_reader(self._reader)

    async def _connect(self, url: str) -> ClientConnection:
        headers = {"Authorization": f"Bearer {self._token}"} if self._token else None
        try:
            return await websockets.connect(
                url,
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

    async def aclose(self) -> None:
        """Close the connection (idempotent); iteration then ends."""
        self._closed_by_us = True
        self._buffer.clear()
        if self._reopening is not None and self._reopening is not asyncio.current_task():
            self._reopening.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._reopening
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
        if self._ws is None and self._ended is None and self._reopening is None:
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
        if self._ws is None and self._ended is None and self._reopening is None:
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
                    await self._take(message["event"])
                elif op == "error" and message.get("expired"):  # not an answer: the resume lost events
                    self.expired = str(message.get("message", "events were dropped by retention"))
                    self._say(f"some events were lost: {self.expired}")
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
            ended = ended or EventStreamClosed("the event stream ended", code=ws.close_code)
            if ws is self._abandoned:
                pass  # a connection that did not get going: whoever opened it goes on or gives up
            elif self._may_reconnect(ended):
                self._fail_replies(ended)
                self._ws = None
                self._reopening = asyncio.create_task(self._reopen(ended), name="txrobot-events-reopen")
            else:
                self._end(ended)

    async def _take(self, body: dict[str, Any]) -> None:
        """Buffer one event (the id the server adds is its ``seq``; already-seen ids are skipped)."""
        body = dict(body)
        replayed = bool(body.pop("replayed", False))
        event_id = body.pop("id", None)
        event = Event.model_validate(body)
        if self._floor is not None and event.seq <= self._floor:
            return  # at or before the resume point: delivered already
        while len(self._buffer) >= self._max_queue and not self._closed_by_us:
            self._room.clear()
            await self._room.wait()
        if event_id is not None:
            self.last_id = event.seq
        if replayed:
            self.replayed += 1
            if self._announce:
                self._arm_settle()
        else:
            self._settled()
        self._buffer.append(event)
        self._ready.set()

    def _may_reconnect(self, ended: EventStreamClosed) -> bool:
        return self._reconnect is not None and not self._closed_by_us and ended.code not in _FINAL_CODES

    async def _reopen(self, ended: EventStreamClosed) -> None:
        """Open the stream again, resuming after :attr:`last_id`, for up to ``reconnect`` seconds."""
        assert self._reconnect is not None
        self._say(f"{ended.message}; reconnecting…")
        loop = asyncio.get_running_loop()
        deadline, pause = loop.time() + self._reconnect, 0.2
        topics = list(self.topics or self._initial)
        while not self._closed_by_us:
            try:
                if self.last_id is not None:
                    await self._resume(topics)
                else:
                    await self._plain(topics)
                self.reconnects += 1
                return
            except (ConnectionFailed, EventStreamClosed, TimeoutError, ServerError) as exc:
                if loop.time() + pause > deadline:
                    failed = f"{ended.message}; reconnecting failed: {exc}"
                    self._end(EventStreamClosed(failed, code=ended.code))
                    return
            except ApiError as exc:  # refused (the token): retrying cannot help
                self._end(EventStreamClosed(f"{ended.message}; reconnecting was refused: {exc}", code=1008))
                return
            await asyncio.sleep(pause)
            pause = min(pause * 2, 5.0)

    async def _plain(self, topics: list[str]) -> None:
        """Reconnect without a resume point (no event seen and no ``origin``): live events only."""
        self._ws = await self._connect(self.url)
        self._reader = asyncio.create_task(self._read(self._ws), name="txrobot-events")
        try:
            await self.subscribe(topics)
        except BaseException:
            await self._abandon()
            raise
        self._say("reconnected (no event id to resume from: events in the gap may be missing)")

    def _arm_settle(self) -> None:
        if self._settle is not None:
            self._settle.cancel()
        self._settle = asyncio.get_running_loop().call_later(_REPLAY_SETTLE_S, self._settled)

    def _settled(self) -> None:
        """The resume has caught up (a live event came, or the replay went quiet): say so once."""
        if self._settle is None:
            return
        self._settle.cancel()
        self._settle, self._announce = None, False
        self._say(f"resumed after event {self._floor}: {self.replayed} missed events replayed")

    def _say(self, line: str) -> None:
        if self._notice is not None and not self._closed_by_us:
            self._notice(line)

    def _fail_replies(self, error: EventStreamClosed) -> None:
        while self._replies:
            future = self._replies.popleft()
            if not future.done():
                future.set_exception(error)
                future.exception()  # retrieved: no "never retrieved" warning for abandoned calls

    def _end(self, error: EventStreamClosed) -> None:
        if self._ended is None:
            self._ended = error
        if self._settle is not None:
            self._settle.cancel()
            self._settle = None
        self._fail_replies(self._ended)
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
