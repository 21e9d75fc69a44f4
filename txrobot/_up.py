"""``txrobot up``: the control plane and simulated Loomos in one process."""

from __future__ import annotations

import argparse
import asyncio
import contextlib

from txrobot._demo import describe
from txrobot.examples import figure_3_6_triggers, patrol_transaction
from txrobot.system import ControlPlane
from txrobot.twin import FakeLoomo

__all__ = ["run_up"]

_START_POSITIONS = ((250.0, 250.0), (750.0, 750.0), (500.0, 500.0))


async def run_up(args: argparse.Namespace) -> int:
    """Run until cancelled (Ctrl-C) or ``args.duration`` has passed."""
    async with ControlPlane() as plane:
        events = plane.bus.subscribe(args.events, maxsize=10_000)
        for index in range(args.robots):
            x, y = _START_POSITIONS[index % len(_START_POSITIONS)]
            node = FakeLoomo(
                f"loomo-{index + 1}",
                x_cm=x,
                y_cm=y,
                locations=lambda: plane.world.locations,
                time_scale=args.time_scale,
            )
            await plane.add_robot(node)
        if args.figure_3_6:
            for trigger in figure_3_6_triggers():
                await plane.triggers.register(trigger)
            await plane.transactions.register(patrol_transaction())
        robots = ", ".join(link.robot for link in plane.links)
        print(f"txrobot up: control plane running with {robots}; Ctrl-C stops it", flush=True)
        printer = asyncio.create_task(_print(events))
        try:
            await _wait(args.duration)
        except asyncio.CancelledError:
            print("txrobot up: shutting down", flush=True)
        finally:
            printer.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await printer
    print("txrobot up: stopped cleanly", flush=True)
    return 0


async def _wait(duration: float | None) -> None:
    if duration is None:
        await asyncio.Event().wait()
    await asyncio.sleep(duration)


async def _print(events) -> None:
    async for event in events:
        line = describe(event) or f"{event.type:<24} {event.payload}"
        print(f"{event.timestamp:10.3f}  {line}", flush=True)
