"""One bus contract, two backends: the in-process bus and the NATS bus on a real nats-server.

The behaviours every ``Bus`` shares run against both (``inprocess``, ``nats``);
the NATS-only ones follow: two connections, a server restart, durable
(JetStream) subscriptions, and the topic↔subject mapping.
"""

from __future__ import annotations

import asyncio
import uuid
from collections.abc import AsyncIterator

import pytest
from hypothesis import given
from hypothesis import strategies as st

from txrobot.shared.bus import (
    Bus,
    BusClosed,
    BusError,
    InProcessBus,
    InvalidTopic,
    NatsBus,
    Overflow,
    RequestTimeout,
    SubscriptionOverflow,
    make_bus,
    matches,
)
from txrobot.shared.bus.nats import SubjectMap, subject_matches

import _nats
from _nats import NatsServer

nats_server = _nats.nats_server  # the fixtures, by their names
restartable_nats = _nats.restartable_nats


def _prefix() -> str:
    """A subject prefix of its own per bus family, so tests sharing one server never meet."""
    return f"t{uuid.uuid4().hex[:12]}"


@pytest.fixture(params=[pytest.param("inprocess", id="inprocess"), pytest.param("nats", id="nats")])
async def bus(request: pytest.FixtureRequest) -> AsyncIterator[Bus]:
    if request.param == "inprocess":
        made: Bus = InProcessBus()
    else:
        url = request.getfixturevalue("nats_server")
        made = await NatsBus.connect(url, prefix=_prefix())
    try:
        yield made
    finally:
        await made.close()


async def settle(bus: Bus) -> None:
    """Wait until every event published so far has reached the local queues.

    NATS answers the flush's PING after the messages before it, and the bus
    dispatches them in its read loop, so they are all queued once it returns.
    """
    if isinstance(bus, NatsBus):
        await bus.flush()


def count(bus: Bus) -> int:
    assert isinstance(bus, InProcessBus | NatsBus)
    return bus.subscription_count


# -- the shared contract ---------------------------------------------------------


@pytest.mark.parametrize(
    "topic",
    [
        pytest.param("", id="empty"),
        pytest.param("a..b", id="empty-segment"),
        pytest.param("a.b c", id="space"),
        pytest.param("a.*", id="wildcard-in-topic"),
        pytest.param("a.>", id="nats-wildcard"),
        pytest.param("x" * 300, id="too-long"),
    ],
)
async def test_publish_rejects_invalid_topics(bus, topic):
    with pytest.raises(InvalidTopic):
        await bus.publish(topic, {})


@pytest.mark.parametrize("pattern", ["a.**.b", "a..b", "", "a.b$", "a.>"])
async def test_subscribe_rejects_invalid_patterns(bus, pattern):
    with pytest.raises(InvalidTopic):
        bus.subscribe(pattern, owner=None)


async def test_events_arrive_in_publication_order_with_increasing_seq(bus):
    sub = bus.subscribe("t.*")
    for i in range(100):
        await bus.publish(f"t.{i % 3}", {"i": i})
    received = [await sub.get(timeout=5) for _ in range(100)]
    assert [e.payload["i"] for e in received] == list(range(100))
    assert [e.seq for e in received] == sorted(e.seq for e in received)


async def test_an_event_carries_its_fields(bus):
    sub = bus.subscribe("a.b")
    sent = await bus.publish("a.b", {"n": 1, "nested": {"x": [1, 2.5, None, "s"]}}, source="me")
    got = await sub.get(timeout=5)
    assert (got.type, got.payload, got.source, got.seq, got.reply_to) == (
        "a.b",
        sent.payload,
        "me",
        sent.seq,
        "",
    )
    assert got.timestamp == pytest.approx(sent.timestamp)


async def test_only_matching_subscribers_receive(bus):
    exact, wild, other = bus.subscribe("a.b"), bus.subscribe("a.*"), bus.subscribe("c.*")
    await bus.publish("a.b", {"x": 1})
    await settle(bus)
    assert exact.qsize() == wild.qsize() == 1
    assert other.qsize() == 0


