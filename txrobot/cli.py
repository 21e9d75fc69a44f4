"""The ``txrobot`` command line."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import signal
import sys
from collections.abc import Sequence

from txrobot import __version__

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="txrobot", description="Event-driven robotics control system.")
    parser.add_argument("--version", action="version", version=f"txrobot {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log at debug level")
    commands = parser.add_subparsers(dest="command", required=True)
    up = commands.add_parser("up", help="start the control plane with simulated Loomos")
    up.add_argument("--robots", type=_positive_int, default=2, help="simulated Loomos (default 2)")
    up.add_argument("--time-scale", type=_positive_float, default=1.0, help="simulated task time factor")
    up.add_argument("--duration", type=_positive_float, default=None, help="stop after this many seconds")
    up.add_argument("--figure-3-6", action="store_true", help="load the thesis' figure 3.6 behaviours")
    up.add_argument("--events", default="**", help="topic pattern of the events to print (default all)")
    demo = commands.add_parser("demo", help="run the thesis' figure 3.6 scenario and report")
    demo.add_argument("--time-scale", type=_positive_float, default=0.02, help="simulated task time factor")
    return parser


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _positive_float(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {value}")
    return value


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    args = _parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s"
    )
    if args.command == "demo":
        from txrobot._demo import run_figure_3_6

        return 0 if asyncio.run(run_figure_3_6(args.time_scale)) else 1
    from txrobot._up import run_up

    with contextlib.suppress(KeyboardInterrupt):
        return asyncio.run(_until_signal(run_up(args)))
    return 0


async def _until_signal(work) -> int:
    task = asyncio.ensure_future(work)
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, task.cancel)
    try:
        return await task
    except asyncio.CancelledError:
        print("txrobot: shutting down", file=sys.stderr)
        return 0


if __name__ == "__main__":
    sys.exit(main())
