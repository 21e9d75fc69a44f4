"""The event websocket at ``/ws``.

Authenticate with ``Authorization: Bearer TOKEN`` or ``?token=TOKEN`` (a viewer token at least;
publishing needs an operator token; see ``_roles.py``); ``?topics=a.*,b`` subscribes at once, and
``&after=ID`` first replays the logged events after that id (``"replayed": true``), then goes on
live with nothing missed and nothing twice. An id older than the log's retention is answered with
``{"op": "error", "expired": true, ...}`` and the live stream.
Messages are JSON objects with an ``op``:

client → server
    ``{"op": "subscribe", "topics": [...]}``, ``{"op": "unsubscribe", "topics": [...]}``
    (answered with ``{"op": "subscribed", "topics": [every current pattern], "last_id": N}``: every
    event delivered after it has an id above ``N``, so ``after=N`` resumes from there),
    ``{"op": "publish", "type": T, "payload": {...}}`` (answered ``{"op": "published", "seq": N}``),
    ``{"op": "ping"}`` (answered ``{"op": "pong"}``).
server → client
    ``{"op": "event", "event": {id, type, payload, source, seq, timestamp}}`` in publication order
    (``id`` = ``seq``: the event log's id, never reused; a logged event is sent once committed);
    ``{"op": "error", "message": ...}`` for a bad message (the connection stays open): not strict
    JSON (nested over 64 levels, a lone surrogate), an unknown op, a publish without the role...

Slow clients: each connection has one bounded queue (``ws_queue_size``
events). A client that falls that far behind is disconnected with close code
1013 ("try again later") instead of stalling anyone; events are never
silently skipped on a connection that stays open.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from typing import Any

from fastapi import WebSocket, WebSocketDisconnect

from txrobot.services.eventlog import EventHistory
from txrobot.services.exceptions import ServiceError
from txrobot.shared.bus import BusError, Overflow, Subscription, SubscriptionClosed, SubscriptionOverflow
from txrobot.shared.store import EventsExpired, LoggedEvent

from ._auth import Principal, Role
from ._json import strict_loads
from ._limits import Refused, authorize
from ._roles import ROUTE_ROLES, WS_PUBLISH
from .api_events import check_publishable

__all__ = ["events_socket"]

#: A topic nobody publishes: a connection with no topics listens to it.
_IDLE = "_idle"
_MAX_TOPICS = 64


async def events_socket(websocket: WebSocket) -> None:
    """Serve one websocket connection."""
    app = websocket.app
    offered = websocket.headers.get("authorization") or websocket.query_params.get("token")
    try:
        principal = authorize(app.state.tokens, offered, ROUTE_ROLES[("WS", "/ws")], open_reads=False)
    except Refused as refused:
        await websocket.close(code=1008, reason=refused.message)
        return
    assert principal is not None  # the websocket is never open without a token
    await websocket.accept()
    connection = _Connection(websocket, principal)
    try:
        after = websocket.query_params.get("after")
        if after is not None:
            try:
                connection.resume_after(after)
            except ValueError as exc:
                await websocket.send_json({"op": "error", "message": f"after: {exc}"})
        initial = [t for t in websocket.query_params.get("topics", "").split(",") if t]
        if initial:
            try:
                await connection.change(initial, add=True)
            except (ValueError, BusError) as exc:  # answered like a bad subscribe message
                await websocket.send_json({"op": "error", "message": f"topics: {exc}"})
        await connection.run()
    finally:
        connection.close()


class _Connection:
    def __init__(self, websocket: WebSocket, principal: Principal) -> None:
        self.ws = websocket
        self.app = websocket.app
        self.principal = principal
        config = self.app.state.config
        self.topics: list[str] = []
        self.sub: Subscription = self.app.state.plane.bus.subscribe(
            _IDLE, maxsize=config.ws_queue_size, overflow=Overflow.DISCONNECT, owner=None
        )
        self.log: EventHistory | None = self.app.state.plane.events
        self._after: int | None = None
        self._through: int | None = None

    def resume_after(self, text: str) -> None:
        """Replay from the log what came after event ``text`` before the live events."""
        if self.log is None:
            raise ValueError("this gateway keeps no event log")
        if not text.isdigit() or len(text) > 18:
            raise ValueError(f"an event id (a non-negative integer) expected, got {text[:40]!r}")
        self._after = int(text)

    async def run(self) -> None:
        sender = asyncio.create_task(self._send_events())
        receiver = asyncio.create_task(self._receive())
        done, pending = await asyncio.wait({sender, receiver}, return_when=asyncio.FIRST_COMPLETED)
        for task in pending:
            task.cancel()
        for task in pending:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        for task in done:
            with contextlib.suppress(WebSocketDisconnect, asyncio.CancelledError):
                task.result()

    def close(self) -> None:
        self.sub.close()

    async def change(self, topics: Any, *, add: bool) -> None:
        if not isinstance(topics, list) or not all(isinstance(t, str) for t in topics):
            raise ValueError("topics must be a list of strings")
        wanted = (
            list(dict.fromkeys([*self.topics, *topics]))
            if add
            else [t for t in self.topics if t not in topics]
        )
        if len(wanted) > _MAX_TOPICS:
            raise ValueError(f"at most {_MAX_TOPICS} topics per connection")
        self.sub.set_patterns(tuple(wanted) or (_IDLE,))
        if self._after is not None and self._through is None and self.log is not None:
            # Asked after the subscription went out: everything at or below it is in the log, every
            # later event reaches self.sub (in one process it is last_id, without suspending).
            self._through = await self.log.horizon()
        self.topics = wanted
        answer: dict[str, Any] = {"op": "subscribed", "topics": self.topics}
        if self.log is not None:  # every later event has a higher id: where a client can resume from
            answer["last_id"] = self.log.last_id
        await self.ws.send_json(answer)

    async def _send_events(self) -> None:
        try:
            through = await self._replay()
            async for event in self.sub:
                if not self.app.state.tokens.valid(self.principal.id):
                    await self.ws.close(code=1008, reason="the token was revoked")
                    return
                if event.seq <= through:
                    continue  # replayed already
                if self.log is not None:
                    await self.log.durable(event)  # never show an event the log could still lose
                await self.ws.send_text(_event_json(event))
        except SubscriptionOverflow:
            # A client that reads nothing cannot take the close frame either: don't wait for it.
            with contextlib.suppress(TimeoutError, RuntimeError):
                async with asyncio.timeout(1.0):
                    await self.ws.close(code=1013, reason=f"too slow: over {self.sub.maxsize} events queued")
        except SubscriptionClosed:
            return

    async def _replay(self) -> int:
        """Send the logged events after the requested id; returns the last id replayed (0: none)."""
        if self._after is None or self.log is None:
            return 0
        if self._through is None:  # no topics yet: nothing to replay
            self._through = await self.log.horizon()
        through, patterns = self._through, tuple(self.topics)
        try:
            async for logged in self.log.replay(self._after, patterns, through=through):
                await self.ws.send_text(_logged_json(logged))
        except EventsExpired as exc:
            await self.ws.send_json({"op": "error", "expired": True, "message": exc.message})
        return through

    async def _receive(self) -> None:
        while True:
            message = await self.ws.receive()
            if message["type"] == "websocket.disconnect":
                raise WebSocketDisconnect(message.get("code", 1000))
            try:
                if message.get("text") is None:
                    raise ValueError("messages must be text frames holding JSON")
                await self._handle(strict_loads(message["text"]))
            except (ValueError, TypeError, KeyError, PermissionError, ServiceError, BusError) as exc:
                await self.ws.send_json({"op": "error", "message": str(exc)})

    async def _handle(self, message: Any) -> None:
        if not isinstance(message, dict):
            raise ValueError("a message must be a JSON object with an 'op'")
        op = message.get("op")
        if op in ("subscribe", "unsubscribe"):
            await self.change(message.get("topics"), add=op == "subscribe")
        elif op == "publish":
            await self._publish(message)
        elif op == "ping":
            await self.ws.send_json({"op": "pong"})
        else:
            raise ValueError(f"unknown op {op!r}: use subscribe, unsubscribe, publish or ping")

    async def _publish(self, message: dict[str, Any]) -> None:
        plane, config = self.app.state.plane, self.app.state.config
        need = ROUTE_ROLES[WS_PUBLISH]
        if isinstance(need, Role) and not self.principal.role.allows(need):
            raise PermissionError(
                f"publish needs the {need.value} role (this token is a {self.principal.role.value})"
            )
        event_type, payload = message.get("type"), message.get("payload", {})
        if not isinstance(event_type, str):
            raise ValueError("publish needs a 'type' string")
        check_publishable(plane.catalogue, event_type, payload, config.max_event_payload_bytes)
        event = await plane.bus.publish(event_type, payload, source="ws")
        await self.ws.send_json({"op": "published", "seq": event.seq})


def _event_json(event: Any) -> str:
    body = {
        "id": event.seq,
        "type": event.type,
        "payload": event.payload,
        "source": event.source,
        "seq": event.seq,
        "timestamp": event.timestamp,
    }
    return json.dumps({"op": "event", "event": body}, default=str)


def _logged_json(event: LoggedEvent) -> str:
    body = {
        "id": event.id,
        "type": event.type,
        "payload": event.payload,
        "source": event.source,
        "seq": event.id,
        "timestamp": event.timestamp,
        "replayed": True,
    }
    return json.dumps({"op": "event", "event": body}, default=str)
