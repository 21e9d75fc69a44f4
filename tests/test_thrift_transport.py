"""The asyncio Thrift helpers (``txrobot.shared._thrift``) over loopback."""

from __future__ import annotations

import asyncio
import random

import pytest

from txrobot.idl import txrobot_thrift as _t
from txrobot.shared._thrift import CONNECTION_ERRORS, ThriftClient, ThriftServer


class _Node:
    """A RobotNode that answers at once."""

    async def ping(self) -> str:
        return "node"

    async def startTask(self, run_id, task, leases):
        return _t.StartReply(accepted=True, reason="")

    async def cancelTask(self, run_id) -> None:
        return None

    async def leaseChanged(self, lease) -> None:
        return None


@pytest.fixture
async def node_client():
    server = ThriftServer(_t.RobotNode, _Node(), "127.0.0.1", 0)
    port = await server.start()
    client = ThriftClient(_t.RobotNode, "127.0.0.1", port, timeout=5.0)
    yield client
    client.close()
    await server.stop()


async def _call_forever(client: ThriftClient) -> None:
    while True:
        try:
            await client.call("ping")
        except CONNECTION_ERRORS:
            continue


async def test_a_cancelled_call_always_ends_its_task(node_client):
    """Regression: `txrobot up` hung at shutdown (CI, stop 10).

    thriftpy2 wraps every socket read in ``asyncio.wait_for``, which on Python
    3.11 drops a cancellation that arrives as the read completes; the cancelled
    pose publisher then slept on and ``txrobot up`` waited for it forever. One
    cancel in about ten was lost before the client stopped using those timeouts.
    """
    rng = random.Random(7)
    lost = 0
    for _ in range(200):
        caller = asyncio.create_task(_call_forever(node_client))
        await asyncio.sleep(rng.uniform(0, 0.003))
        caller.cancel()
        done, _ = await asyncio.wait([caller], timeout=2)
        if not done:
            lost += 1
            caller.cancel()
            await asyncio.wait([caller], timeout=2)
    assert lost == 0


async def test_a_call_to_a_silent_server_times_out():
    async def silent(reader, writer):
        await reader.read()  # never answers

    server = await asyncio.start_server(silent, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    client = ThriftClient(_t.RobotNode, "127.0.0.1", port, timeout=0.2)
    try:
        with pytest.raises(TimeoutError):
            await client.call("ping")
    finally:
        client.close()
        server.close()


async def test_a_call_to_a_closed_port_raises_a_connection_error(node_client):
    probe = await asyncio.start_server(lambda r, w: None, "127.0.0.1", 0)
    port = probe.sockets[0].getsockname()[1]
    probe.close()
    await probe.wait_closed()
    client = ThriftClient(_t.RobotNode, "127.0.0.1", port, timeout=1.0)
    with pytest.raises(CONNECTION_ERRORS):
        await client.call("ping")
    assert await node_client.call("ping") == "node"