@pytest.mark.parametrize(
    ("pattern", "topics", "expected"),
    [
        pytest.param("r.*", ["r", "r.a", "r.a.b"], ["r.a"], id="star-one-segment"),
        pytest.param("r.**", ["r", "r.a", "r.a.b", "rx.a"], ["r", "r.a", "r.a.b"], id="double-star"),
        pytest.param("r.*.t", ["r.a.t", "r.a.u", "r.t"], ["r.a.t"], id="star-in-middle"),
        pytest.param("**", ["a", "b.c", "d.e.f"], ["a", "b.c", "d.e.f"], id="everything"),
    ],
)
async def test_wildcards_select_the_same_topics(bus, pattern, topics, expected):
    sub = bus.subscribe(pattern)
    for topic in topics:
        await bus.publish(topic, {})
    await settle(bus)
    assert [sub.get_nowait().type for _ in range(sub.qsize())] == expected


async def test_slow_subscriber_drops_oldest_and_counts_without_blocking_others(bus):
    slow = bus.subscribe("t", maxsize=3)
    fast = bus.subscribe("t", maxsize=1000)
    for i in range(10):
        await bus.publish("t", {"i": i})
    await settle(bus)
    assert slow.dropped == 7
    assert [slow.get_nowait().payload["i"] for _ in range(3)] == [7, 8, 9]
    assert fast.qsize() == 10 and fast.dropped == 0


async def test_disconnect_policy_closes_an_overflowing_subscription(bus):
    sub = bus.subscribe("t", maxsize=2, overflow=Overflow.DISCONNECT)
    for i in range(3):
        await bus.publish("t", {"i": i})
    await settle(bus)
    assert sub.closed
    assert count(bus) == 0
    assert [(await sub.get()).payload["i"] for _ in range(2)] == [0, 1]
    with pytest.raises(SubscriptionOverflow, match="overflowed"):
        await sub.get()


async def test_subscription_is_removed_when_its_task_is_cancelled(bus):
    started = asyncio.Event()

    async def listener():
        sub = bus.subscribe("t")
        started.set()
        async for _ in sub:
            pass

    task = asyncio.create_task(listener())
    await started.wait()
    assert count(bus) == 1
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    assert count(bus) == 0


async def test_closing_twice_is_harmless_and_iteration_ends(bus):
    sub = bus.subscribe("t", owner=None)
    await bus.publish("t", {})
    await settle(bus)
    sub.close()
    sub.close()
    assert [e.type async for e in sub] == ["t"]  # queued events are still read, then it ends
    assert count(bus) == 0


async def test_a_closed_subscription_gets_nothing_more(bus):
    sub = bus.subscribe("t", owner=None)
    sub.close()
    await bus.publish("t", {})
    await settle(bus)
    assert sub.qsize() == 0


async def test_get_with_timeout_raises_timeout_error(bus):
    sub = bus.subscribe("t")
    with pytest.raises(TimeoutError):
        await sub.get(timeout=0.01)


async def test_request_reply_round_trip(bus):
    server_sub = bus.subscribe("svc.echo", owner=None)

    async def server():
        request = await server_sub.get()
        assert request.reply_to.startswith("_reply.")
        await bus.reply(request, {"echo": request.payload["text"]}, source="echo")

    task = asyncio.create_task(server())
    reply = await bus.request("svc.echo", {"text": "hi"}, timeout=5)
    await task
    assert (reply.payload, reply.source) == ({"echo": "hi"}, "echo")
    assert count(bus) == 1  # the private reply subscription is gone


async def test_request_without_a_replier_times_out(bus):
    with pytest.raises(RequestTimeout, match="no reply"):
        await bus.request("nobody.home", {}, timeout=0.05)
    assert count(bus) == 0


async def test_reply_needs_a_request(bus):
    sub = bus.subscribe("plain")
    await bus.publish("plain", {})
    with pytest.raises(InvalidTopic, match="expects no reply"):
        await bus.reply(await sub.get(timeout=5), {})


async def test_closed_bus_refuses_publish_and_subscribe(bus):
    sub = bus.subscribe("t", owner=None)
    await bus.close()
    await bus.close()
    assert sub.closed
    with pytest.raises(BusClosed):
        await bus.publish("t", {})
    with pytest.raises(BusClosed):
        bus.subscribe("t")


async def test_payload_must_be_a_mapping(bus):
    with pytest.raises(TypeError, match="mapping"):
        await bus.publish("t", ["not", "a", "dict"])  # type: ignore[arg-type]


