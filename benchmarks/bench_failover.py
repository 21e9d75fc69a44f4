"""Fail-over time of the leader lease: the leader's last renewal → the standby leading and granting.

Run from the repository root::

    .venv/bin/python benchmarks/bench_failover.py              # full run (about 2 minutes)
    .venv/bin/python benchmarks/bench_failover.py --quick      # smoke run (seconds)
    .venv/bin/python benchmarks/bench_failover.py --no-postgres --periods 0.5 1

Each round: contender A acquires the lease and renews it (every period / 3); contender B campaigns
(polls every period / 10). After one period A stops, right after a renewal, in one of two ways:

* **hang**: no more renewals, its connection stays open (a stuck process, a cut-off host);
* **crash**: no more renewals and its connection closes (a killed process).

Measured from the moment A *sent* its last successful renewal to (1) B's ``acquire()`` returning
(B leads) and (2) B's resource service granting its first lease under the new term (B schedules:
``restore(term=...)``, a robot registers, ``acquire``). The lease period is the yardstick of the same
run (ratio column; the goal is under 2 periods). Backends: the NATS KV lease on a nats-server started
here (or ``--nats-url``), and the PostgreSQL advisory lock on the embedded PostgreSQL 18 (or
``TXROBOT_TEST_DATABASE_URL``). The bus publish→deliver latency, NATS against in-process, is
``benchmarks/bench_bus.py --only-nats``. This script never asserts a timing.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import time
import uuid
from collections.abc import Awaitable, Callable

from _stats import TIMES, load_line, machine_line, median, print_table
from bench_bus import nats_server

from txrobot.services.leadership import LeaderLease, make_leader_lease
from txrobot.services.resource import ResourceService
from txrobot.shared.bus import InProcessBus
from txrobot.twin import FakeLoomo

Factory = Callable[[str, str, float], Awaitable[LeaderLease]]


async def one_round(make: Factory, period: float, mode: str) -> tuple[float, float]:
    """(leading, granting) seconds after A's last renewal, for one fail-over."""
    name = f"b{uuid.uuid4().hex[:12]}"
    a, b = await make(name, "a", period), await make(name, "b", period)
    try:
        await a.acquire(timeout=5)
        standby = asyncio.create_task(b.acquire(timeout=10 * period + 5))
        last_sent = time.perf_counter()
        deadline = last_sent + period
        while True:  # A renews on its schedule for about a period
            await asyncio.sleep(period / 3)
            sent = time.perf_counter()
            await a.renew()
            last_sent = sent
            if sent >= deadline:
                break
        if mode == "crash":
            await _drop_connection(a)
        term = await standby
        leading = time.perf_counter() - last_sent
        service = ResourceService(InProcessBus(), leader=b)
        await service.restore(term=term)
        await service.register_robot("loomo-1", FakeLoomo("loomo-1").resources())
        await service.acquire("tx-1", ["loomo-1-base"], priority=5)
        granting = time.perf_counter() - last_sent
        return leading, granting
    finally:
        await a.close()
        await b.close()


async def _drop_connection(lease: LeaderLease) -> None:
    """A killed process: its connection goes, without a release."""
    connection = getattr(lease, "_nc", None) or getattr(lease, "_conn", None)
    with contextlib.suppress(Exception):
        await connection.close()


def factory(url: str) -> Factory:
    """Contenders on the backend ``url`` names (``nats://`` or ``postgresql://``)."""

    async def make(name: str, holder: str, period: float) -> LeaderLease:
        return await make_leader_lease(url, name, holder, period=period)

    return make


async def run(args: argparse.Namespace) -> None:
    print(f"bench_failover: {machine_line()}")
    print(load_line("start"))
    backends: list[tuple[str, Factory]] = []
    with contextlib.ExitStack() as stack:
        url = stack.enter_context(nats_server(args.nats_url))
        backends.append(("nats kv", factory(url)))
        if not args.no_postgres:
            from _postgres import embedded_postgres

            backends.append(("postgres lock", factory(stack.enter_context(embedded_postgres()))))
        rows = []
        started = time.perf_counter()
        for label, make in backends:
            for period in args.periods:
                for mode in ("hang", "crash"):
                    leading, granting = [], []
                    for _ in range(args.rounds):
                        lead, grant = await one_round(make, period, mode)
                        leading.append(lead)
                        granting.append(grant)
                    rows.append(_row(label, period, mode, leading, granting))
        print_table(
            [
                "backend",
                "period s",
                "leader",
                "rounds",
                "leading p50 s",
                "leading max s",
                "granting p50 s",
                f"p50/period {TIMES}",
                f"max/period {TIMES}",
                "< 2 periods",
            ],
            rows,
            title="Fail-over: the leader's last renewal → the standby leading / granting its first lease",
            formats=[None, ".2f", None, "d", ".3f", ".3f", ".3f", ".2f", ".2f", None],
        )
        print(f"({time.perf_counter() - started:.1f} s)")
    print(load_line("end"))


def _row(label: str, period: float, mode: str, leading: list[float], granting: list[float]) -> list:
    worst = max(leading)
    return [
        label,
        period,
        mode,
        len(leading),
        median(leading),
        worst,
        median(granting),
        median(leading) / period,
        worst / period,
        "yes" if max(granting) < 2 * period else "no",
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7, help="fail-overs per row (default 7)")
    parser.add_argument("--periods", type=float, nargs="+", default=[0.5, 1.0, 2.0], help="lease periods (s)")
    parser.add_argument("--nats-url", help="a running NATS server with JetStream (default: start one)")
    parser.add_argument("--no-postgres", action="store_true", help="only the NATS KV lease")
    parser.add_argument("--quick", action="store_true", help="smoke run: 2 rounds, period 0.3 s")
    args = parser.parse_args()
    if args.quick:
        args.rounds, args.periods = 2, [0.3]
    asyncio.run(run(args))


if __name__ == "__main__":
    main()
