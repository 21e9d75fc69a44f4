"""The event log across processes (issue 20): one history when several processes publish on one NATS bus.

Each "process" is a NatsBus connection of its own with the LoggedBus and the event log that
``event_log_for`` gives it, as ``txrobot serve`` builds them, on a real nats-server. Each test has a
subject prefix (hence a log stream) of its own.
"""

from __future__ import annotations

import asyncio
import json
import uuid
from collections.abc import AsyncIterator
from dataclasses import dataclass

import httpx
import pytest
import websockets

from txrobot.services.eventlog import (
    EventHistory,
    EventLog,
    EventLogConfig,
    LoggedBus,
    StreamEventLog,
    event_log_for,
)
from txrobot.services.gateway import Gateway, GatewayConfig
from txrobot.services.remote import RemotePlane
from txrobot.shared.bus import InProcessBus, NatsBus, Subscription
from txrobot.shared.store import EventsExpired, make_store

import _nats
from conftest import TOKEN

nats_server = _nats.nats_server  # the fixture, by its name


@dataclass
class _Process:
    bus: LoggedBus
    nats: NatsBus
    log: StreamEventLog

    async def close(self) -> None:
        await self.log.stop()
        await self.bus.close()


async def _process(url: str, prefix: str, config: EventLogConfig | None = None) -> _Process:
    nats = await NatsBus.connect(url, prefix=prefix)
    log = event_log_for(make_store("memory:"), nats, config)
    assert isinstance(log, StreamEventLog)
    await log.start()
    return _Process(LoggedBus(nats, log), nats, log)


@pytest.fixture
async def two(nats_server: str) -> AsyncIterator[tuple[_Process, _Process]]:
    prefix = f"t{uuid.uuid4().hex[:12]}"
    a = await _process(nats_server, prefix)
    b = await _process(nats_server, prefix)
    try:
        yield a, b
    finally:
        await a.close()
        await b.close()


async def _publish_interleaved(a: _Process, b: _Process, count: int) -> None:
    async def burst(process: _Process, name: str) -> None:
        for i in range(count):
            await process.bus.publish("PersonFall", {"by": name, "i": i}, source=name)
            if i % 7 == 0:
                await asyncio.sleep(0)  # let the other one in

    await asyncio.gather(burst(a, "a"), burst(b, "b"))


async def _resume(process: _Process, sub: Subscription, after: int, patterns: tuple[str, ...]) -> list:
    """What the websocket does for ``?after=``: replay up to the horizon, then live, skipping what was
    replayed (the subscription is made first)."""
    through = await process.log.horizon()
    got = [(e.id, e.payload) async for e in process.log.replay(after, patterns, through=through)]
    return got, through


def test_event_log_for_keeps_the_in_process_log():
    log = event_log_for(make_store("memory:"), InProcessBus())
    assert type(log) is EventLog  # ids = the bus's sequence, durable above the reserved mark, as before


async def test_two_publishers_page_one_history(two):
    a, b = two
    await _publish_interleaved(a, b, 40)
    page_a = await a.log.page(0, 1000)
    page_b = await b.log.page(0, 1000)
    assert [(e.id, e.payload) for e in page_a] == [(e.id, e.payload) for e in page_b]
    ids = [e.id for e in page_a]
    assert ids == list(range(1, 81))  # dense, rising, one order
    assert sorted((e.payload["by"], e.payload["i"]) for e in page_a) == sorted(
        (by, i) for by in "ab" for i in range(40)
    )
    for by in "ab":  # each publisher's own order is kept
        assert [e.payload["i"] for e in page_a if e.payload["by"] == by] == list(range(40))


async def test_subscribers_get_the_log_ids_in_the_log_order(two, nats_server):
    a, b = two
    watcher = await _process(nats_server, a.nats.prefix)
    try:
        sub = watcher.bus.subscribe("PersonFall", maxsize=1000)
        await watcher.nats.flush()
        await _publish_interleaved(a, b, 30)
        live = [await sub.get(timeout=5) for _ in range(60)]
        page = await watcher.log.page(0, 1000)
        assert [(e.seq, e.payload) for e in live] == [(e.id, e.payload) for e in page]
        assert watcher.log.last_id == page[-1].id  # what it received
    finally:
        await watcher.close()


