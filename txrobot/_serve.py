"""``txrobot serve ROLE [ROLE ...]``: services as separate processes on NATS and PostgreSQL.

Roles:

* ``scheduler``: the transaction, resource, trigger and parameter services (they share leases
  synchronously, so they stay in one process). It campaigns for the leader lease ``scheduler`` (a
  PostgreSQL advisory lock on ``TXROBOT_DATABASE_URL``); a standby waits, and only the leader opens
  the store, schedules and serves its services on the bus (``rpc.<service>.<method>``). A leader
  that loses the lease stops and exits with status 3, so nothing it does afterwards counts (the
  resource service refuses its grants anyway: fencing by the term).
* ``gateway``: REST and the event websocket over a :class:`~txrobot.services.remote.RemotePlane`
  (the scheduler's services over the bus), the event log of the bus's JetStream stream (one
  history for every process: ``GET /events`` and ``/ws?after=ID`` on any gateway) and the Thrift
  robot port (unless ``--no-robot-port``): a robot registers with any gateway and may move to
  another; its heartbeats reach the leader over the bus, batched per round trip, and it stays
  connected across a scheduler fail-over. Any number side by side.
* ``llm``: a language model worker in the queue group ``llm`` (:mod:`txrobot._serve_llm`): the
  leading scheduler's LLM and chat services generate on however many run; any number side by side.
* ``evaluation``: a twin-evaluation worker in the queue group ``evaluation``
  (:mod:`txrobot._serve_evaluation`): each request goes to one of however many run, against the
  scheduler's world (poses from the bus, resources and locations over RPC); any number side by side.

``txrobot up`` keeps running everything in one process.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import socket
import sys
import uuid
from collections.abc import Coroutine, Mapping
from typing import Any

from txrobot._serve_llm import add_language, serve_llm
from txrobot.services.eventlog import EventLog, EventLogConfig, LoggedBus, StreamEventLog, event_log_for
from txrobot.services.gateway import Gateway, GatewayConfig
from txrobot.services.leadership import LeaderLease, make_leader_lease
from txrobot.services.remote import LEADING_TOPIC, PlaneServers, RemotePlane, RemoteRobots
from txrobot.services.robots import RobotBridge, RobotCredentials
from txrobot.services.robots.config import RobotPortConfig
from txrobot.shared.bus import Bus, BusError, make_bus
from txrobot.shared.store import Store, make_store
from txrobot.system import ControlPlane, ControlPlaneConfig, is_loopback

__all__ = ["LEASE_NAME", "LOST_LEASE", "run_serve", "urls"]

#: The leader lease the schedulers campaign for.
LEASE_NAME = "scheduler"
#: Exit status of a scheduler that lost its lease (a supervisor restarts it as a standby).
LOST_LEASE = 3


def urls(
    roles: list[str], environ: Mapping[str, str] | None = None, *, robot_port: bool = True
) -> tuple[str, str | None]:
    """The bus URL (``nats://``) and, for a scheduler or a gateway with the robot port (``robot_port``),
    the database URL (``postgresql://``).

    A missing or other URL is a :class:`SystemExit` saying what is needed: separate processes meet
    only on a network bus and keep their state only in a shared database.
    """
    environ = os.environ if environ is None else environ
    bus = (environ.get("TXROBOT_BUS_URL") or "").strip()
    if bus.partition("://")[0].lower() not in ("nats", "tls"):
        raise SystemExit(
            "txrobot serve: TXROBOT_BUS_URL must name a NATS server (nats://HOST:4222), got "
            f"{bus or 'nothing'!r}; `txrobot up` runs everything in one process without one"
        )
    database = (environ.get("TXROBOT_DATABASE_URL") or "").strip()
    needs = (
        "the scheduler needs TXROBOT_DATABASE_URL=postgresql://... (the state every scheduler shares and "
        "the leader lease)"
        if "scheduler" in roles
        else "a gateway with the robot port needs TXROBOT_DATABASE_URL=postgresql://... (where it keeps "
        "the task results robots report until the scheduler has them; --no-robot-port: none)"
        if "gateway" in roles and robot_port
        else None
    )
    if needs is None:
        return bus, None
    if database.partition("://")[0].lower() not in ("postgresql", "postgres"):
        raise SystemExit(f"txrobot serve: {needs}, got {_redacted(database) or 'nothing'!r}")
    return bus, database


def _redacted(url: str) -> str:
    scheme, sep, rest = url.partition("://")
    return f"{scheme}{sep}…@{rest.rpartition('@')[2]}" if "@" in rest else url


async def run_serve(args: argparse.Namespace) -> int:
    """Run the roles until cancelled (SIGTERM, Ctrl-C) or until one of them ends; its status."""
    roles = list(dict.fromkeys(args.roles))
    bus_url, database_url = urls(roles, robot_port=not args.no_robot_port)
    work = []
    if "scheduler" in roles:
        assert database_url is not None
        work.append(asyncio.create_task(_stops(_scheduler(args, bus_url, database_url)), name="scheduler"))
    if "gateway" in roles:
        robots = None if args.no_robot_port else database_url
        work.append(asyncio.create_task(_stops(_gateway(args, bus_url, robots)), name="gateway"))
    if "evaluation" in roles:
        work.append(asyncio.create_task(_stops(_evaluation(args, bus_url)), name="evaluation"))
    if "llm" in roles:
        work.append(asyncio.create_task(_stops(serve_llm(args, bus_url, _open_bus)), name="llm"))
    try:
        done, _ = await asyncio.wait(work, return_when=asyncio.FIRST_COMPLETED)
        return max(task.result() for task in done)
    finally:
        for task in work:
            task.cancel()
        for task in work:
            with contextlib.suppress(asyncio.CancelledError):
                await task
        print(f"txrobot serve: {' '.join(roles)} stopped", flush=True)


async def _stops(role: Coroutine[Any, Any, int]) -> int:
    """``role``'s status; a :class:`SystemExit` it raises (a bad URL, no JetStream) printed, status 1.

    Caught inside the role's own task: asyncio re-raises a SystemExit out of the event loop from
    the task that raised it, and the other roles would be torn down without their cleanup.
    """
    try:
        return await role
    except SystemExit as exc:
        print(exc, file=sys.stderr, flush=True)
        return exc.code if isinstance(exc.code, int) else 1


async def _open_bus(url: str) -> Bus:
    try:
        return await make_bus(url)
    except (ValueError, BusError) as exc:
        raise SystemExit(f"txrobot serve: TXROBOT_BUS_URL: {exc}") from exc


async def _scheduler(args: argparse.Namespace, bus_url: str, database_url: str) -> int:
    holder = f"{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
    try:
        lease = await make_leader_lease(database_url, LEASE_NAME, holder, period=args.lease_period)
    except Exception as exc:  # unreachable or refused: say so instead of a traceback
        raise SystemExit(f"txrobot serve: the leader lease on TXROBOT_DATABASE_URL: {exc!r}") from exc
    try:
        print(f"txrobot serve: scheduler {holder} standing by for the lease", flush=True)
        term = await lease.acquire()
        print(f"txrobot serve: scheduler {holder} leads (term {term})", flush=True)
        return await _lead(args, lease, bus_url, database_url)
    finally:
        await lease.close()


async def _lead(args: argparse.Namespace, lease: LeaderLease, bus_url: str, database_url: str) -> int:
    config = ControlPlaneConfig(twin=not args.no_twin)
    plane = ControlPlane(
        config=config, bus=await _open_bus(bus_url), store=make_store(database_url), leader=lease
    )
    add_language(args, plane)  # the LLM and chat services, generating on the `serve llm` workers
    keeping = asyncio.create_task(lease.keep(), name="scheduler-lease")
    try:
        await plane.start()
        async with PlaneServers(plane.bus, plane):
            # after the subscriptions, on the same connection: whoever hears it reaches them
            await plane.bus.publish(LEADING_TOPIC, {"term": lease.current_term()}, source="scheduler")
            print("txrobot serve: scheduler serving (robot nodes connect to the gateways)", flush=True)
            await keeping  # returns once the lease is lost
        print("txrobot serve: scheduler lost the lease; stopping", file=sys.stderr, flush=True)
        return LOST_LEASE
    finally:
        keeping.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await keeping
        await plane.stop()


async def _gateway(args: argparse.Namespace, bus_url: str, database_url: str | None) -> int:
    """REST, events and (with ``database_url``, where task results are kept) the Thrift robot port."""
    bus = await _open_bus(bus_url)
    logged: Bus = bus
    events: EventLog | StreamEventLog | None = None
    store = make_store(database_url) if database_url is not None else None
    bridge: RobotBridge | None = None
    try:
        logged, events = await _with_event_log(bus)
        config = GatewayConfig(host=args.host, port=args.port)
        plane = RemotePlane(logged, timeout=args.rpc_timeout, events=events)
        if store is not None:
            await store.open()
            bridge = plane.bridge = await _robot_port(args, plane, store, config)
        async with Gateway(plane, config) as gateway:
            print(f"txrobot serve: gateway API at {gateway.url}", flush=True)
            if bridge is not None:
                print(
                    f"txrobot serve: robot nodes connect over Thrift to {args.robot_host}:{bridge.port}",
                    flush=True,
                )
            if gateway.token_generated:
                print(f"txrobot serve: generated API token (shown once): {gateway.token}", flush=True)
            await asyncio.Event().wait()
    finally:
        if bridge is not None:
            await bridge.stop()
            if isinstance(bridge.resources, RemoteRobots):
                await bridge.resources.aclose()
        await logged.close()  # and the bus under it
        if events is not None:
            await events.stop()
        if store is not None:
            await store.close()
    return 0


async def _robot_port(
    args: argparse.Namespace, plane: RemotePlane, store: Store, config: GatewayConfig
) -> RobotBridge:
    """The gateway's Thrift robot port: registrations, heartbeats and reachability go to the leader's
    resource service over the bus; a robot may register with any gateway (the one it left closes its
    session); accepted task results are kept in the shared store until the scheduler has them."""
    settings = RobotPortConfig()
    if not settings.authenticate and not is_loopback(args.robot_host):
        raise SystemExit(
            "txrobot serve: robot authentication may be turned off only on loopback, "
            f"not on {args.robot_host!r}"
        )
    bridge = RobotBridge(
        plane.bus,
        RemoteRobots(plane.bus, timeout=args.rpc_timeout),
        host=args.robot_host,
        port=args.robot_port,
        catalogue=plane.catalogue,
        credentials=RobotCredentials.from_environment(config.state_dir),
        authenticate=settings.authenticate,
        tls=settings.server_tls(),
        store=store,
        runs=plane,
        name=f"gateway.{socket.gethostname()}-{os.getpid()}",
    )
    try:
        await bridge.start()
    except OSError as exc:
        await bridge.stop()
        raise SystemExit(f"txrobot serve: the robot port {args.robot_host}:{args.robot_port}: {exc}") from exc
    return bridge


async def _with_event_log(bus: Bus) -> tuple[Bus, EventLog | StreamEventLog | None]:
    """``bus`` logged into the event log of its JetStream stream (the store is unused), and the log.

    ``GET /events`` pages the one history every process publishes, a websocket resumes with
    ``after=ID`` on any gateway, and the gateway's own publishes (``POST /events``, the websocket's)
    are numbered in it too.
    """
    events = event_log_for(make_store("memory:"), bus, EventLogConfig())
    if events is None:  # not a NatsBus: live events only
        return bus, None
    try:
        await events.start()
    except BusError as exc:  # e.g. a nats-server without JetStream (-js)
        raise SystemExit(
            f"txrobot serve: the event log stream on TXROBOT_BUS_URL: {exc} (it needs JetStream: "
            "nats-server -js)"
        ) from exc
    return LoggedBus(bus, events), events


async def _evaluation(args: argparse.Namespace, bus_url: str) -> int:
    from txrobot._serve_evaluation import evaluation_worker  # loads the twin (MuJoCo): this role only

    bus = await _open_bus(bus_url)
    started = asyncio.Event()
    name = f"evaluation.{socket.gethostname()}-{os.getpid()}"
    worker = asyncio.create_task(
        evaluation_worker(bus, timeout=args.rpc_timeout, started=started, source=name)
    )
    try:
        waiting = asyncio.create_task(started.wait())
        await asyncio.wait({worker, waiting}, return_when=asyncio.FIRST_COMPLETED)
        waiting.cancel()
        if started.is_set():
            print(f"txrobot serve: evaluation worker {name} serving (queue group 'evaluation')", flush=True)
        await worker  # until cancelled; a failure to build the service ends the role with it
    finally:
        if not worker.done():
            worker.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await worker
        await bus.close()
    return 0
