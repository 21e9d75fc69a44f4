"""``txrobot up``: gateway, services and simulated Loomos in one process.

The Loomos are :class:`~txrobot.twin.SimLoomo` nodes in one MuJoCo
:class:`~txrobot.twin.SimWorld` that stands in for reality, paced at a
real-time factor of ``1 / --time-scale``; ``TXROBOT_ROBOTS=fake`` starts the
timing-only :class:`~txrobot.twin.FakeLoomo` doubles instead.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import ssl
import sys
from pathlib import Path

from txrobot._demo import describe
from txrobot._llm_setup import backend_of, chat_prompt, llm_config, warm_up
from txrobot.examples import figure_3_6_triggers, patrol_transaction
from txrobot.services.gateway import Gateway, GatewayConfig
from txrobot.services.robots import RobotCredentials
from txrobot.services.robots.config import RobotPortConfig
from txrobot.shared.bus import Bus, BusError, make_bus
from txrobot.shared.robot.thrift_link import ThriftLink
from txrobot.shared.store import Store, StoreError, make_store, store_url
from txrobot.system import ControlPlane
from txrobot.twin import FakeLoomo, SimConfig, SimLoomo, SimWorld

__all__ = ["START_POSITIONS", "run_up"]

#: Where the simulated Loomos start (map centimetres): free points of the apartment, apart.
START_POSITIONS = (
    (250.0, 250.0),
    (750.0, 750.0),
    (500.0, 500.0),
    (750.0, 250.0),
    (250.0, 750.0),
    (150.0, 150.0),
    (850.0, 150.0),
    (500.0, 850.0),
)
#: Seconds between pose reports of the simulated Loomos while they move.
POSE_INTERVAL = 0.5


async def run_up(args: argparse.Namespace) -> int:
    """Run until cancelled (Ctrl-C) or ``args.duration`` has passed."""
    config = GatewayConfig(
        host=args.host, port=args.port, robot_host=args.robot_host, robot_port=args.robot_port
    )
    tls_cert, tls_key = getattr(args, "tls_cert", None), getattr(args, "tls_key", None)
    if tls_cert or tls_key:
        config.tls_certfile = Path(tls_cert) if tls_cert else None
        config.tls_keyfile = Path(tls_key) if tls_key else None
    backend = backend_of(args)
    settings = llm_config(getattr(args, "fewshot", None), prompt=chat_prompt(args) if backend else "default")
    robot_port = RobotPortConfig()
    credentials = RobotCredentials.from_environment(config.state_dir)
    store = open_store(config.state_dir)
    plane = ControlPlane(credentials=credentials, store=store, bus=await open_bus())
    if backend is not None:
        plane.add_llm(backend, settings)  # before start, which restores the requests and chats
    try:
        await plane.start()
    except StoreError as exc:
        await plane.stop()
        raise SystemExit(f"txrobot up: the store at {store.location}: {exc}") from exc
    try:
        bridge = await plane.serve_robots(
            config.robot_host,
            config.robot_port,
            tls=robot_port.server_tls(),
            authenticate=robot_port.authenticate,
        )
        async with Gateway(plane, config) as gateway:
            await _serve(plane, gateway, bridge.port, args)
    finally:
        await plane.stop()
    print("txrobot up: stopped cleanly", flush=True)
    return 0


def open_store(state_dir: Path) -> Store:
    """The store ``TXROBOT_DATABASE_URL`` names, else the SQLite file in the state directory.

    ``TXROBOT_SQLITE_SYNC`` (``full``, the default, or ``normal``) is SQLite's fsync level.
    """
    url = store_url(os.environ.get("TXROBOT_DATABASE_URL") or None, state_dir)
    try:
        return make_store(url, synchronous=os.environ.get("TXROBOT_SQLITE_SYNC", "full"))
    except ValueError as exc:
        raise SystemExit(f"txrobot up: {exc}") from exc


async def open_bus() -> Bus:
    """The bus ``TXROBOT_BUS_URL`` names (``nats://``: a NATS server), else the in-process bus.

    The control plane closes it after its services stopped.
    """
    url = os.environ.get("TXROBOT_BUS_URL") or None
    try:
        return await make_bus(url)
    except (ValueError, BusError) as exc:
        raise SystemExit(f"txrobot up: TXROBOT_BUS_URL: {exc}") from exc


async def _serve(plane: ControlPlane, gateway: Gateway, robot_port: int, args: argparse.Namespace) -> None:
    """Robots, optional behaviours and the model's warm-up; returns when stopped."""
    warming = asyncio.create_task(warm_up(plane.llm)) if plane.llm is not None else None
    events = plane.bus.subscribe(args.events, maxsize=10_000) if args.events else None
    world = _world(args)
    if world is not None:
        await world.start()
    links = await _start_robots(plane, robot_port, args, world)
    poses = asyncio.create_task(_publish_poses(links)) if world is not None else None
    if args.figure_3_6 and not await plane.triggers.list():  # a restart keeps the ones it had
        for trigger in figure_3_6_triggers():
            await plane.triggers.register(trigger)
        await plane.transactions.register(patrol_transaction())
    _banner(gateway, robot_port, [link.robot for link in links])
    print(f"txrobot up: state kept in {plane.store.location} ({plane.store.kind})", flush=True)
    printer = asyncio.create_task(_print(events)) if events else None
    try:
        await _wait(args.duration)
    except asyncio.CancelledError:
        print("txrobot up: shutting down", flush=True)
    finally:
        for task in (printer, poses, warming):
            if task is not None:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task
        for link in links:
            await link.stop()
        if world is not None:
            await world.stop()


def _world(args: argparse.Namespace) -> SimWorld | None:
    """The MuJoCo world of the simulated Loomos, or ``None`` for the FakeLoomo doubles."""
    if os.environ.get("TXROBOT_ROBOTS", "sim") == "fake" or args.robots == 0:
        return None
    if args.robots > len(START_POSITIONS):
        raise SystemExit(
            f"txrobot up: at most {len(START_POSITIONS)} simulated Loomos fit the apartment "
            f"(got --robots {args.robots}); TXROBOT_ROBOTS=fake starts any number of test doubles"
        )
    robots = {f"loomo-{i + 1}": (*START_POSITIONS[i], 0.0) for i in range(args.robots)}
    factor = getattr(args, "real_time_factor", None) or 1.0 / args.time_scale
    return SimWorld(robots, config=SimConfig(real_time_factor=factor))


async def _start_robots(
    plane: ControlPlane, robot_port: int, args: argparse.Namespace, world: SimWorld | None
) -> list[ThriftLink]:
    links = []
    for index in range(args.robots):
        robot = f"loomo-{index + 1}"
        if world is not None:
            node = SimLoomo(robot, world, locations=lambda: plane.world.locations)
        else:
            x, y = START_POSITIONS[index % len(START_POSITIONS)]
            node = FakeLoomo(
                robot, x_cm=x, y_cm=y, locations=lambda: plane.world.locations, time_scale=args.time_scale
            )
        secret = plane.credentials.issue(robot, persist=False)  # this process only: never written out
        link = ThriftLink(node, "127.0.0.1", robot_port, secret=secret, tls=_loopback_tls(plane))
        await link.start()
        if isinstance(node, SimLoomo):
            node.bind(link.publish)
        links.append(link)
    return links


def _loopback_tls(plane: ControlPlane) -> ssl.SSLContext | None:
    """TLS for the in-process Loomos when the robot port speaks it: same process, loopback, so unverified."""
    if plane.bridge is None or not plane.bridge.tls:
        return None
    context = ssl.create_default_context()
    context.check_hostname = False
    context.verify_mode = ssl.CERT_NONE
    return context


async def _publish_poses(links: list[ThriftLink]) -> None:
    """Report every simulated Loomo's pose while it drives (a real robot streams its odometry)."""
    while True:
        await asyncio.sleep(POSE_INTERVAL)
        for link in links:
            with contextlib.suppress(Exception):
                await link.publish_pose()


def _banner(gateway: Gateway, robot_port: int, robots: list[str]) -> None:
    where = " (all interfaces)" if gateway.config.host in ("0.0.0.0", "::") else ""
    print(f"txrobot up: API at {gateway.url}{where} (docs at {gateway.url}/docs)", flush=True)
    print(f"txrobot up: robot nodes connect over Thrift to {gateway.config.robot_host}:{robot_port}")
    for line in login_lines(gateway, interactive=sys.stdout.isatty()):
        print(f"txrobot up: {line}")
    print(f"txrobot up: simulated robots: {', '.join(robots) or 'none'}; Ctrl-C stops everything", flush=True)


def login_lines(gateway: Gateway, *, interactive: bool) -> list[str]:
    """How to log in: the link with the admin token in its fragment (it never reaches a server log),
    on the first start (the generated token) or at a terminal; otherwise where the token is kept."""
    link = gateway.login_url()
    if link is None:
        return ["API tokens from TXROBOT_TOKENS; open the page and enter one"]
    if gateway.token_generated:
        return [f"generated API token (shown once): {gateway.token}", f"open {link} to log in (admin)"]
    if interactive:
        return [f"open {link} to log in (admin)"]
    return [f"API token from TXROBOT_TOKEN or {gateway.config.state_dir / 'token'}"]


async def _wait(duration: float | None) -> None:
    if duration is None:
        await asyncio.Event().wait()
    await asyncio.sleep(duration)


async def _print(events) -> None:
    async for event in events:
        line = describe(event) or f"{event.type:<24} {event.payload}"
        print(f"{event.timestamp:10.3f}  {line}", flush=True)
