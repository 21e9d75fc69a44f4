"""The ``txrobot`` command line."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import os
import sys
from collections.abc import Sequence

from txrobot import __version__
from txrobot._backup_cli import BACKUP_COMMANDS, add_backup_commands, run_backup_command
from txrobot._client_cli import COMMANDS as CLIENT_COMMANDS
from txrobot._client_cli import add_client_commands, run_client_command
from txrobot._eval_cli import add_eval_command, run_eval_command
from txrobot._integrate_cli import INTEGRATE_COMMANDS, add_integrate_command, run_integrate_command
from txrobot._llm_setup import add_llm_arguments
from txrobot._signals import until_signal
from txrobot._train_cli import TRAIN_COMMANDS, add_train_commands, run_train_command

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="txrobot", description="Event-driven robotics control system.")
    parser.add_argument("--version", action="version", version=f"txrobot {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log at debug level")
    commands = parser.add_subparsers(dest="command", required=True)
    up = commands.add_parser("up", help="start the gateway, the services and simulated Loomos")
    up.add_argument("--robots", type=_count, default=2, help="simulated Loomos (default 2; 0 for none)")
    up.add_argument("--time-scale", type=_positive_float, default=1.0, help="simulated task time factor")
    up.add_argument(
        "--real-time-factor",
        type=_positive_float,
        default=None,
        help="simulated seconds per wall second of the MuJoCo world (default 1 / --time-scale)",
    )
    up.add_argument("--duration", type=_positive_float, default=None, help="stop after this many seconds")
    up.add_argument("--figure-3-6", action="store_true", help="load the thesis' figure 3.6 behaviours")
    up.add_argument("--events", default="", help="print events matching this topic pattern (e.g. '**')")
    up.add_argument("--host", default=_env("TXROBOT_HOST", "127.0.0.1"), help="API bind address")
    up.add_argument("--port", type=int, default=int(_env("TXROBOT_PORT", "8765")), help="API port (0: any)")
    up.add_argument(
        "--robot-host", default=_env("TXROBOT_ROBOT_HOST", "127.0.0.1"), help="Thrift bind address"
    )
    up.add_argument(
        "--robot-port", type=int, default=int(_env("TXROBOT_ROBOT_PORT", "9090")), help="Thrift port"
    )
    up.add_argument(
        "--tls-cert",
        default=os.environ.get("TXROBOT_TLS_CERT"),
        help="serve the API over HTTPS with this PEM certificate (TXROBOT_TLS_CERT; needs --tls-key)",
    )
    up.add_argument(
        "--tls-key", default=os.environ.get("TXROBOT_TLS_KEY"), help="its PEM key (TXROBOT_TLS_KEY)"
    )
    add_llm_arguments(up)
    up.add_argument("--fewshot", default=None, help="few-shot examples for the chat (as for eval run)")
    node = commands.add_parser("node", help="run one simulated Loomo robot node (Thrift)")
    node.add_argument("--robot", default=_env("TXROBOT_ROBOT", "loomo-1"), help="robot id")
    node.add_argument(
        "--gateway",
        default=_env("TXROBOT_GATEWAY", "127.0.0.1:9090"),
        help="gateway HOST:PORT; several, comma-separated (the gateways of txrobot serve): moved on to "
        "when the connection fails",
    )
    node.add_argument(
        "--listen", default=_env("TXROBOT_LISTEN", "127.0.0.1:0"), help="command server HOST:PORT"
    )
    node.add_argument(
        "--advertise", default=os.environ.get("TXROBOT_ADVERTISE"), help="host the gateway calls back"
    )
    node.add_argument(
        "--api", default=os.environ.get("TXROBOT_API"), help="API URL to read named locations from"
    )
    node.add_argument("--x", type=float, default=0.0, help="start x (cm)")
    node.add_argument("--y", type=float, default=0.0, help="start y (cm)")
    node.add_argument("--time-scale", type=_positive_float, default=1.0, help="simulated task time factor")
    node.add_argument("--heartbeat", type=_positive_float, default=0.5, help="seconds between heartbeats")
    node.add_argument(
        "--connect-timeout", type=_positive_float, default=30.0, help="give up registering after"
    )
    node.add_argument(
        "--secret",
        default=os.environ.get("TXROBOT_ROBOT_SECRET"),
        help="the robot's secret (TXROBOT_ROBOT_SECRET)",
    )
    node.add_argument(
        "--secret-file",
        default=os.environ.get("TXROBOT_ROBOT_SECRET_FILE"),
        help="file with the secret, or a JSON {robot: secret} (TXROBOT_ROBOT_SECRET_FILE)",
    )
    node.add_argument(
        "--tls",
        action="store_true",
        default=_env("TXROBOT_ROBOT_TLS", "") not in ("", "0", "off"),
        help="connect to the gateway over TLS (TXROBOT_ROBOT_TLS=1)",
    )
    node.add_argument(
        "--tls-ca",
        default=os.environ.get("TXROBOT_ROBOT_TLS_CA"),
        help="CA (or self-signed certificate) to trust for TLS; implies --tls (TXROBOT_ROBOT_TLS_CA)",
    )
    _add_serve(commands)
    demo = commands.add_parser("demo", help="run the thesis' figure 3.6 scenario and report")
    demo.add_argument("--time-scale", type=_positive_float, default=0.02, help="simulated task time factor")
    add_client_commands(commands)
    add_eval_command(commands)
    add_train_commands(commands)
    add_integrate_command(commands)
    add_backup_commands(commands)
    return parser


#: The roles of ``txrobot serve`` (txrobot/_serve.py).
SERVE_ROLES = ("scheduler", "gateway", "evaluation", "llm")
#: Services that exist only inside the role ``scheduler`` (they lease resources synchronously).
_SCHEDULER_SERVICES = ("transaction", "resource", "trigger", "parameter", "parameters")


def _serve_role(text: str) -> str:
    if text in _SCHEDULER_SERVICES:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a role of its own: the transaction, resource, trigger and parameter "
            "services run together as the role 'scheduler' (the scheduler's tick leases resources "
            "synchronously): txrobot serve scheduler"
        )
    return text


def _add_serve(commands: argparse._SubParsersAction) -> None:
    serve = commands.add_parser(
        "serve", help="run services as separate processes (TXROBOT_BUS_URL=nats://, TXROBOT_DATABASE_URL)"
    )
    serve.add_argument(
        "roles",
        nargs="+",
        type=_serve_role,
        choices=SERVE_ROLES,
        metavar="ROLE",
        help=f"one or more of {', '.join(SERVE_ROLES)}",
    )
    serve.add_argument("--host", default=_env("TXROBOT_HOST", "127.0.0.1"), help="API bind address (gateway)")
    serve.add_argument(
        "--port", type=int, default=int(_env("TXROBOT_PORT", "8765")), help="API port (0: any)"
    )
    serve.add_argument(
        "--robot-host",
        default=_env("TXROBOT_ROBOT_HOST", "127.0.0.1"),
        help="Thrift robot port bind address (gateway)",
    )
    serve.add_argument(
        "--robot-port",
        type=int,
        default=int(_env("TXROBOT_ROBOT_PORT", "9090")),
        help="Thrift robot port (gateway; 0: any)",
    )
    serve.add_argument(
        "--no-robot-port",
        action="store_true",
        help="a gateway without the Thrift robot port (REST and events only; needs no TXROBOT_DATABASE_URL)",
    )
    serve.add_argument(
        "--lease-period", type=_positive_float, default=2.0, help="seconds of the scheduler's leader lease"
    )
    serve.add_argument(
        "--rpc-timeout",
        type=_positive_float,
        default=10.0,
        help="seconds a gateway (or an evaluation worker) waits for a service",
    )
    serve.add_argument(
        "--no-twin", action="store_true", help="straight-line distances, no twin evaluation (scheduler)"
    )
    add_llm_arguments(serve)  # the model a `llm` worker serves; `--llm none`: a scheduler without one
    serve.add_argument(
        "--fewshot", default=None, help="few-shot examples for the chat (scheduler; as for txrobot up)"
    )


def _env(name: str, default: str) -> str:
    return os.environ.get(name, default)


def _count(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {value}")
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
    if args.command in CLIENT_COMMANDS:
        return run_client_command(args)
    if args.command == "eval":
        return run_eval_command(args)
    if args.command in TRAIN_COMMANDS:
        return run_train_command(args)
    if args.command in INTEGRATE_COMMANDS:
        return run_integrate_command(args)
    if args.command in BACKUP_COMMANDS:
        return run_backup_command(args)
    if args.command == "demo":
        from txrobot._demo import run_figure_3_6

        return 0 if asyncio.run(run_figure_3_6(args.time_scale)) else 1
    if args.command == "node":
        from txrobot._node import run_node as run
    elif args.command == "serve":
        from txrobot._serve import run_serve as run
    else:
        from txrobot._up import run_up as run

    with contextlib.suppress(KeyboardInterrupt):
        return asyncio.run(until_signal(run(args), interrupted=0, message="txrobot: shutting down"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
