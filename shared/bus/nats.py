"""The NATS bus backend: the same :class:`Bus` across processes and hosts.

Events travel on core NATS (no persistence, lowest latency); a subscriber that
must not miss events while it is away uses :meth:`NatsBus.subscribe_durable`
(a JetStream durable consumer). Topics map onto NATS subjects under a prefix
(:class:`SubjectMap`); the body is the event's JSON (payload, source, seq,
timestamp, reply_to). Each :class:`Subscription` keeps its bounded local queue
and overflow policy; the NATS connection only feeds it.

Ordering: the server handles one connection's commands in order, and a
subscription's SUB is written to the connection before any later publish of
the same bus (``publish`` first waits for subscriptions still being set up),
so a subscription gets every event this bus publishes after ``subscribe``
returned. Events of other connections reach it once the server has the SUB:
``await bus.flush()`` after subscribing makes sure of that.

The event log's stream (:meth:`NatsBus.ensure_log_stream`): a logged event is
published once, with JetStream, on ``<prefix>_log.<topic>``
(:meth:`NatsBus.publish_logged`); the server numbers it (the stream
sequence is its id, one order for every publishing process), stores it, and
republishes it on ``<prefix>.<topic>`` with that sequence in a header, so
core subscribers get it with ``seq`` = the log's id, in the log's order.

Queue groups are NATS queue subscriptions: each subscription of a group has
NATS subscriptions of its own (one per subject, the group name as the queue),
and the server hands each event to one member of the group, across all
connections and all of the group's subjects. A member closed while the server
had already routed events to it loses those (a request among them times out).
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import json
import logging
import re
import urllib.parse
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import nats
import nats.errors
import nats.js.errors
from nats.aio.client import Client
from nats.aio.msg import Msg
from nats.js import api as js_api

from txrobot.shared.clock import Clock, MonotonicClock
from txrobot.shared.models import Event

from ._topics import validate_group, validate_topic
from .base import _OWNER_DEFAULT, DEFAULT_QUEUE_SIZE, Bus
from .exceptions import BusClosed, BusError, InvalidTopic, RequestTimeout
from .inprocess import _current_task, _patterns
from .subscription import Overflow, Subscription

__all__ = ["DEFAULT_PREFIX", "LogState", "NatsBus", "SubjectMap"]

DEFAULT_PREFIX = "txrobot"
_INBOX = "_INBOX"
_REPLY = "_reply"
_NAME = re.compile(r"^[A-Za-z0-9_\-]+$")
_LOG = "_log"
_log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class LogState:
    """Where the event log's stream stands: ids ``first..last`` are kept (``messages`` of them)."""

    first: int
    """The oldest id kept; ``last + 1`` once retention dropped everything, 0 for a stream never used."""
    last: int
    """The newest id the stream gave (0: none yet)."""
    messages: int

    @property
    def trimmed(self) -> int:
        """The highest id retention dropped (0: none)."""
        return max(0, self.first - 1)


class SubjectMap:
    """Topics and patterns of the bus ↔ NATS subjects.

    ``a.b`` ↔ ``<prefix>.a.b``; ``*`` stays ``*``; a final ``**`` (zero or
    more segments) becomes two subjects, ``<prefix>.a`` and ``<prefix>.a.>``
    (``**`` alone: ``<prefix>.>``). Reply topics ``_reply.X`` ↔ NATS inboxes
    ``_INBOX.X`` (no prefix), so NATS request/reply and the bus' reply topics
    are the same thing. Topic segments (``[A-Za-z0-9_-]``) are valid NATS tokens.
    """

    def __init__(self, prefix: str = DEFAULT_PREFIX) -> None:
        validate_topic(prefix)
        if prefix.split(".")[0] == _REPLY:
            raise InvalidTopic(f"the subject prefix may not start with {_REPLY!r}", topic=prefix)
        self.prefix = prefix
        self._head = prefix + "."

    def subject(self, topic: str) -> str:
        """The subject of a concrete topic (assumed valid)."""
        if topic.startswith(_REPLY + "."):
            return _INBOX + topic[len(_REPLY) :]
        return self._head + topic

    def topic(self, subject: str) -> str:
        """The topic of a subject this map produced; :class:`InvalidTopic` for a foreign one."""
        if subject.startswith(_INBOX + "."):
            return validate_topic(_REPLY + subject[len(_INBOX) :])
        if subject.startswith(self._head):
            return validate_topic(subject[len(self._head) :])
        raise InvalidTopic(f"subject {subject!r} is outside the bus prefix {self.prefix!r}", topic=subject)

    def subjects(self, pattern: str) -> tuple[str, ...]:
        """The NATS subjects that together match exactly what ``pattern`` (assumed valid) matches."""
        if pattern == "**":
            return (self._head + ">",)
        if pattern.endswith(".**"):
            stem = self.subject(pattern[: -len(".**")])
            return (stem, stem + ".>")
        return (self.subject(pattern),)

    def subjects_of(self, patterns: Sequence[str]) -> tuple[str, ...]:
        """The subjects of several patterns, each once, in pattern order."""
        return tuple(dict.fromkeys(s for p in patterns for s in self.subjects(p)))