async def test_a_subscription_with_several_patterns_gets_each_event_once(bus):
    sub = bus.subscribe(["a.*", "a.b", "c", "a.**"])
    for topic in ("a.b", "c", "d", "a.x", "a", "a.b.c"):
        await bus.publish(topic, {})
    await settle(bus)
    assert [sub.get_nowait().type for _ in range(sub.qsize())] == ["a.b", "c", "a.x", "a", "a.b.c"]


async def test_patterns_can_change_and_queued_events_stay(bus):
    sub = bus.subscribe("a")
    await bus.publish("a", {})
    await settle(bus)
    sub.set_patterns(("b",))
    await bus.publish("a", {})
    await bus.publish("b", {})
    await settle(bus)
    assert [sub.get_nowait().type for _ in range(sub.qsize())] == ["a", "b"]
    with pytest.raises(InvalidTopic):
        sub.set_patterns(("bad..pattern",))
    assert sub.patterns == ("b",)
    sub.close()
    assert count(bus) == 0


async def test_a_pattern_kept_across_a_change_loses_nothing(bus):
    sub = bus.subscribe(["k", "x"])
    await bus.publish("k", {"i": 0})
    sub.set_patterns(("k", "y"))
    await bus.publish("k", {"i": 1})
    await bus.publish("x", {})
    await bus.publish("y", {})
    await settle(bus)
    assert [sub.get_nowait().type for _ in range(sub.qsize())] == ["k", "k", "y"]


# -- queue groups --------------------------------------------------------------------


def drain(sub) -> list[int]:
    """The ``i`` of every event queued on ``sub`` (taken off the queue)."""
    return [sub.get_nowait().payload["i"] for _ in range(sub.qsize())]


async def test_a_group_gets_each_event_once_spread_across_its_members(bus):
    members = [bus.subscribe("job.*", group="workers") for _ in range(3)]
    for i in range(60):
        await bus.publish(f"job.{i % 2}", {"i": i})
    await settle(bus)
    shares = [drain(member) for member in members]
    assert sorted(i for share in shares for i in share) == list(range(60))
    assert all(share for share in shares)  # every member took part
    assert all(share == sorted(share) for share in shares)  # each in publication order


async def test_ungrouped_and_other_groups_still_get_everything(bus):
    plain = bus.subscribe("job.*")
    first = [bus.subscribe("job.*", group="a") for _ in range(2)]
    second = bus.subscribe("job.new", group="b")
    for i in range(10):
        await bus.publish("job.new", {"i": i})
    await settle(bus)
    assert drain(plain) == drain(second) == list(range(10))
    assert sorted(drain(first[0]) + drain(first[1])) == list(range(10))


async def test_a_closed_members_share_goes_to_the_others(bus):
    leaving, staying = bus.subscribe("job", group="g"), bus.subscribe("job", group="g")
    await bus.publish("job", {"i": 0})
    await settle(bus)  # over NATS, an event still on its way to a closed member is lost with it
    leaving.close()
    for i in range(1, 11):
        await bus.publish("job", {"i": i})
    await settle(bus)
    left, stayed = drain(leaving), drain(staying)
    assert left in ([], [0])  # what it had before closing stays readable
    assert sorted(left + stayed) == list(range(11))
    assert count(bus) == 1


async def test_a_member_with_several_patterns_gets_an_event_once(bus):
    member = bus.subscribe(["job.*", "job.a", "job.**"], group="g")
    for i, topic in enumerate(("job.a", "job.b", "job", "other")):
        await bus.publish(topic, {"i": i})
    await settle(bus)
    assert drain(member) == [0, 1, 2]


async def test_a_member_that_changes_its_patterns_stays_in_its_group(bus):
    moving, staying = bus.subscribe("a", group="g"), bus.subscribe(["a", "b"], group="g")
    moving.set_patterns(("b", "c"))
    for i, topic in enumerate(("a", "a", "c", "c")):
        await bus.publish(topic, {"i": i})
    await settle(bus)
    assert (drain(moving), drain(staying)) == ([2, 3], [0, 1])
    for i in range(4, 24):
        await bus.publish("b", {"i": i})  # both take "b": shared
    await settle(bus)
    shares = [drain(moving), drain(staying)]
    assert sorted(shares[0] + shares[1]) == list(range(4, 24)) and all(shares)


