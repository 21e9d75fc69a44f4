"""The client commands of ``txrobot``: ``status``, ``submit``, ``events``, ``estop``.

They talk to a running gateway through :class:`txrobot.client.TxRobotClient`.
Common options: ``--url`` (env ``TXROBOT_URL``, default ``http://127.0.0.1:8765``)
and ``--token`` (env ``TXROBOT_TOKEN``, else the file ``$TXROBOT_STATE_DIR/token``,
the state folder defaulting to ``.state``, where ``txrobot up`` keeps a
generated token).

Exit status: 0 done; 1 the server refused the request or could not be
reached (one line on stderr, never a traceback); 2 bad usage or input (an
unreadable file, invalid JSON).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import sys
from collections.abc import Callable, Coroutine
from pathlib import Path
from typing import Any

from txrobot._signals import until_signal

__all__ = ["COMMANDS", "DEFAULT_URL", "add_client_commands", "resolve_token", "run_client_command"]

COMMANDS = ("status", "submit", "events", "estop")
DEFAULT_URL = "http://127.0.0.1:8765"
EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


class _UsageError(Exception):
    """Bad input: exit 2."""


def add_client_commands(commands: argparse._SubParsersAction) -> None:
    """Add the client subcommands to the ``txrobot`` parser."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--url", default=None, help=f"gateway URL (env TXROBOT_URL, default {DEFAULT_URL})")
    common.add_argument(
        "--token",
        default=None,
        help="API token (env TXROBOT_TOKEN, else the file $TXROBOT_STATE_DIR/token; state dir .state)",
    )
    common.add_argument(
        "--timeout", type=_positive_float, default=10.0, help="seconds to wait for an answer (default 10)"
    )
    commands.add_parser(
        "status", parents=[common], help="show the gateway's health, robots and transaction counts"
    )
    submit = commands.add_parser(
        "submit",
        parents=[common],
        help="register transactions and triggers from a JSON file",
        description="Register what FILE holds: a transaction, a trigger (an object with 'event_type'), "
        "or a JSON list of them. Prints each registered id.",
    )
    submit.add_argument("file", help="JSON file ('-' reads standard input)")
    events = commands.add_parser(
        "events", parents=[common], help="print events as they happen (Ctrl-C stops)"
    )
    events.add_argument(
        "topics",
        nargs="*",
        default=["**"],
        help="topic patterns ('*' one segment, '**' any rest; default **)",
    )
    events.add_argument("--count", type=_positive_int, default=None, help="stop after N events")
    events.add_argument("--json", action="store_true", help="print each event as one JSON object")
    events.add_argument(
        "--after",
        type=_event_id,
        default=None,
        metavar="ID",
        help="first replay the logged events after event ID (the id column; printed at exit)",
    )
    events.add_argument(
        "--reconnect-for",
        type=float,
        default=300.0,
        metavar="SECONDS",
        help="reopen a dropped connection for up to SECONDS, resuming after the last event (0: never)",
    )
    commands.add_parser("estop", parents=[common], help="emergency stop: stop every robot's base now")


def run_client_command(args: argparse.Namespace) -> int:
    """Run one client command; returns the exit status."""
    try:
        url = _resolve_url(args.url)
    except _UsageError as exc:
        return _fail(args.command, str(exc), EXIT_USAGE)
    token = resolve_token(args.token)
    handler = _HANDLERS[args.command]
    # Tailing events ends with Ctrl-C by design; anything else was interrupted.
    interrupted = EXIT_OK if args.command == "events" else EXIT_INTERRUPTED
    return asyncio.run(until_signal(_run(handler, args, url, token), interrupted=interrupted))


def resolve_token(explicit: str | None = None) -> str | None:
    """``explicit``, else ``$TXROBOT_TOKEN``, else the token file of the state folder, else None."""
    if explicit:
        return explicit
    if os.environ.get("TXROBOT_TOKEN"):
        return os.environ["TXROBOT_TOKEN"]
    path = Path(os.environ.get("TXROBOT_STATE_DIR") or ".state") / "token"
    try:
        return path.read_text(encoding="utf-8").strip() or None
    except (OSError, UnicodeDecodeError):
        return None