async def test_resuming_after_an_id_from_either_gives_the_rest_once_in_order(two, nats_server):
    a, b = two
    await _publish_interleaved(a, b, 20)
    resume_from = (await a.log.page(0, 1000))[16].id  # an id one process handed out
    gateway = await _process(nats_server, a.nats.prefix)  # a gateway that saw none of it
    try:
        sub = gateway.bus.subscribe("PersonFall", maxsize=1000)
        more = asyncio.create_task(_publish_interleaved(a, b, 15))  # goes on during the resume
        replayed, through = await _resume(gateway, sub, resume_from, ("PersonFall",))
        await more
        await gateway.nats.flush()
        live = []
        while (event := sub.get_nowait()) is not None:
            if event.seq > through:  # replayed already
                live.append((event.seq, event.payload))
        got = replayed + live
        expected = [(e.id, e.payload) for e in await b.log.page(resume_from, 1000)]
        assert got == expected
        assert [i for i, _ in got] == list(range(resume_from + 1, 71))
    finally:
        await gateway.close()


async def test_a_restarted_publisher_goes_on_above_every_id(two, nats_server):
    a, b = two
    await _publish_interleaved(a, b, 10)
    top = (await b.log.page(0, 1000))[-1].id
    await a.close()
    again = await _process(nats_server, b.nats.prefix)
    try:
        assert again.log.last_id == top  # resumed from the stream, not from 0
        event = await again.bus.publish("PersonFall", {"after": "restart"})
        await b.bus.publish("PersonFall", {"from": "b"})
        assert event.seq == top + 1
        assert [e.id for e in await b.log.page(top, 10)] == [top + 1, top + 2]
    finally:
        await again.close()


async def test_liveness_and_requests_stay_out_of_the_log(two):
    a, b = two
    poses = b.bus.subscribe("robot.pose")
    calls = b.bus.subscribe("rpc.ping")
    await b.nats.flush()
    await a.bus.publish("robot.pose", {"x": 1.0})
    assert (await poses.get(timeout=5)).payload == {"x": 1.0}  # delivered live

    async def answer() -> None:
        request = await calls.get(timeout=5)
        await b.bus.reply(request, {"pong": True})

    server = asyncio.create_task(answer())
    reply = await a.bus.request("rpc.ping", {}, timeout=5)
    await server
    assert reply.payload == {"pong": True}
    await a.bus.publish("PersonFall", {})
    assert [e.type for e in await b.log.page(0, 100)] == ["PersonFall"]


async def test_retention_trims_the_shared_log(nats_server):
    prefix = f"t{uuid.uuid4().hex[:12]}"
    config = EventLogConfig(keep_events=5)
    a = await _process(nats_server, prefix, config)
    b = await _process(nats_server, prefix, config)
    try:
        for i in range(12):
            await (a if i % 2 else b).bus.publish("PersonFall", {"i": i})
        assert [e.payload["i"] for e in await a.log.page(0, 100)] == list(range(7, 12))
        assert await b.log.oldest_id() == 8
        assert [e.id for e in await b.log.page(7, 100)] == [8, 9, 10, 11, 12]  # right at the edge
        with pytest.raises(EventsExpired, match="no longer kept") as expired:
            await b.log.page(3, 100)
        assert expired.value.trimmed == 7
        with pytest.raises(EventsExpired):
            [e async for e in a.log.replay(2, ("**",), through=12)]
        assert await a.log.trim() == 7  # the server trims by itself: a pass only reports it
    finally:
        await a.close()
        await b.close()


@pytest.mark.parametrize(
    ("after", "message"),
    [pytest.param(-1, "non-negative", id="negative")],
)
async def test_a_bad_id_is_refused(two, after, message):
    a, _ = two
    with pytest.raises(ValueError, match=message):
        await a.log.page(after, 10)


# -- the websocket of two gateway processes ----------------------------------------------