@pytest.mark.parametrize("group", ["", "has space", "a.b", "x" * 65, 7])
async def test_a_group_name_is_one_plain_segment(bus, group):
    with pytest.raises(ValueError, match="queue group name"):
        bus.subscribe("job", group=group, owner=None)
    assert count(bus) == 0


async def test_requests_to_a_group_are_load_balanced(bus):
    served: dict[str, int] = {}

    async def worker(name: str) -> None:
        async for request in bus.subscribe("svc.work", group="svc"):
            served[name] = served.get(name, 0) + 1
            await bus.reply(request, {"by": name, "n": request.payload["n"]})

    workers = [asyncio.create_task(worker(f"w{k}")) for k in range(2)]
    await asyncio.sleep(0)  # both have subscribed
    await settle(bus)
    replies = [await bus.request("svc.work", {"n": n}, timeout=5) for n in range(20)]
    for task in workers:
        task.cancel()
    await asyncio.gather(*workers, return_exceptions=True)
    assert [r.payload["n"] for r in replies] == list(range(20))  # each answered once
    assert sum(served.values()) == 20 and len(served) == 2


# -- choosing a backend ------------------------------------------------------------


@pytest.mark.parametrize("url", [pytest.param(None, id="none"), "", "inprocess:", "  "])
async def test_make_bus_gives_the_in_process_bus_by_default(url):
    assert isinstance(await make_bus(url), InProcessBus)


@pytest.mark.parametrize("url", ["redis://localhost:6379", "localhost:4222", "kafka:"])
async def test_make_bus_rejects_an_unknown_scheme(url):
    with pytest.raises(ValueError, match="unknown bus URL"):
        await make_bus(url)


async def test_make_bus_connects_to_nats_with_a_prefix(nats_server):
    bus = await make_bus(f"{nats_server}?prefix=site-1.txrobot")
    try:
        assert isinstance(bus, NatsBus) and bus.prefix == "site-1.txrobot" and bus.connected
    finally:
        await bus.close()


async def test_connecting_to_no_server_is_a_bus_error():
    with pytest.raises(BusError, match="cannot connect"):
        await NatsBus.connect("nats://127.0.0.1:9", connect_timeout=1)


# -- NATS only ---------------------------------------------------------------------


async def test_two_connections_see_each_others_events(nats_server):
    prefix = _prefix()
    a = await NatsBus.connect(nats_server, prefix=prefix)
    b = await NatsBus.connect(nats_server, prefix=prefix)
    try:
        at_a, at_b = a.subscribe("chat.*"), b.subscribe("chat.**")
        await a.flush()
        await b.flush()  # the server has both SUBs: the other side's events reach them
        await a.publish("chat.from-a", {"n": 1}, source="a")
        await b.publish("chat.from-b", {"n": 2}, source="b")
        got_a = [(await at_a.get(timeout=5)).type for _ in range(2)]
        got_b = [(await at_b.get(timeout=5)).type for _ in range(2)]
        assert sorted(got_a) == sorted(got_b) == ["chat.from-a", "chat.from-b"]
    finally:
        await a.close()
        await b.close()


async def test_request_reply_across_connections(nats_server):
    prefix = _prefix()
    client = await NatsBus.connect(nats_server, prefix=prefix)
    server = await NatsBus.connect(nats_server, prefix=prefix)
    try:
        requests = server.subscribe("svc.add", owner=None)
        await server.flush()

        async def serve():
            async for request in requests:
                await server.reply(request, {"sum": sum(request.payload["terms"])})

        task = asyncio.create_task(serve())
        replies = await asyncio.gather(*(client.request("svc.add", {"terms": [i, 1]}) for i in range(20)))
        assert [r.payload["sum"] for r in replies] == [i + 1 for i in range(20)]
        task.cancel()
    finally:
        await client.close()
        await server.close()


async def test_a_group_spans_connections(nats_server):
    prefix = _prefix()
    buses = [await NatsBus.connect(nats_server, prefix=prefix) for _ in range(3)]
    publisher, *workers = buses
    try:
        members = [bus.subscribe("job", group="g") for bus in workers]
        watcher = workers[0].subscribe("job")
        for bus in workers:
            await bus.flush()
        for i in range(40):
            await publisher.publish("job", {"i": i})
        await publisher.flush()
        for bus in workers:
            await bus.flush()
        shares = [drain(member) for member in members]
        assert sorted(shares[0] + shares[1]) == list(range(40)) and all(shares)
        assert drain(watcher) == list(range(40))
    finally:
        for bus in buses:
            await bus.close()


