"""Bus connection faults (issue 20): the nats-server stopped and started again on its port and store.

What holds across the outage: core subscriptions receive again (re-sent by nats-py), durable
subscriptions get what JetStream kept while they were away and nothing twice, the event log's ids
go on from the stream (kept in the server's store directory). While the connection is down a core
publish is buffered by nats-py (sent on reconnection, ``pending_size`` bytes at most, then
:class:`BusError`); a logged publish cannot be numbered and raises :class:`RequestTimeout` after
``EventLogConfig.ack_timeout`` (its message stays buffered: once the connection is back the server
logs it). The tests of the plain bus across a restart are in tests/test_bus_conformance.py.
"""

from __future__ import annotations

import asyncio
import uuid

import pytest

from txrobot.services.eventlog import EventLogConfig, LoggedBus, StreamEventLog
from txrobot.shared.bus import NatsBus, RequestTimeout

import _nats
from _nats import NatsServer

restartable_nats = _nats.restartable_nats  # the fixture, by its name


def _prefix() -> str:
    return f"t{uuid.uuid4().hex[:12]}"


async def _connect(server: NatsServer, prefix: str) -> NatsBus:
    return await NatsBus.connect(server.url, prefix=prefix, reconnect_time_wait=0.1)


async def _logged(bus: NatsBus, config: EventLogConfig | None = None) -> LoggedBus:
    log = StreamEventLog(bus, config)
    await log.start()
    return LoggedBus(bus, log)


async def _reconnected(*buses: NatsBus, timeout: float = 15.0) -> None:
    async with asyncio.timeout(timeout):
        while not all(bus.connected and bus.reconnects >= 1 for bus in buses):
            await asyncio.sleep(0.02)
    for bus in buses:
        await bus.flush()  # subscriptions re-sent and processed


async def _disconnected(bus: NatsBus, timeout: float = 10.0) -> None:
    async with asyncio.timeout(timeout):
        while bus.connected:
            await asyncio.sleep(0.02)


async def test_the_log_goes_on_across_a_server_restart(restartable_nats: NatsServer):
    prefix = _prefix()
    a, b = await _connect(restartable_nats, prefix), await _connect(restartable_nats, prefix)
    try:
        one, two = await _logged(a), await _logged(b)
        watch = two.subscribe("PersonFall", maxsize=100)
        await b.flush()
        for i in range(3):
            await one.publish("PersonFall", {"i": i})
        assert [(await watch.get(timeout=5)).seq for _ in range(3)] == [1, 2, 3]

        await asyncio.to_thread(restartable_nats.restart)
        await _reconnected(a, b)
        event = await one.publish("PersonFall", {"i": 3})
        assert event.seq == 4  # numbered on from the stream the server kept
        assert (await watch.get(timeout=5)).seq == 4  # republished to a re-sent subscription
        assert [e.id for e in await two.log.page(0, 10)] == [1, 2, 3, 4]
    finally:
        await a.close()
        await b.close()


async def test_a_logged_publish_while_disconnected_raises_and_is_logged_on_reconnection(
    restartable_nats: NatsServer,
):
    bus = await _connect(restartable_nats, _prefix())
    try:
        logged = await _logged(bus, EventLogConfig(ack_timeout=0.5))
        poses = logged.subscribe("robot.pose")
        await bus.flush()
        await asyncio.to_thread(restartable_nats.stop)
        await _disconnected(bus)
        with pytest.raises(RequestTimeout, match=r"did not acknowledge 'PersonFall' within 0\.5 s"):
            await logged.publish("PersonFall", {"during": "outage"})
        await logged.publish("robot.pose", {"x": 1.0})  # liveness: buffered by nats-py, no error

        await asyncio.to_thread(restartable_nats.start)
        await _reconnected(bus)
        assert (await poses.get(timeout=5)).payload == {"x": 1.0}
        assert [e.payload for e in await logged.log.page(0, 10)] == [{"during": "outage"}]
    finally:
        await bus.close()


async def test_a_durable_subscription_gets_what_it_missed_across_a_restart_once(
    restartable_nats: NatsServer,
):
    prefix = _prefix()
    publisher = await _connect(restartable_nats, prefix)
    worker = await _connect(restartable_nats, prefix)
    try:
        sub = await worker.subscribe_durable("job.*", durable="worker")
        for i in range(3):
            await publisher.publish("job.new", {"i": i})
        assert [(await sub.get(timeout=5)).payload["i"] for _ in range(3)] == [0, 1, 2]
        await worker.close()  # the worker is away
        for i in range(3, 6):
            await publisher.publish("job.new", {"i": i})
        await publisher.flush()

        await asyncio.to_thread(restartable_nats.restart)
        await _reconnected(publisher)
        for i in range(6, 8):
            await publisher.publish("job.new", {"i": i})
        await publisher.flush()

        worker = await _connect(restartable_nats, prefix)
        again = await worker.subscribe_durable("job.*", durable="worker")
        got = [(await again.get(timeout=5)).payload["i"] for _ in range(5)]
        assert got == [3, 4, 5, 6, 7]  # what JetStream kept for it, in order
        with pytest.raises(TimeoutError):
            await again.get(timeout=1.5)  # and nothing twice
    finally:
        await publisher.close()
        await worker.close()


async def test_a_connected_durable_subscription_survives_a_restart(restartable_nats: NatsServer):
    prefix = _prefix()
    publisher = await _connect(restartable_nats, prefix)
    worker = await _connect(restartable_nats, prefix)
    try:
        sub = await worker.subscribe_durable("job.*", durable="steady")
        await publisher.publish("job.new", {"i": 0})
        assert (await sub.get(timeout=5)).payload["i"] == 0
        await asyncio.to_thread(restartable_nats.restart)
        await _reconnected(publisher, worker)
        for i in range(1, 4):
            await publisher.publish("job.new", {"i": i})
        assert [(await sub.get(timeout=10)).payload["i"] for _ in range(3)] == [1, 2, 3]
        with pytest.raises(TimeoutError):
            await sub.get(timeout=1.5)
    finally:
        await publisher.close()
        await worker.close()
