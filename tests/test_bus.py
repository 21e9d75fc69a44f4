"""The in-process bus: topics, wildcards, ordering, bounded queues, cleanup, request/reply."""

from __future__ import annotations

import asyncio

import pytest

from txrobot.shared.bus import (
    BusClosed,
    InProcessBus,
    InvalidTopic,
    Overflow,
    RequestTimeout,
    SubscriptionOverflow,
    matches,
)


@pytest.mark.parametrize(
    ("pattern", "topic", "expected"),
    [
        pytest.param("resource.offline", "resource.offline", True, id="exact"),
        pytest.param("resource.*", "resource.offline", True, id="star-one-segment"),
        pytest.param("resource.*", "resource", False, id="star-needs-a-segment"),
        pytest.param("resource.*", "resource.a.b", False, id="star-only-one"),
        pytest.param("robot.**", "robot", True, id="double-star-zero"),
        pytest.param("robot.**", "robot.loomo-1.task.start", True, id="double-star-many"),
        pytest.param("robot.*.task.result", "robot.loomo-1.task.result", True, id="star-in-middle"),
        pytest.param("**", "anything.at.all", True, id="everything"),
        pytest.param("resource.offline", "resource.online", False, id="different"),
    ],
)
def test_wildcard_matching(pattern, topic, expected):
    assert matches(pattern, topic) is expected


@pytest.mark.parametrize(
    "topic",
    [
        pytest.param("", id="empty"),
        pytest.param("a..b", id="empty-segment"),
        pytest.param("a.b c", id="space"),
        pytest.param("a.*", id="wildcard-in-topic"),
        pytest.param("x" * 300, id="too-long"),
    ],
)
async def test_publish_rejects_invalid_topics(topic):
    bus = InProcessBus()
    with pytest.raises(InvalidTopic):
        await bus.publish(topic, {})


@pytest.mark.parametrize("pattern", ["a.**.b", "a..b", "", "a.b$"])
def test_subscribe_rejects_invalid_patterns(pattern):
    with pytest.raises(InvalidTopic):
        InProcessBus().subscribe(pattern, owner=None)


async def test_events_arrive_in_publication_order_with_increasing_seq():
    bus = InProcessBus()
    sub = bus.subscribe("t.*")
    for i in range(100):
        await bus.publish(f"t.{i % 3}", {"i": i})
    received = [await sub.get() for _ in range(100)]
    assert [e.payload["i"] for e in received] == list(range(100))
    assert [e.seq for e in received] == sorted(e.seq for e in received)


async def test_only_matching_subscribers_receive():
    bus = InProcessBus()
    exact, wild, other = bus.subscribe("a.b"), bus.subscribe("a.*"), bus.subscribe("c.*")
    await bus.publish("a.b", {"x": 1})
    assert exact.qsize() == wild.qsize() == 1
    assert other.qsize() == 0


async def test_slow_subscriber_drops_oldest_and_counts_without_blocking_others():
    bus = InProcessBus()
    slow = bus.subscribe("t", maxsize=3)
    fast = bus.subscribe("t", maxsize=1000)
    for i in range(10):
        await bus.publish("t", {"i": i})
    assert slow.dropped == 7
    assert [slow.get_nowait().payload["i"] for _ in range(3)] == [7, 8, 9]
    assert fast.qsize() == 10 and fast.dropped == 0


async def test_disconnect_policy_closes_an_overflowing_subscription():
    bus = InProcessBus()
    sub = bus.subscribe("t", maxsize=2, overflow=Overflow.DISCONNECT)
    for i in range(3):
        await bus.publish("t", {"i": i})
    assert sub.closed
    assert bus.subscription_count == 0
    assert [(await sub.get()).payload["i"] for _ in range(2)] == [0, 1]
    with pytest.raises(SubscriptionOverflow, match="overflowed"):
        await sub.get()


async def test_subscription_is_removed_when_its_task_is_cancelled():
    bus = InProcessBus()
    started = asyncio.Event()

    async def listener():
        sub = bus.subscribe("t")
        started.set()
        async for _ in sub:
            pass

    task = asyncio.create_task(listener())
    await started.wait()
    assert bus.subscription_count == 1
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    assert bus.subscription_count == 0


async def test_closing_twice_is_harmless_and_iteration_ends():
    bus = InProcessBus()
    sub = bus.subscribe("t", owner=None)
    await bus.publish("t", {})
    sub.close()
    sub.close()
    assert [e.type async for e in sub] == ["t"]  # queued events are still read, then it ends
    assert bus.subscription_count == 0


async def test_get_with_timeout_raises_timeout_error():
    sub = InProcessBus().subscribe("t")
    with pytest.raises(TimeoutError):
        await sub.get(timeout=0.01)


async def test_request_reply_round_trip():
    bus = InProcessBus()
    server_sub = bus.subscribe("svc.echo", owner=None)

    async def server():
        request = await server_sub.get()
        await bus.reply(request, {"echo": request.payload["text"]})

    task = asyncio.create_task(server())
    reply = await bus.request("svc.echo", {"text": "hi"}, timeout=1)
    await task
    assert reply.payload == {"echo": "hi"}
    assert bus.subscription_count == 1  # the private reply subscription is gone


async def test_request_without_a_replier_times_out():
    bus = InProcessBus()
    with pytest.raises(RequestTimeout, match="no reply"):
        await bus.request("nobody.home", {}, timeout=0.01)
    assert bus.subscription_count == 0


async def test_closed_bus_refuses_publish_and_subscribe():
    bus = InProcessBus()
    sub = bus.subscribe("t", owner=None)
    await bus.close()
    assert sub.closed
    with pytest.raises(BusClosed):
        await bus.publish("t", {})
    with pytest.raises(BusClosed):
        bus.subscribe("t")


async def test_payload_must_be_a_mapping():
    with pytest.raises(TypeError, match="mapping"):
        await InProcessBus().publish("t", ["not", "a", "dict"])  # type: ignore[arg-type]


async def test_a_subscription_with_several_patterns_gets_each_event_once():
    bus = InProcessBus()
    sub = bus.subscribe(["a.*", "a.b", "c"])
    for topic in ("a.b", "c", "d", "a.x"):
        await bus.publish(topic, {})
    assert [sub.get_nowait().type for _ in range(sub.qsize())] == ["a.b", "c", "a.x"]


async def test_patterns_can_change_and_queued_events_stay():
    bus = InProcessBus()
    sub = bus.subscribe("a")
    await bus.publish("a", {})
    sub.set_patterns(("b",))
    await bus.publish("a", {})
    await bus.publish("b", {})
    assert [sub.get_nowait().type for _ in range(sub.qsize())] == ["a", "b"]
    with pytest.raises(InvalidTopic):
        sub.set_patterns(("bad..pattern",))
    assert sub.patterns == ("b",)
    sub.close()
    assert bus.subscription_count == 0