async def test_different_prefixes_do_not_meet(nats_server):
    one = await NatsBus.connect(nats_server, prefix=_prefix())
    two = await NatsBus.connect(nats_server, prefix=_prefix())
    try:
        sub = two.subscribe("**")
        await two.flush()
        await one.publish("a.b", {})
        await one.flush()
        await two.flush()
        assert sub.qsize() == 0
    finally:
        await one.close()
        await two.close()


async def test_a_payload_that_is_not_json_is_refused(bus):
    if not isinstance(bus, NatsBus):
        pytest.skip("the in-process bus passes payloads by reference")
    with pytest.raises(TypeError, match="JSON"):
        await bus.publish("t", {"when": object()})


async def test_close_sends_what_was_published_before(nats_server):
    prefix = _prefix()
    listener = await NatsBus.connect(nats_server, prefix=prefix)
    sub = listener.subscribe("burst", maxsize=10_000)
    await listener.flush()
    talker = await NatsBus.connect(nats_server, prefix=prefix)
    for i in range(2_000):
        await talker.publish("burst", {"i": i})
    await talker.close()
    try:
        assert [(await sub.get(timeout=5)).payload["i"] for _ in range(2_000)] == list(range(2_000))
    finally:
        await listener.close()


async def _until_reconnected(bus: NatsBus, reconnects: int = 1, timeout: float = 15.0) -> None:
    async with asyncio.timeout(timeout):
        while bus.reconnects < reconnects or not bus.connected:
            await asyncio.sleep(0.02)


async def test_subscriptions_survive_a_server_restart(restartable_nats: NatsServer):
    prefix = _prefix()
    bus = await NatsBus.connect(restartable_nats.url, prefix=prefix, reconnect_time_wait=0.1)
    other = await NatsBus.connect(restartable_nats.url, prefix=prefix, reconnect_time_wait=0.1)
    try:
        sub = bus.subscribe(["robot.*", "lease.**"])
        await bus.flush()
        await other.publish("robot.pose", {"i": 0})
        assert (await sub.get(timeout=5)).payload == {"i": 0}

        restartable_nats.restart()
        await _until_reconnected(bus)
        await _until_reconnected(other)
        await bus.flush()
        await other.flush()  # both have re-sent their subscriptions

        await other.publish("robot.pose", {"i": 1})
        await other.publish("lease.granted", {"i": 2})
        await bus.publish("robot.pose", {"i": 3})
        got = sorted([(await sub.get(timeout=5)).payload["i"] for _ in range(3)])
        assert got == [1, 2, 3]
        new = bus.subscribe("fresh")  # a subscription made after the restart works too
        await other.flush()
        await bus.publish("fresh", {})
        assert (await new.get(timeout=5)).type == "fresh"
    finally:
        await bus.close()
        await other.close()


async def test_events_published_while_disconnected_are_sent_on_reconnection(
    restartable_nats: NatsServer,
):
    bus = await NatsBus.connect(restartable_nats.url, prefix=_prefix(), reconnect_time_wait=0.1)
    try:
        sub = bus.subscribe("buffered")
        await bus.flush()
        restartable_nats.stop()
        async with asyncio.timeout(10):
            while bus.connected:
                await asyncio.sleep(0.02)
        for i in range(5):
            await bus.publish("buffered", {"i": i})  # buffered by the client
        late = bus.subscribe("late")  # subscribed while down: sent on reconnection
        await bus.publish("late", {})
        restartable_nats.start()
        await _until_reconnected(bus)
        assert [(await sub.get(timeout=5)).payload["i"] for _ in range(5)] == list(range(5))
        assert (await late.get(timeout=5)).type == "late"
        await bus.flush()
        assert late.qsize() == 0  # once, although the SUB went out twice
    finally:
        await bus.close()