def _resolve_url(explicit: str | None) -> str:
    url = explicit or os.environ.get("TXROBOT_URL") or DEFAULT_URL
    if not url.startswith(("http://", "https://")):
        raise _UsageError(f"--url must start with http:// or https://, got {url!r}")
    return url


Handler = Callable[[Any, argparse.Namespace], Coroutine[Any, Any, int]]


async def _run(handler: Handler, args: argparse.Namespace, url: str, token: str | None) -> int:
    from txrobot.client import ApiError, AuthError, TxRobotClient

    try:
        async with TxRobotClient(url, token, timeout=args.timeout) as client:
            return await handler(client, args)
    except (_UsageError, ValueError) as exc:
        return _fail(args.command, str(exc), EXIT_USAGE)
    except AuthError as exc:
        hint = (
            ""
            if token
            else "; no token: pass --token, set TXROBOT_TOKEN or put it in $TXROBOT_STATE_DIR/token"
        )
        return _fail(args.command, f"{exc.message}{hint}")
    except ApiError as exc:
        return _fail(args.command, str(exc) if exc.status is not None else exc.message)
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_OK


def _fail(command: str, message: str, status: int = EXIT_FAILED) -> int:
    print(f"txrobot {command}: {' '.join(message.split())}", file=sys.stderr, flush=True)
    return status


def _silence_stdout() -> None:
    # The reader of our output went away (e.g. `| head`): don't complain at exit.
    with contextlib.suppress(OSError, ValueError):
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


def _out(line: str) -> None:
    print(line, flush=True)


# -- status ---------------------------------------------------------------------


async def _status(client, args: argparse.Namespace) -> int:
    from txrobot.client import TransactionState

    health = await client.health()
    robots, *per_state = await asyncio.gather(
        client.robots(), *(client.transactions(state, limit=10_000) for state in TransactionState)
    )
    _out(
        f"gateway       {client.base_url}  {health.status}  "
        f"(txrobot {health.version}, robot nodes on port {health.robot_port})"
    )
    _out(f"robots        {len(robots)}")
    for robot in robots:
        leased = sum(1 for r in robot.resources if r.holders)
        online = "online" if robot.online else "OFFLINE"
        _out(
            f"  {robot.id:<16} {online:<8} {_pose(robot.pose):<34} resources {len(robot.resources)}"
            f" ({leased} leased)"
        )
    counts = "  ".join(
        f"{state.value} {len(found)}" for state, found in zip(TransactionState, per_state, strict=True)
    )
    _out(f"transactions  {counts}")
    return EXIT_OK


def _pose(pose) -> str:
    if pose is None:
        return "pose unknown"
    return f"pose x={pose.x_cm:.1f} y={pose.y_cm:.1f} cm {pose.theta_deg:.1f} deg"


# -- submit ---------------------------------------------------------------------


def _load_items(path: str) -> list[dict[str, Any]]:
    name = "standard input" if path == "-" else path
    try:
        text = sys.stdin.read() if path == "-" else Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise _UsageError(f"cannot read {name}: no such file") from None
    except IsADirectoryError:
        raise _UsageError(f"cannot read {name}: it is a directory") from None
    except OSError as exc:
        raise _UsageError(f"cannot read {name}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise _UsageError(f"cannot read {name}: not UTF-8 text") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise _UsageError(
            f"{name} is not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}"
        ) from None
    items = data if isinstance(data, list) else [data]
    if not items:
        raise _UsageError(f"{name} holds an empty list: nothing to submit")
    for index, item in enumerate(items, 1):
        if not isinstance(item, dict):
            where = f"item {index} of {name}" if isinstance(data, list) else name
            raise _UsageError(
                f"{where} is a JSON {_json_kind(item)}, not an object (a transaction or a trigger)"
            )
    return items


def _json_kind(value: Any) -> str:
    return {list: "list", str: "string", bool: "boolean", type(None): "null"}.get(type(value), "number")


