"""``txrobot up``: gateway, services and simulated Loomos in one process."""

from __future__ import annotations

import argparse
import asyncio
import contextlib

from txrobot._demo import describe
from txrobot.examples import figure_3_6_triggers, patrol_transaction
from txrobot.services.gateway import Gateway, GatewayConfig
from txrobot.shared.robot.thrift_link import ThriftLink
from txrobot.system import ControlPlane
from txrobot.twin import FakeLoomo

__all__ = ["START_POSITIONS", "run_up"]

#: Where the simulated Loomos start (map centimetres).
START_POSITIONS = ((250.0, 250.0), (750.0, 750.0), (500.0, 500.0))


async def run_up(args: argparse.Namespace) -> int:
    """Run until cancelled (Ctrl-C) or ``args.duration`` has passed."""
    config = GatewayConfig(
        host=args.host, port=args.port, robot_host=args.robot_host, robot_port=args.robot_port
    )
    async with ControlPlane() as plane, Gateway(plane, config) as gateway:
        events = plane.bus.subscribe(args.events, maxsize=10_000) if args.events else None
        links = await _start_robots(plane, gateway, args)
        if args.figure_3_6:
            for trigger in figure_3_6_triggers():
                await plane.triggers.register(trigger)
            await plane.transactions.register(patrol_transaction())
        _banner(gateway, [link.robot for link in links])
        printer = asyncio.create_task(_print(events)) if events else None
        try:
            await _wait(args.duration)
        except asyncio.CancelledError:
            print("txrobot up: shutting down", flush=True)
        finally:
            if printer is not None:
                printer.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await printer
            for link in links:
                await link.stop()
    print("txrobot up: stopped cleanly", flush=True)
    return 0


async def _start_robots(plane: ControlPlane, gateway: Gateway, args: argparse.Namespace) -> list[ThriftLink]:
    links = []
    for index in range(args.robots):
        x, y = START_POSITIONS[index % len(START_POSITIONS)]
        node = FakeLoomo(
            f"loomo-{index + 1}",
            x_cm=x,
            y_cm=y,
            locations=lambda: plane.world.locations,
            time_scale=args.time_scale,
        )
        link = ThriftLink(node, "127.0.0.1", gateway.bridge.port)
        await link.start()
        links.append(link)
    return links


def _banner(gateway: Gateway, robots: list[str]) -> None:
    where = " (all interfaces)" if gateway.config.host in ("0.0.0.0", "::") else ""
    print(f"txrobot up: API at {gateway.url}{where} (docs at {gateway.url}/docs)", flush=True)
    print(f"txrobot up: robot nodes connect over Thrift to {gateway.config.robot_host}:{gateway.bridge.port}")
    if gateway.token_generated:
        print(f"txrobot up: generated API token (shown once): {gateway.token}")
    else:
        print(f"txrobot up: API token from TXROBOT_TOKEN or {gateway.config.state_dir / 'token'}")
    print(f"txrobot up: simulated robots: {', '.join(robots) or 'none'}; Ctrl-C stops everything", flush=True)


async def _wait(duration: float | None) -> None:
    if duration is None:
        await asyncio.Event().wait()
    await asyncio.sleep(duration)


async def _print(events) -> None:
    async for event in events:
        line = describe(event) or f"{event.type:<24} {event.payload}"
        print(f"{event.timestamp:10.3f}  {line}", flush=True)