async def test_a_durable_subscription_gets_what_it_missed(nats_server):
    prefix = _prefix()
    publisher = await NatsBus.connect(nats_server, prefix=prefix)
    first = await NatsBus.connect(nats_server, prefix=prefix)
    try:
        sub = await first.subscribe_durable(["job.*", "audit.**"], durable="worker", maxsize=4)
        for i in range(10):  # more than the queue holds: pulled as it is read, nothing dropped
            await publisher.publish("job.new", {"i": i})
        assert [(await sub.get(timeout=5)).payload["i"] for _ in range(10)] == list(range(10))
        assert sub.dropped == 0
        await first.close()

        for i in range(10, 15):  # nobody is listening now
            await publisher.publish("job.new" if i % 2 else "audit", {"i": i})
        await publisher.flush()
        again = await NatsBus.connect(nats_server, prefix=prefix)
        try:
            resumed = await again.subscribe_durable(["job.*", "audit.**"], durable="worker")
            got = [await resumed.get(timeout=5) for _ in range(5)]
            assert [e.payload["i"] for e in got] == list(range(10, 15))
            assert {e.type for e in got} == {"job.new", "audit"}
            assert resumed.qsize() == 0
        finally:
            await again.close()
    finally:
        await publisher.close()
        await first.close()


async def test_a_durable_event_keeps_its_reply_topic(nats_server):
    bus = await NatsBus.connect(nats_server, prefix=_prefix())
    try:
        sub = await bus.subscribe_durable("ask", durable="asker")
        await bus.publish("ask", {}, reply_to="answers.here")
        assert (await sub.get(timeout=5)).reply_to == "answers.here"
    finally:
        await bus.close()


@pytest.mark.parametrize(
    ("kwargs", "error"),
    [
        pytest.param({"pattern": "a", "durable": "has space"}, ValueError, id="bad-name"),
        pytest.param({"pattern": "_reply.*", "durable": "r"}, InvalidTopic, id="reply-topic"),
        pytest.param({"pattern": "a..b", "durable": "r"}, InvalidTopic, id="bad-pattern"),
    ],
)
async def test_subscribe_durable_checks_its_arguments(nats_server, kwargs, error):
    bus = await NatsBus.connect(nats_server, prefix=_prefix())
    try:
        with pytest.raises(error):
            await bus.subscribe_durable(kwargs.pop("pattern"), **kwargs)
    finally:
        await bus.close()


# -- the topic ↔ subject mapping -----------------------------------------------------

_SEGMENT = st.text(alphabet="abcXYZ019_-", min_size=1, max_size=6)
_TOPIC = st.lists(_SEGMENT, min_size=1, max_size=5).map(".".join)
_PATTERN = st.tuples(st.lists(st.one_of(_SEGMENT, st.just("*")), min_size=0, max_size=4), st.booleans()).map(
    lambda parts: ".".join([*parts[0], "**"] if parts[1] or not parts[0] else parts[0])
)


@given(topic=st.one_of(_TOPIC, _TOPIC.map(lambda t: "_reply." + t)), prefix=_TOPIC)
def test_a_topic_maps_to_a_subject_and_back(topic, prefix):
    mapping = SubjectMap(prefix)
    subject = mapping.subject(topic)
    assert mapping.topic(subject) == topic
    assert subject.startswith("_INBOX." if topic.startswith("_reply.") else prefix + ".")


@given(pattern=_PATTERN, topic=_TOPIC)
def test_the_subjects_of_a_pattern_match_exactly_its_topics(pattern, topic):
    mapping = SubjectMap("p")
    subject = mapping.subject(topic)
    assert any(subject_matches(s, subject) for s in mapping.subjects(pattern)) is matches(pattern, topic)


@pytest.mark.parametrize(
    ("pattern", "subjects"),
    [
        pytest.param("a.b", ("p.a.b",), id="exact"),
        pytest.param("a.*", ("p.a.*",), id="star"),
        pytest.param("a.**", ("p.a", "p.a.>"), id="double-star"),
        pytest.param("**", ("p.>",), id="everything"),
        pytest.param("_reply.x1", ("_INBOX.x1",), id="reply"),
    ],
)
def test_patterns_map_onto_nats_subjects(pattern, subjects):
    assert SubjectMap("p").subjects(pattern) == subjects


@pytest.mark.parametrize("subject", ["other.a", "p", "$JS.API.INFO", "_INBOX.a b"])
def test_a_foreign_subject_has_no_topic(subject):
    with pytest.raises(InvalidTopic):
        SubjectMap("p").topic(subject)