def subject_matches(pattern: str, subject: str) -> bool:
    """NATS matching: ``*`` one token, a final ``>`` one or more."""
    p_tokens = pattern.split(".")
    s_tokens = subject.split(".")
    for index, p in enumerate(p_tokens):
        if p == ">":
            return len(s_tokens) > index
        if index >= len(s_tokens) or (p != "*" and p != s_tokens[index]):
            return False
    return len(p_tokens) == len(s_tokens)


class _Interest:
    """One NATS subscription (one subject) shared by every local subscription using that subject.

    nats-py hands a subscription created with ``future=`` each message by
    calling ``future.set_result(msg)`` straight from its read loop; this object
    stands in for that future, so messages are dispatched in wire order across
    all subjects (nats-py's callback subscriptions run one task per subject,
    which can reorder events between two patterns of one subscription).
    """

    def __init__(self, bus: NatsBus, subject: str, queue: str = "") -> None:
        self.bus = bus
        self.subject = subject
        self.queue = queue
        """The queue group (``""``: none): one grouped subscription's own interest."""
        self.subscribers: dict[Subscription, None] = {}
        self.ready: asyncio.Task[Any] | None = None

    def cancelled(self) -> bool:
        return False

    def done(self) -> bool:
        return False

    def cancel(self) -> bool:
        return False

    def set_result(self, msg: Msg) -> None:
        try:
            self.bus._dispatch(self, msg)
        except Exception:  # never into nats-py's read loop: that would drop the connection
            _log.exception("dropped an undecodable message on %s", msg.subject)