async def _submit(client, args: argparse.Namespace) -> int:
    from txrobot.client import ApiError

    items = _load_items(args.file)
    registered: list[str] = []
    for index, item in enumerate(items, 1):
        kind = "trigger" if "event_type" in item else "transaction"
        try:
            if kind == "trigger":
                trigger = await client.submit_trigger(item)
                _out(f"trigger      {trigger.id:<12} on {trigger.event_type}" + _label(trigger.label))
                registered.append(trigger.id)
            else:
                tx = await client.submit_transaction(item)
                _out(f"transaction  {tx.id:<12} {tx.state.value}" + _label(tx.label))
                registered.append(tx.id)
        except ApiError as exc:
            if exc.status is None:
                raise
            where = f"item {index} ({kind})" if len(items) > 1 else kind
            done = f"; registered before it: {', '.join(registered)}" if registered else ""
            exc.message = f"{where} refused: {exc.message}{done}"
            raise
    return EXIT_OK


def _label(label: str) -> str:
    return f"  {label!r}" if label else ""


# -- events ---------------------------------------------------------------------


async def _events(client, args: argparse.Namespace) -> int:
    seen = 0
    stream = client.events(
        args.topics,
        after=args.after,
        reconnect=args.reconnect_for if args.reconnect_for > 0 else None,
        on_notice=_notice,
    )
    try:
        async with stream:
            _notice(f"listening to {', '.join(stream.topics)} at {client.base_url} (Ctrl-C stops)")
            async for event in stream:
                _out(_event_line(event, as_json=args.json))
                seen += 1
                if args.count is not None and seen >= args.count:
                    break
    finally:
        if seen and stream.last_id:  # where to pick up again, also after Ctrl-C or a lost connection
            _notice(f"last event id {stream.last_id} (resume with --after {stream.last_id})")
    return EXIT_OK


def _notice(line: str) -> None:
    """A line about the stream itself (not an event): on standard error, so stdout stays events only."""
    print(f"txrobot events: {line}", file=sys.stderr, flush=True)


def _event_line(event, *, as_json: bool) -> str:
    if as_json:
        return json.dumps(event.model_dump(mode="json"), separators=(",", ":"), default=str)
    return (
        f"{event.timestamp:12.3f} {event.seq:>7} {event.type:<24} {event.source or '-':<12} {_summary(event)}"
    )


def _summary(event) -> str:
    """The payload in short: a transaction or trigger by its id and state, anything else as JSON."""
    payload = dict(event.payload)
    tx, trigger = payload.get("transaction"), payload.get("trigger")
    if isinstance(tx, dict) and "id" in tx:
        payload.pop("transaction")
        text = f"{tx['id']} {tx.get('state', '?')} p={tx.get('priority', '?')}{_label(tx.get('label', ''))}"
        if tx.get("leased"):
            text += f" leased={','.join(tx['leased'])}"
        if tx.get("reason"):
            text += f" reason={tx['reason']!r}"
    elif isinstance(trigger, dict) and "id" in trigger:
        payload.pop("trigger")
        text = f"{trigger['id']} on {trigger.get('event_type', '?')}{_label(trigger.get('label', ''))}"
    else:
        return json.dumps(payload, separators=(",", ":"), default=str)
    rest = json.dumps(payload, separators=(",", ":"), default=str) if payload else ""
    return f"{text} {rest}".rstrip()


# -- estop ----------------------------------------------------------------------


async def _estop(client, args: argparse.Namespace) -> int:
    tx = await client.estop()
    stopping = ", ".join(tx.leased) or "no online robot base"
    _out(f"emergency stop {tx.id} {tx.state.value} (priority {tx.priority}): stopping {stopping}")
    return EXIT_OK


_HANDLERS: dict[str, Handler] = {"status": _status, "submit": _submit, "events": _events, "estop": _estop}


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return value


def _event_id(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an event id: {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"an event id is 0 or more, got {value}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be 1 or more, got {value}")
    return value