async def _gateway(url: str, prefix: str, state_dir) -> tuple[Gateway, _Process]:
    """A gateway process as ``txrobot serve gateway`` builds it: a RemotePlane whose bus is logged."""
    process = await _process(url, prefix)
    plane = RemotePlane(process.bus, events=process.log)
    gateway = Gateway(plane, GatewayConfig(port=0, robot_port=0, token=TOKEN, state_dir=state_dir))
    await gateway.start()
    return gateway, process


async def _ws_events(ws, count: int) -> list[dict]:
    got = []
    while len(got) < count:
        message = json.loads(await asyncio.wait_for(ws.recv(), 5))
        if message["op"] == "event":
            got.append(message["event"])
    return got


async def test_a_websocket_resumes_on_the_other_gateway_with_every_event_once_in_order(nats_server, tmp_path):
    prefix = f"t{uuid.uuid4().hex[:12]}"
    one, first_process = await _gateway(nats_server, prefix, tmp_path / "one")
    two, second_process = await _gateway(nats_server, prefix, tmp_path / "two")
    try:
        topics = f"/ws?token={TOKEN}&topics=PersonFall"
        async with websockets.connect(one.url.replace("http", "ws", 1) + topics) as ws:
            assert json.loads(await ws.recv())["op"] == "subscribed"
            await _publish_interleaved(first_process, second_process, 5)
            first = await _ws_events(ws, 10)
        await _publish_interleaved(first_process, second_process, 20)  # missed while away

        async def keep_publishing() -> None:
            for i in range(10):
                await (first_process if i % 2 else second_process).bus.publish("PersonFall", {"late": i})
                await asyncio.sleep(0.002)

        resume = two.url.replace("http", "ws", 1) + topics + f"&after={first[-1]['id']}"
        async with websockets.connect(resume) as ws:
            publisher = asyncio.create_task(keep_publishing())
            rest = await _ws_events(ws, 50)
            await publisher
        ids = [e["id"] for e in first + rest]
        assert ids == list(range(1, 61))  # every event once, in the log's order
        page = await second_process.log.page(0, 1000)
        assert [e["payload"] for e in first + rest] == [e.payload for e in page]
        api = httpx.AsyncClient(headers={"Authorization": f"Bearer {TOKEN}"})
        async with api:
            query = {"after": 0, "limit": 1000}
            pages = [(await api.get(g.url + "/events", params=query)).json() for g in (one, two)]
        assert pages[0]["events"] == pages[1]["events"]  # GET /events pages one history on both
        assert [e["id"] for e in pages[0]["events"]] == ids
    finally:
        await one.stop()
        await two.stop()
        await first_process.close()
        await second_process.close()


def test_both_logs_offer_what_the_gateway_reads():
    def reads(log: EventHistory) -> EventHistory:  # a type check (mypy) as much as a test
        return log

    for cls in (EventLog, StreamEventLog):
        for name in ("last_id", "horizon", "durable", "page", "replay", "oldest_id", "start", "stop"):
            assert hasattr(cls, name), (cls.__name__, name)
    assert reads(EventLog(make_store("memory:"), InProcessBus()))


async def test_a_logged_publish_waiting_for_a_subscription_is_not_overtaken(nats_server):
    """Regression: a logged publish waiting for a subscription change to settle was overtaken by one
    started after it (its id came out lower), so one process's events were logged out of order."""
    process = await _process(nats_server, f"t{uuid.uuid4().hex[:12]}")
    try:
        subscription = process.nats.subscribe("x.*")  # a subscription change still in flight
        settling = next(iter(process.nats._pending))
        later: list[asyncio.Task] = []
        loop = asyncio.get_running_loop()
        # something woken as the change settles (a tick) publishes after the first caller
        settling.add_done_callback(
            lambda _: later.append(loop.create_task(process.nats.publish_logged("x.second")))
        )
        first = await loop.create_task(process.nats.publish_logged("x.first"))
        second = await later[0]
        assert first.seq < second.seq
        subscription.close()
    finally:
        await process.close()