class NatsBus(Bus):
    """The bus over one NATS connection; create it with :meth:`connect`.

    nats-py reconnects by itself (forever by default) and re-sends every
    subscription; while disconnected, publishes are buffered (up to
    ``pending_size`` bytes, then :class:`BusError`) and sent on reconnection.
    Events published by others while this connection is down are missed by
    core subscriptions; durable ones (:meth:`subscribe_durable`) get them.
    """

    def __init__(self, client: Client, *, prefix: str = DEFAULT_PREFIX, clock: Clock | None = None) -> None:
        self._nc = client
        self._map = SubjectMap(prefix)
        self._clock = clock or MonotonicClock()
        self._seq = itertools.count(1)
        self._interests: dict[str, _Interest] = {}
        self._grouped: dict[Subscription, dict[str, _Interest]] = {}
        self._subjects_of: dict[Subscription, tuple[str, ...]] = {}
        self._pending: set[asyncio.Task[Any]] = set()
        # logged publishes leave in call order: one that waits for a subscription change must not be
        # overtaken by a later one (the log's ids are the order the server stored them in)
        self._log_order = asyncio.Lock()
        self._durables: dict[Subscription, asyncio.Task[None]] = {}
        self._subject_cache: dict[str, str] = {}
        self._closed = False
        self._log_head = self._map.prefix + _LOG + "."
        self.reconnects = 0
        self.log_seen = 0
        """The highest event-log id among the events this connection received (0: none)."""

    @classmethod
    async def connect(
        cls,
        url: str,
        *,
        prefix: str | None = None,
        clock: Clock | None = None,
        name: str = "txrobot",
        connect_timeout: float = 5.0,
        reconnect_time_wait: float = 0.5,
        max_reconnect_attempts: int = -1,
        connect_attempts: int = 3,
        pending_size: int = 8 * 1024 * 1024,
    ) -> NatsBus:
        """Connect to ``url`` (``nats://[user:pass@]host:port``, ``tls://``, several comma-separated).

        A ``?prefix=NAME`` query sets the subject prefix (default ``txrobot``);
        the ``prefix`` argument wins over it. The first connection tries each
        server ``connect_attempts`` times, then raises :class:`BusError`; once
        connected, a lost connection is retried ``max_reconnect_attempts``
        times (-1: forever) every ``reconnect_time_wait`` seconds.
        """
        servers, query_prefix = _parse_url(url)
        bus: NatsBus | None = None

        async def on_error(exc: Exception) -> None:
            _log.warning("nats bus %s: %s", url, exc)

        async def on_disconnect() -> None:
            _log.info("nats bus %s: disconnected", url)

        async def on_reconnect() -> None:
            if bus is not None:
                bus.reconnects += 1
            _log.info("nats bus %s: reconnected", url)

        client = Client()
        try:
            await client.connect(
                servers,
                name=name,
                connect_timeout=connect_timeout,
                reconnect_time_wait=reconnect_time_wait,
                max_reconnect_attempts=connect_attempts,  # nats-py would retry a first connect forever
                pending_size=pending_size,
                inbox_prefix=_INBOX,
                allow_reconnect=True,
                error_cb=on_error,
                disconnected_cb=on_disconnect,
                reconnected_cb=on_reconnect,
            )
        except (OSError, nats.errors.Error, TimeoutError) as exc:
            with contextlib.suppress(Exception):
                await client.close()
            raise BusError(f"cannot connect to the NATS server at {url}: {exc!r}", url=url) from exc
        client.options["max_reconnect_attempts"] = max_reconnect_attempts  # read at every reconnection
        bus = cls(client, prefix=prefix or query_prefix or DEFAULT_PREFIX, clock=clock)
        return bus

    def resume_seq(self, after: int) -> None:
        """Number this bus' next events from ``after + 1`` (as :meth:`InProcessBus.resume_seq`)."""
        self._seq = itertools.count(after + 1)

    @property
    def prefix(self) -> str:
        """The subject prefix every topic is under."""
        return self._map.prefix

    @property
    def connected(self) -> bool:
        """Whether the NATS connection is up now."""
        return self._nc.is_connected

    @property
    def subscription_count(self) -> int:
        """Open subscriptions (core and durable)."""
        return len(self._subjects_of) + len(self._durables)

    async def publish(
        self,
        topic: str,
        payload: Mapping[str, Any] | None = None,
        *,
        source: str = "",
        reply_to: str = "",
    ) -> Event:
        if self._closed:
            raise BusClosed("the bus is closed", topic=topic)
        if payload is not None and not isinstance(payload, Mapping):
            raise TypeError(f"payload must be a mapping, got {type(payload).__name__}")
        subject = self._subject(topic)
        reply = self._subject(reply_to) if reply_to else ""
        if self._pending:
            await asyncio.wait(list(self._pending))
        # numbered after the last await before sending: events leave in the order of their seq, so
        # an event log recording them as they are published sees its ids rise
        event = self._event(topic, payload, source, reply_to)
        data = _encode(event)
        try:
            await self._nc.publish(subject, data, reply=reply)
        except nats.errors.Error as exc:
            raise _bus_error(exc, topic) from exc
        return event

    async def request(
        self,
        topic: str,
        payload: Mapping[str, Any] | None = None,
        *,
        timeout: float = 5.0,
        source: str = "",
    ) -> Event:
        """NATS request/reply: one shared inbox subscription, the first reply wins.

        With no subscriber on ``topic`` at all the server answers at once and
        :class:`RequestTimeout` is raised without waiting for ``timeout``.
        """
        if timeout <= 0:
            raise ValueError(f"timeout must be positive, got {timeout}")
        if self._closed:
            raise BusClosed("the bus is closed", topic=topic)
        if payload is not None and not isinstance(payload, Mapping):
            raise TypeError(f"payload must be a mapping, got {type(payload).__name__}")
        subject = self._subject(topic)
        data = _encode(self._event(topic, payload, source, ""))
        if self._pending:
            await asyncio.wait(list(self._pending))
        try:
            msg = await self._nc.request(subject, data, timeout=timeout)
        except nats.errors.NoRespondersError as exc:
            raise RequestTimeout(
                f"no reply to {topic!r}: nobody subscribes to it", topic=topic, timeout=timeout
            ) from exc
        except nats.errors.TimeoutError as exc:
            raise RequestTimeout(
                f"no reply to {topic!r} within {timeout} s", topic=topic, timeout=timeout
            ) from exc
        except nats.errors.Error as exc:
            raise _bus_error(exc, topic) from exc
        return self._decode(msg, core=True)

    def subscribe(
        self,
        pattern: str | Sequence[str],
        *,
        maxsize: int = DEFAULT_QUEUE_SIZE,
        overflow: Overflow = Overflow.DROP_OLDEST,
        owner: asyncio.Task[Any] | None = _OWNER_DEFAULT,
        group: str | None = None,
    ) -> Subscription:
        if self._closed:
            raise BusClosed("the bus is closed", topic=str(pattern))
        patterns = _patterns(pattern)
        subscription = Subscription(
            patterns,
            maxsize=maxsize,
            overflow=overflow,
            on_close=self._remove,
            on_change=self._repattern,
            group=validate_group(group),
        )
        self._attach(subscription, self._map.subjects_of(patterns))
        _tie_to_owner(subscription, owner)
        return subscription

    async def subscribe_durable(
        self,
        pattern: str | Sequence[str],
        *,
        durable: str,
        maxsize: int = DEFAULT_QUEUE_SIZE,
        owner: asyncio.Task[Any] | None = _OWNER_DEFAULT,
        batch: int = 256,
    ) -> Subscription:
        """A subscription that misses nothing while it, or this process, is away (JetStream).

        The first call with a ``durable`` name creates a durable consumer that
        starts with the events published from then on; later calls with the
        same name (after a restart, say) resume where the last one stopped.
        Events are pulled only as far as the local queue has room, so the
        queue never overflows; each is acknowledged when it enters the queue.
        The patterns are fixed by the consumer's first creation.

        The first durable subscription creates the stream ``<prefix>_events``
        (the prefix with ``.`` as ``_``) over every bus subject with interest
        retention: the server keeps an event until every durable consumer
        whose filter matches has acknowledged it, and keeps none that no
        consumer wants. Reply topics cannot be durable.
        """
        if self._closed:
            raise BusClosed("the bus is closed", topic=str(pattern))
        if not _NAME.match(durable):
            raise ValueError(f"a durable name is letters, digits, '_' and '-', got {durable!r}")
        patterns = _patterns(pattern)
        if any(p.split(".")[0] == _REPLY for p in patterns):
            raise InvalidTopic("reply topics cannot be subscribed durably", topic=",".join(patterns))
        subjects = self._map.subjects_of(patterns)
        try:
            stream = await self._ensure_stream()
            config = js_api.ConsumerConfig(
                deliver_policy=js_api.DeliverPolicy.NEW,
                ack_policy=js_api.AckPolicy.EXPLICIT,
                filter_subjects=list(subjects) if len(subjects) > 1 else None,
            )
            pull = await self._nc.jetstream().pull_subscribe(
                subjects[0], durable=durable, stream=stream, config=config
            )
        except nats.errors.Error as exc:
            raise _bus_error(exc, ",".join(patterns)) from exc
        subscription = _DurableSubscription(patterns, maxsize=maxsize, on_close=self._remove_durable)
        self._durables[subscription] = asyncio.create_task(self._pull(subscription, pull, batch))
        _tie_to_owner(subscription, owner)
        return subscription

    async def flush(self, timeout: float = 5.0) -> None:
        """Wait until the server has processed everything sent so far (subscriptions included).

        Events the server sent back before that (this bus' own included) are
        in their subscriptions' queues when it returns.
        """
        if self._pending:
            await asyncio.wait(list(self._pending))
        try:
            # nats-py writes a PING straight to the socket, ahead of publishes still in its write
            # buffer; that buffer is written before the first PONG is back, so the second PING
            # follows everything sent so far
            for _ in range(2):
                await self._nc.flush(timeout=int(max(1, timeout)))
        except (nats.errors.Error, TimeoutError) as exc:
            raise _bus_error(exc, "") from exc

    async def close(self) -> None:
        """Close every subscription, send what is still buffered, and leave the server (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for subscription in [*self._subjects_of, *self._durables]:
            subscription.close()
        if self._pending:
            await asyncio.wait(list(self._pending))
        try:
            if self._nc.is_connected:
                await self._nc.drain()
            else:
                await self._nc.close()
        except (nats.errors.Error, TimeoutError) as exc:
            _log.warning("closing the nats bus: %r", exc)
            await self._nc.close()

    # -- the event log's stream ----------------------------------------------------

    @property
    def log_stream(self) -> str:
        """The JetStream stream that numbers and keeps the logged events: ``<prefix>_log``."""
        return self._map.prefix.replace(".", "_") + _LOG

    async def ensure_log_stream(self, *, keep_events: int, keep_seconds: float) -> LogState:
        """Create the log's stream, or bring its retention to these limits; where it stands.

        Subjects ``<prefix>_log.>`` (outside the bus' own, so the stream of
        :meth:`subscribe_durable` does not overlap it), limits retention
        (``keep_events`` messages, ``keep_seconds`` old at most, the oldest
        dropped first), file storage, and every stored message republished on
        its bus subject. Several processes may call it at once.
        """
        config = js_api.StreamConfig(
            name=self.log_stream,
            subjects=[self._log_head + ">"],
            retention=js_api.RetentionPolicy.LIMITS,
            discard=js_api.DiscardPolicy.OLD,
            storage=js_api.StorageType.FILE,
            max_msgs=keep_events,
            max_age=keep_seconds,
            republish=js_api.RePublish(src=self._log_head + ">", dest=self._map.subject(">")),
        )
        js = self._nc.jetstream()
        try:
            try:
                await js.add_stream(config)
            except nats.js.errors.BadRequestError:  # there already, maybe with other limits
                await js.update_stream(config)
        except (nats.errors.Error, TimeoutError) as exc:
            raise _bus_error(exc, self._log_head + ">") from exc
        return await self.log_state()

    async def publish_logged(
        self,
        topic: str,
        payload: Mapping[str, Any] | None = None,
        *,
        source: str = "",
        reply_to: str = "",
        timeout: float = 5.0,
    ) -> Event:
        """Publish an event through the log's stream; returns it with ``seq`` = its id in the log.

        Returns once the server stored it (JetStream's acknowledgement), so
        what a caller acknowledges after this is in the log. Subscribers get
        it (republished) with the same ``seq``. While the connection is down
        the acknowledgement cannot come: :class:`RequestTimeout` after
        ``timeout`` seconds (nats-py keeps the message buffered and sends it on
        reconnection, so the event may still be logged then).
        """
        if self._closed:
            raise BusClosed("the bus is closed", topic=topic)
        if payload is not None and not isinstance(payload, Mapping):
            raise TypeError(f"payload must be a mapping, got {type(payload).__name__}")
        if validate_topic(topic).split(".")[0] == _REPLY:
            raise InvalidTopic("reply topics are not logged", topic=topic)
        async with self._log_order:  # FIFO: callers are served in the order they called
            if self._pending:
                await asyncio.wait(list(self._pending))
            event = self._event(topic, payload, source, reply_to)
            sending = asyncio.ensure_future(
                self._nc.jetstream().publish(
                    self._log_head + topic, _encode(event), timeout=timeout, stream=self.log_stream
                )
            )
            # nats-py writes the message to the connection's buffer before the publish first waits
            # (its request inbox exists once ensure_log_stream has talked to JetStream), so one turn
            # of the loop puts it on the wire ahead of the next caller's
            await asyncio.sleep(0)
        try:
            ack = await sending
        except nats.errors.TimeoutError as exc:
            raise RequestTimeout(
                f"the event log ({self.log_stream}) did not acknowledge {topic!r} within {timeout} s: "
                "the NATS server is unreachable or its JetStream is down (the event is sent, and may "
                "be logged, once the connection is back)",
                topic=topic,
                timeout=timeout,
            ) from exc
        except nats.errors.NoRespondersError as exc:
            raise BusError(
                f"no event log stream {self.log_stream!r} on the server (JetStream off, or "
                "ensure_log_stream not called)",
                topic=topic,
            ) from exc
        except nats.errors.Error as exc:
            raise _bus_error(exc, topic) from exc
        return event.model_copy(update={"seq": ack.seq})

    async def log_state(self) -> LogState:
        """Where the log's stream stands, asked after every subscription change sent before the call.

        The server handles this connection's commands in order, so every
        event with an id above the answer's ``last`` reaches the subscriptions
        made before the call.
        """
        if self._pending:
            await asyncio.wait(list(self._pending))
        try:
            state = (await self._nc.jetstream().stream_info(self.log_stream)).state
        except (nats.errors.Error, TimeoutError) as exc:
            raise _bus_error(exc, self._log_head + ">") from exc
        return LogState(first=state.first_seq, last=state.last_seq, messages=state.messages)

    async def read_log(self, after: int, limit: int, *, upto: int | None = None) -> list[tuple[Event, float]]:
        """Up to ``limit`` logged events with ids above ``after`` (and at most ``upto``), in id order,
        each with the wall-clock time the server stored it (seconds since the epoch).

        One ephemeral consumer per call (no acknowledgements), deleted after.
        """
        if after < 0 or limit < 1:
            raise ValueError(f"after must be >= 0 and limit >= 1, got {after}, {limit}")
        state = await self.log_state()
        last = state.last if upto is None else min(upto, state.last)
        start = max(after + 1, state.first, 1)
        if start > last:
            return []
        want = min(limit, last - start + 1)
        js = self._nc.jetstream()
        name = f"read-{uuid.uuid4().hex}"
        config = js_api.ConsumerConfig(
            name=name,
            deliver_policy=js_api.DeliverPolicy.BY_START_SEQUENCE,
            opt_start_seq=start,
            ack_policy=js_api.AckPolicy.NONE,
            inactive_threshold=30.0,
            mem_storage=True,
        )
        found: list[tuple[Event, float]] = []
        try:
            pull = await js.pull_subscribe(self._log_head + ">", stream=self.log_stream, config=config)
            try:
                while len(found) < want:
                    try:
                        msgs = await pull.fetch(min(want - len(found), 256), timeout=2.0)
                    except (nats.errors.TimeoutError, TimeoutError):
                        break  # dropped by retention meanwhile: what is left is read
                    for msg in msgs:
                        entry = self._decode_logged(msg)
                        if entry[0].seq > last:
                            return found
                        found.append(entry)
            finally:
                with contextlib.suppress(nats.errors.Error, TimeoutError):
                    await pull.unsubscribe()
                    await js.delete_consumer(self.log_stream, name)
        except (nats.errors.Error, TimeoutError) as exc:
            raise _bus_error(exc, self._log_head + ">") from exc
        return found

    def _decode_logged(self, msg: Msg) -> tuple[Event, float]:
        body = json.loads(msg.data)
        meta = msg.metadata
        event = Event.model_construct(
            type=validate_topic(msg.subject[len(self._log_head) :]),
            payload=body.get("payload", {}),
            source=body.get("source", ""),
            seq=meta.sequence.stream,
            timestamp=body.get("timestamp", 0.0),
            reply_to=body.get("reply_to", ""),
        )
        return event, meta.timestamp.timestamp()

    # -- core subscriptions ------------------------------------------------------

    def _attach(self, subscription: Subscription, subjects: tuple[str, ...]) -> None:
        self._subjects_of[subscription] = subjects
        if subscription.group is not None:  # NATS picks the member: each has subscriptions of its own
            own = self._grouped.setdefault(subscription, {})
            for subject in subjects:
                if subject not in own:
                    own[subject] = self._interest(subject, subscription.group)
                    own[subject].subscribers[subscription] = None
            return
        for subject in subjects:
            interest = self._interests.get(subject)
            if interest is None:
                interest = self._interests[subject] = self._interest(subject)
            interest.subscribers[subscription] = None

    def _interest(self, subject: str, queue: str = "") -> _Interest:
        interest = _Interest(self, subject, queue)
        interest.ready = self._track(self._nc.subscribe(subject, queue=queue, future=interest))  # type: ignore[arg-type]
        return interest

    def _remove(self, subscription: Subscription) -> None:
        for subject in self._subjects_of.pop(subscription, ()):
            self._leave(subscription, subject)

    def _leave(self, subscription: Subscription, subject: str) -> None:
        if subscription.group is not None:
            own = self._grouped[subscription]
            interest = own.pop(subject)
            if not own:
                del self._grouped[subscription]
        else:
            interest = self._interests[subject]
            interest.subscribers.pop(subscription, None)
            if interest.subscribers:
                return
            del self._interests[subject]
        if not self._closed:  # on close, draining the connection unsubscribes everything
            self._track(_unsubscribe(interest))

    def _repattern(self, subscription: Subscription, patterns: Sequence[str]) -> None:
        checked = _patterns(patterns)
        if subscription.closed:
            return
        old = self._subjects_of.pop(subscription)
        new = self._map.subjects_of(checked)
        self._attach(subscription, new)  # subjects in both keep their NATS subscription: no gap
        for subject in old:
            if subject not in new:
                self._leave(subscription, subject)
        subscription.patterns = checked

    def _dispatch(self, interest: _Interest, msg: Msg) -> None:
        subscribers = interest.subscribers
        if not subscribers:
            return
        event = self._decode(msg, core=True)
        if interest.queue:  # the server chose this member, once for all of the group's subjects
            for subscription in list(subscribers):
                subscription.deliver(event)
            return
        subject = msg.subject
        for subscription in list(subscribers):
            subjects = self._subjects_of.get(subscription, ())
            # an event matching several subjects of one subscription arrives once per subject:
            # only the first matching subject delivers it
            if len(subjects) == 1 or _first_match(subjects, subject) == interest.subject:
                subscription.deliver(event)

    def _track(self, coro: Any) -> asyncio.Task[Any]:
        task = asyncio.get_running_loop().create_task(coro)
        self._pending.add(task)
        task.add_done_callback(self._settled)
        return task

    def _settled(self, task: asyncio.Task[Any]) -> None:
        self._pending.discard(task)
        if not task.cancelled() and task.exception() is not None:
            _log.warning("nats subscription change failed: %r", task.exception())

    # -- durable subscriptions ---------------------------------------------------

    async def _ensure_stream(self) -> str:
        name = self._map.prefix.replace(".", "_") + "_events"
        js = self._nc.jetstream()
        try:
            await js.stream_info(name)
        except nats.js.errors.NotFoundError:
            with contextlib.suppress(nats.js.errors.BadRequestError):  # created meanwhile by another bus
                await js.add_stream(
                    name=name,
                    subjects=[self._map.subject(">")],
                    retention=js_api.RetentionPolicy.INTEREST,
                    storage=js_api.StorageType.FILE,
                )
        return name

    async def _pull(self, subscription: _DurableSubscription, pull: Any, batch: int) -> None:
        try:
            await self._pull_loop(subscription, pull, batch)
        finally:
            # a fetch cancelled mid-way leaves the server's answer in the NATS subscription's queue,
            # where draining the connection would wait for it (30 s): unsubscribe instead (the
            # durable consumer stays on the server)
            with contextlib.suppress(nats.errors.Error, TimeoutError):
                await pull.unsubscribe()

    async def _pull_loop(self, subscription: _DurableSubscription, pull: Any, batch: int) -> None:
        while not subscription.closed:
            room = subscription.maxsize - subscription.qsize()
            if room <= 0:
                await subscription.room.wait()
                subscription.room.clear()
                continue
            try:
                msgs = await pull.fetch(min(room, batch), timeout=1.0)
            except (nats.errors.TimeoutError, TimeoutError):
                continue
            except nats.errors.Error as exc:  # disconnected: nats-py reconnects, try again shortly
                _log.info("durable %s: %r", subscription.pattern, exc)
                await asyncio.sleep(0.2)
                continue
            for msg in msgs:
                try:
                    subscription.deliver(self._decode(msg, core=False))
                except (InvalidTopic, ValueError):
                    _log.exception("dropped an undecodable durable message on %s", msg.subject)
                await msg.ack()

    def _remove_durable(self, subscription: Subscription) -> None:
        task = self._durables.pop(subscription, None)
        if task is not None:
            task.cancel()
            self._track(_stopped(task))  # close() waits for it before draining the connection

    # -- encoding ----------------------------------------------------------------

    def _subject(self, topic: str) -> str:
        subject = self._subject_cache.get(topic)
        if subject is None:
            subject = self._map.subject(validate_topic(topic))
            if len(self._subject_cache) > 10_000:  # bound the cache against unbounded topic spaces
                self._subject_cache.clear()
            self._subject_cache[topic] = subject
        return subject

    def _event(self, topic: str, payload: Mapping[str, Any] | None, source: str, reply_to: str) -> Event:
        return Event.model_construct(
            type=topic,
            payload=dict(payload) if payload else {},
            source=source,
            seq=next(self._seq),
            timestamp=self._clock.now(),
            reply_to=reply_to,
        )

    def _decode(self, msg: Msg, *, core: bool) -> Event:
        body = json.loads(msg.data)
        # a core message's reply subject is authoritative (NATS requests set it); JetStream replaces
        # it with its acknowledgement subject, so durable events take the one in the body
        reply_to = self._map.topic(msg.reply) if core and msg.reply else body.get("reply_to", "")
        seq = body.get("seq", 0)
        headers = msg.headers
        if headers and headers.get("Nats-Stream") == self.log_stream:  # republished by the log's stream
            seq = int(headers["Nats-Sequence"])
            if seq > self.log_seen:
                self.log_seen = seq
        return Event.model_construct(
            type=self._map.topic(msg.subject),
            payload=body.get("payload", {}),
            source=body.get("source", ""),
            seq=seq,
            timestamp=body.get("timestamp", 0.0),
            reply_to=reply_to,
        )


class _DurableSubscription(Subscription):
    """A subscription whose readers tell the puller that the queue has room again."""

    def __init__(self, patterns: tuple[str, ...], *, maxsize: int, on_close: Any) -> None:
        super().__init__(patterns, maxsize=maxsize, overflow=Overflow.DROP_OLDEST, on_close=on_close)
        self.room = asyncio.Event()

    def get_nowait(self) -> Any:
        event = super().get_nowait()
        self.room.set()
        return event

    async def get(self, timeout: float | None = None) -> Any:
        event = await super().get(timeout)
        self.room.set()
        return event


def _encode(event: Event) -> bytes:
    body: dict[str, Any] = {
        "payload": event.payload,
        "source": event.source,
        "seq": event.seq,
        "timestamp": event.timestamp,
    }
    if event.reply_to:
        body["reply_to"] = event.reply_to
    try:
        return json.dumps(body, separators=(",", ":")).encode()
    except (TypeError, ValueError) as exc:
        raise TypeError(f"the payload of {event.type!r} is not JSON-serialisable: {exc}") from exc


def _first_match(subjects: tuple[str, ...], subject: str) -> str | None:
    return next((s for s in subjects if subject_matches(s, subject)), None)


async def _stopped(task: asyncio.Task[None]) -> None:
    with contextlib.suppress(asyncio.CancelledError):
        await task


async def _unsubscribe(interest: _Interest) -> None:
    assert interest.ready is not None
    nats_sub = await interest.ready
    with contextlib.suppress(nats.errors.Error):  # closed or draining: the server forgets it anyway
        await nats_sub.unsubscribe()


def _tie_to_owner(subscription: Subscription, owner: asyncio.Task[Any] | None) -> None:
    if owner is _OWNER_DEFAULT:
        owner = _current_task()
    if owner is not None:
        owner.add_done_callback(lambda _task: subscription.close())


def _parse_url(url: str) -> tuple[list[str], str | None]:
    servers, prefix = [], None
    for part in url.split(","):
        parsed = urllib.parse.urlsplit(part.strip())
        if parsed.scheme not in ("nats", "tls"):
            raise ValueError(f"a NATS bus URL starts with nats:// or tls://, got {part!r}")
        query = urllib.parse.parse_qs(parsed.query)
        if "prefix" in query:
            prefix = query["prefix"][-1]
        servers.append(urllib.parse.urlunsplit((parsed.scheme, parsed.netloc, "", "", "")))
    return servers, prefix


def _bus_error(exc: Exception, topic: str) -> BusError:
    if isinstance(exc, nats.errors.ConnectionClosedError | nats.errors.ConnectionDrainingError):
        return BusClosed(f"the NATS connection is closed: {exc!r}", topic=topic)
    return BusError(f"NATS: {exc!r}", topic=topic)
