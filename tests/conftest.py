"""Shared fixtures: a fast control plane and simulated Loomos on the real clock."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any

import pytest

from txrobot.services.gateway import Gateway, GatewayConfig
from txrobot.services.resource import ResourceConfig
from txrobot.services.transaction import TransactionConfig
from txrobot.shared.robot import InProcessLink
from txrobot.shared.robot.thrift_link import ThriftLink
from txrobot.system import ControlPlane, ControlPlaneConfig
from txrobot.twin import FakeLoomo

#: Simulated task time factor: a 7 m drive takes 70 ms.
TIME_SCALE = 0.01


def fast_config() -> ControlPlaneConfig:
    """Short timeouts so tests finish quickly."""
    return ControlPlaneConfig(
        resource=ResourceConfig(heartbeat_timeout=0.4, check_interval=0.05),
        transaction=TransactionConfig(tick_interval=0.05),
        heartbeat_interval=0.05,
    )


@pytest.fixture
async def plane() -> AsyncIterator[ControlPlane]:
    async with ControlPlane(config=fast_config()) as control_plane:
        yield control_plane


AddLoomo = Callable[..., Awaitable[InProcessLink]]


@pytest.fixture
def add_loomo(plane: ControlPlane) -> AddLoomo:
    """``await add_loomo("loomo-1", x_cm=..., y_cm=...)`` connects a FakeLoomo."""

    async def add(robot_id: str, **kwargs: Any) -> InProcessLink:
        kwargs.setdefault("time_scale", TIME_SCALE)
        return await plane.add_robot(FakeLoomo(robot_id, locations=lambda: plane.world.locations, **kwargs))

    return add


TOKEN = "test-token"
AddThriftLoomo = Callable[..., Awaitable[ThriftLink]]


@pytest.fixture
async def gateway(plane: ControlPlane, tmp_path) -> AsyncIterator[Gateway]:
    """The real gateway (uvicorn) and the Thrift robot port on free loopback ports, token ``TOKEN``."""
    config = GatewayConfig(port=0, robot_port=0, token=TOKEN, state_dir=tmp_path)
    await plane.serve_robots(config.robot_host, config.robot_port)
    async with Gateway(plane, config) as server:
        yield server


@pytest.fixture
async def thrift_loomo(
    plane: ControlPlane, gateway: Gateway
) -> AsyncIterator[Callable[..., Awaitable[ThriftLink]]]:
    """``await thrift_loomo("loomo-1", ...)`` connects a FakeLoomo node over Thrift."""
    links: list[ThriftLink] = []

    async def add(robot_id: str, **kwargs: Any) -> ThriftLink:
        kwargs.setdefault("time_scale", TIME_SCALE)
        node = FakeLoomo(robot_id, locations=lambda: plane.world.locations, **kwargs)
        secret = plane.credentials.issue(robot_id)
        link = ThriftLink(node, "127.0.0.1", plane.bridge.port, heartbeat_interval=0.05, secret=secret)
        await link.start()
        links.append(link)
        return link

    yield add
    for link in links:
        await link.stop()


async def eventually(predicate: Callable[[], Any], timeout: float = 3.0, interval: float = 0.01) -> Any:
    """Poll ``predicate`` (sync or async) until it is truthy; fail after ``timeout``."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while True:
        value = predicate()
        if asyncio.iscoroutine(value):
            value = await value
        if value:
            return value
        if loop.time() > deadline:
            raise AssertionError(f"condition not met within {timeout} s")
        await asyncio.sleep(interval)


@pytest.fixture(scope="session")
def local_backend():
    """The embedded model (SmolLM2-135M), loaded once per test session."""
    from txrobot.llm.backends import LocalBackend, LocalModelConfig

    backend = LocalBackend(LocalModelConfig(max_batch=8))
    backend.generate  # noqa: B018 - the attribute exists before loading
    try:
        backend._ensure_loaded()
    except Exception as exc:  # pragma: no cover - only without scripts/fetch-model.sh
        pytest.fail(f"the embedded model did not load: {exc}")
    return backend
