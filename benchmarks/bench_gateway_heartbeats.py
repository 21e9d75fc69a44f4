"""Robot-heartbeat capacity of the gateway over Thrift, against a bare thriftpy2 server, over loopback.

Run from the repository root::

    .venv/bin/python benchmarks/bench_gateway_heartbeats.py            # full run (about 2.5 minutes)
    .venv/bin/python benchmarks/bench_gateway_heartbeats.py --quick    # smoke run (about 25 s)
    .venv/bin/python benchmarks/bench_gateway_heartbeats.py --beat-budget 0 --cost-rounds 7   # cost only

The txrobot gateway and the bare baseline run in fresh spawned processes
(see ``_gateway.py``); this process is only the load generator.

R robots, each registered over Thrift with the five Loomo resources and its
secret (``--register-concurrency`` calls at a time; the txrobot server
authenticates them, as ``txrobot up`` does by default, from a secrets file
this script writes and names in ``TXROBOT_ROBOT_SECRETS``; the gateway pings
each robot's own RobotNode server), beat at H Hz, each over its own TCP
connection (the one it registered, and so authenticated, on) with at most
one call in flight, like ``ThriftLink`` (``_fleet.py``: pre-encoded
``heartbeat(robot)`` calls of the binary protocol, buffered transport).
The offered load R*H rises step by step (``--beat-steps``, then
``--bisect`` bisection steps at the failing R) until a step fails. A step
passes while the p99 lag stays within 10 % of the heartbeat timeout
(3 s -> 300 ms), at least 99 % of the offered beats are
processed and no call fails. Lag = (time the server processed the beat) -
(time it was due on the robot's schedule) - (client stall: how late this
process itself sent it, beyond waiting for the previous answer), so it
covers the server and the robot's wait for a slow answer but not the load
generator's own delays; "send→proc" is processed - sent. Each step is
``--beat-warmup`` s unmeasured then ``--beat-seconds`` s measured, cut into
1-s windows; lag percentiles are medians over windows.

Server CPU is the server process's ``time.process_time()`` (every thread; 100 %
= one core), asked over the pipe before and after each step. With
``--profile`` (the default) the txrobot server runs under cProfile (CPU-time
clock) for one more heartbeat step at the first failing R x H, and the hot
spots are printed. The machine is shared and noisy (the load average is
printed): read ratios, not absolute numbers. All traffic is on 127.0.0.1
with bounded counts and durations. This script never asserts a timing.

Then the cost per beat, which a loaded machine disturbs less than the ramp's
capacity: ``--cost-rounds`` rounds at one fixed ``--cost-step`` R x H, the two
servers alternating in each round; each server's step is preceded by an
unmeasured warm step (its robots went offline while the other server beat,
and the first beats bring them back online), and its server CPU per
processed beat (µs) is recorded. Medians over the rounds and their ratio
(bare / txrobot: the capacity ratio this cost alone predicts) are printed.
The bare server is thriftpy2's own processor (``ThriftServer(...,
text_calls=False)``); the txrobot server answers one-string calls such as
``heartbeat`` on the project's short path (``shared/_thrift.py``), so the cost
rounds add a third server, ``bare-short``: the bare handler on that short
path, the like-for-like baseline of the handler's and the process's own cost.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import tempfile
from pathlib import Path

import _gateway
from _fleet import Fleet, StepResult, beat_step, write_secrets
from _gateway import ServerProcess
from _hotspots import HotSpots, print_hot_spots
from _stats import TIMES, Cell, nanmedian, percentile, print_table

Registration = tuple[str, int, int, float]
"""(server, robots before, robots after, seconds the registration took)."""


def parse_steps(text: str) -> list[tuple[int, float]]:
    steps = []
    for item in text.split(","):
        robots, _, hz = item.strip().partition("x")
        steps.append((int(robots), float(hz)))
    return steps


class _Ramp:
    """The steps run on one server's fleet, and the beating time they took."""

    def __init__(self, args: argparse.Namespace, server: ServerProcess, registrations: list[Registration]):
        self.args = args
        self.server = server
        self.registrations = registrations
        self.rng = random.Random(args.seed)
        self.fleet = Fleet(server, args.register_concurrency)
        self.results: list[StepResult] = []
        self.spent = 0.0
        self.step_s = args.beat_warmup + args.beat_seconds

    def has_time(self) -> bool:
        return self.spent + self.step_s <= self.args.beat_budget

    async def step(self, robots: int, hz: float, label: str) -> StepResult:
        """Grow the fleet to ``robots`` if needed, beat at ``hz``, print a progress line."""
        args, server = self.args, self.server
        before = len(self.fleet.robots)
        grown = await self.fleet.grow(robots)
        if robots > before:
            self.registrations.append((server.kind, before, robots, grown))
        result = await beat_step(self.fleet, robots, hz, args.beat_warmup, args.beat_seconds, self.rng)
        self.spent += self.step_s
        self.results.append(result)
        print(
            f"  {server.kind}: {label}{robots} robots x {hz:.3g} Hz "
            f"(registered new ones in {grown:.1f} s) -> "
            f"{result.achieved:,.0f}/s, lag p99 {result.lag_p99:.1f} ms, "
            f"{'pass' if result.passed else 'FAIL'}",
            flush=True,
        )
        return result

    async def profile(self, target: StepResult) -> tuple[str, HotSpots]:
        """One more step at ``target``'s R x H under the server's cProfile."""
        args = self.args
        self.server.profile(True)
        await beat_step(self.fleet, target.robots, target.hz, args.beat_warmup, args.beat_seconds, self.rng)
        return (
            f"Hot spots: txrobot server during one more heartbeat step at {target.robots} robots x "
            f"{target.hz:.3g} Hz ({args.beat_warmup + args.beat_seconds:g} s)",
            self.server.profile(False),
        )


async def _climb(args: argparse.Namespace, ramp: _Ramp) -> tuple[StepResult | None, StepResult | None]:
    """Run ``--beat-steps`` until one fails, then bisect; (last passed, last failed)."""
    passed: StepResult | None = None
    failed: StepResult | None = None
    for robots, hz in args.beat_steps:
        if not ramp.has_time() or robots > args.max_robots:
            break
        result = await ramp.step(robots, hz, "")
        if not result.passed:
            failed = result
            break
        passed = result
    for _ in range(args.bisect):
        if failed is None or passed is None or not ramp.has_time():
            break
        rate = (passed.offered + failed.offered) / 2
        result = await ramp.step(failed.robots, rate / failed.robots, "bisect: ")
        if result.passed:
            passed = result
        else:
            failed = result
    return passed, failed


async def beat_ramp(
    args: argparse.Namespace,
    server: ServerProcess,
    registrations: list[Registration],
    hot_spots: list[tuple[str, HotSpots]],
) -> list[StepResult]:
    """Raise R x H until a step fails, then bisect the offered rate at the failing robot count.

    With ``--profile``, the txrobot server is profiled during one more step at the first failing
    (or else the last) R x H.
    """
    ramp = _Ramp(args, server, registrations)
    try:
        passed, failed = await _climb(args, ramp)
        target = failed or passed
        if args.profile and server.kind == "txrobot" and target is not None:
            hot_spots.append(await ramp.profile(target))
    finally:
        await ramp.fleet.close()
    return ramp.results


def _step_rows(ramps: dict[str, list[StepResult]]) -> list[list[Cell]]:
    rows: list[list[Cell]] = []
    for name in ("txrobot", "bare"):
        for r in sorted(ramps[name], key=lambda r: r.offered):
            rows.append(
                [
                    name,
                    r.robots,
                    r.hz,
                    r.offered,
                    r.achieved,
                    100 * r.achieved / r.offered,
                    r.window_median(r.lag, 50),
                    r.lag_p99,
                    r.worst_p99,
                    r.window_median(r.send_lag, 99),
                    percentile(r.stall, 99),
                    r.server_cpu,
                    r.client_cpu,
                    r.failed,
                    "pass" if r.passed else "FAIL",
                ]
            )
    return rows


def _print_steps(args: argparse.Namespace, tx: ServerProcess, rows: list[list[Cell]]) -> None:
    limit = 100 * tx.heartbeat_timeout
    print_table(
        [
            "server",
            "robots",
            "Hz",
            "offered/s",
            "processed/s",
            "% of offer",
            "lag p50 ms",
            "lag p99 ms",
            "worst 1-s p99",
            "send→proc p99",
            "client stall p99",
            "srv CPU %",
            "cli CPU %",
            "failed",
            "verdict",
        ],
        rows,
        title=f"Heartbeats: R robots x H Hz over Thrift, {args.beat_warmup:g} s warm-up + "
        f"{args.beat_seconds:g} s measured per step; lag = processed - due - client stall, "
        "median of the 1-s windows' percentiles; "
        f"pass = lag p99 <= {limit:.0f} ms (10 % of the {tx.heartbeat_timeout:g} s timeout), >= 99 % "
        "processed, no failed call",
        formats=[
            None,
            ",",
            ".3g",
            ",.0f",
            ",.0f",
            ".1f",
            ".2f",
            ".2f",
            ".2f",
            ".2f",
            ".2f",
            ".0f",
            ".0f",
            ",",
            None,
        ],
    )


def _summary(ramps: dict[str, list[StepResult]]) -> tuple[list[list[Cell]], dict[str, StepResult | None]]:
    """Per server: the best passing and the first failing step; and the best passing ones."""
    summary: list[list[Cell]] = []
    best: dict[str, StepResult | None] = {}
    for name in ("txrobot", "bare"):
        results = ramps[name]
        ok = best[name] = max((r for r in results if r.passed), key=lambda r: r.offered, default=None)
        bad = min((r for r in results if not r.passed), key=lambda r: r.offered, default=None)
        summary.append(
            [
                name,
                f"{ok.robots} x {ok.hz:.3g} Hz" if ok else "-",
                ok.achieved if ok else math.nan,
                ok.server_cpu if ok else math.nan,
                f"{bad.robots} x {bad.hz:.3g} Hz" if bad else "none failed",
                bad.achieved if bad else math.nan,
                bad.lag_p99 if bad else math.nan,
                bad.server_cpu if bad else math.nan,
            ]
        )
    return summary, best


def _print_registrations(args: argparse.Namespace, registrations: list[Registration]) -> None:
    print_table(
        ["server", "robots before", "robots after", "seconds", "ms/robot"],
        [[k, a, b, sec, 1e3 * sec / (b - a)] for k, a, b, sec in sorted(registrations)],
        title=f"Registration over Thrift between steps ({args.register_concurrency} concurrent "
        "registerRobot calls, 5 Loomo resources each)",
        formats=[None, ",", ",", ".1f", ".1f"],
    )


def _print_capacity(summary: list[list[Cell]], best: dict[str, StepResult | None]) -> None:
    tx_best, bare_best = best["txrobot"], best["bare"]
    ratio = tx_best.achieved / bare_best.achieved if tx_best and bare_best else math.nan
    print_table(
        [
            "server",
            "sustained R x H",
            "beats/s",
            "srv CPU %",
            "first failing R x H",
            "beats/s",
            "lag p99 ms",
            "srv CPU %",
        ],
        summary,
        title=f"Heartbeat capacity: txrobot/bare sustained beats/s = {ratio:.2f}{TIMES} "
        "('none failed': the ramp or its budget ended first, so the sustained figure is a lower bound)",
        formats=[None, None, ",.0f", ".0f", None, ",.0f", ".1f", ".0f"],
    )


async def cost_rounds(args: argparse.Namespace, tx: ServerProcess, bare: ServerProcess) -> None:
    """Server CPU µs per beat at ``--cost-step``, servers alternating, medians over ``--cost-rounds``.

    A third server, ``bare-short`` (the bare handler on the project's short path for one-string
    calls), runs in the same rounds: against it the ratio is the handler's and the process's cost
    alone, with the same transport on both sides.
    """
    robots, hz = args.cost_step
    rng = random.Random(args.seed)
    short = ServerProcess("bare-short")
    servers = (bare, short, tx)
    fleets = {server.kind: Fleet(server, args.register_concurrency) for server in servers}
    costs: dict[str, list[float]] = {kind: [] for kind in fleets}
    rows: list[list[Cell]] = []
    try:
        for fleet in fleets.values():
            await fleet.grow(robots)
        for round_ in range(args.cost_rounds):
            for kind, fleet in fleets.items():
                await beat_step(fleet, robots, hz, args.cost_warmup, 0.5, rng)  # back online, unmeasured
                result = await beat_step(fleet, robots, hz, 0.5, args.beat_seconds, rng)
                cost = 1e4 * result.server_cpu / result.achieved if result.achieved else math.nan
                costs[kind].append(cost)
                rows.append([round_ + 1, kind, result.achieved, result.server_cpu, cost, result.lag_p99])
    finally:
        for fleet in fleets.values():
            await fleet.close()
        short.stop()
    m = {kind: nanmedian(values) for kind, values in costs.items()}
    title = (
        f"Cost per beat at {robots} robots x {hz:.3g} Hz ({args.cost_rounds} rounds, servers alternating; "
        f"{args.beat_seconds:g} s measured after a {args.cost_warmup:g} s warm step): median server CPU "
        f"per beat txrobot {m['txrobot']:.1f} µs, bare thriftpy2 {m['bare']:.1f} µs, bare on the short "
        f"path {m['bare-short']:.1f} µs; bare/txrobot = {m['bare'] / m['txrobot']:.2f}{TIMES}, "
        f"bare-short/txrobot = {m['bare-short'] / m['txrobot']:.2f}{TIMES}"
    )
    print_table(
        ["round", "server", "beats/s", "srv CPU %", "CPU µs/beat", "lag p99 ms"],
        rows,
        title=title,
        formats=[None, None, ",.0f", ".0f", ".1f", ".1f"],
    )


async def bench_beats(args: argparse.Namespace, tx: ServerProcess, bare: ServerProcess) -> None:
    # The bare server goes first: once its ramp ends, the gateway would take the idle robots offline
    # after the timeout (a burst of events) while the other server is being measured.
    registrations: list[Registration] = []
    hot_spots: list[tuple[str, HotSpots]] = []
    ramps = {"bare": await beat_ramp(args, bare, registrations, hot_spots)}
    ramps["txrobot"] = await beat_ramp(args, tx, registrations, hot_spots)
    _print_steps(args, tx, _step_rows(ramps))
    summary, best = _summary(ramps)
    _print_registrations(args, registrations)
    _print_capacity(summary, best)
    for title, rows in hot_spots:
        print_hot_spots(rows, title)
    if args.cost_rounds:
        await cost_rounds(args, tx, bare)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = _gateway.make_parser(__doc__, "smoke run: 20 and 100 robots, short steps")
    parser.add_argument(
        "--beat-steps",
        default="100x2,250x2,500x2,1000x2,1500x2,2000x2,2000x4,2000x6,2000x8,2000x12,2000x16",
        help="heartbeat ramp as ROBOTSxHZ, comma-separated, in rising order",
    )
    parser.add_argument("--beat-seconds", type=float, default=4.0, help="measured seconds per heartbeat step")
    parser.add_argument(
        "--beat-warmup", type=float, default=1.5, help="unmeasured seconds per heartbeat step"
    )
    parser.add_argument("--bisect", type=int, default=2, help="bisection steps after the first failing step")
    parser.add_argument("--beat-budget", type=float, default=60.0, help="most seconds of beating per server")
    parser.add_argument("--max-robots", type=int, default=2_000, help="most simulated robots")
    parser.add_argument("--seed", type=int, default=1, help="seed of the heartbeat phases")
    parser.add_argument(
        "--register-concurrency", type=int, default=32, help="concurrent registerRobot calls while growing"
    )
    parser.add_argument(
        "--cost-step", default="1000x4", help="ROBOTSxHZ of the cost-per-beat rounds (after the ramps)"
    )
    parser.add_argument("--cost-rounds", type=int, default=5, help="cost-per-beat rounds (0: none)")
    parser.add_argument(
        "--cost-warmup", type=float, default=2.0, help="seconds of the unmeasured step before each cost step"
    )
    _gateway.add_no_profile(parser)
    args = parser.parse_args(argv)
    if args.quick:
        args.beat_steps = "20x2,100x4"
        args.beat_seconds = min(args.beat_seconds, 1.0)
        args.beat_warmup = min(args.beat_warmup, 0.5)
        args.bisect = 0
        args.beat_budget = min(args.beat_budget, 10.0)
        args.cost_step = "100x4"
        args.cost_rounds = min(args.cost_rounds, 2)
        args.cost_warmup = min(args.cost_warmup, 1.0)
    args.beat_steps = parse_steps(args.beat_steps)
    (args.cost_step,) = parse_steps(args.cost_step)
    args.max_robots = max(args.max_robots, args.cost_step[0])
    return args


if __name__ == "__main__":
    arguments = parse_args()
    secrets_dir = tempfile.TemporaryDirectory()
    secrets_file = Path(secrets_dir.name) / "robot-secrets.json"
    write_secrets(secrets_file, arguments.max_robots)
    os.environ["TXROBOT_ROBOT_SECRETS"] = str(secrets_file)  # read by the spawned txrobot server
    _gateway.run(
        "bench_gateway_heartbeats: robot-heartbeat capacity of the gateway over Thrift, loopback",
        f"beat steps={len(arguments.beat_steps)} (max {arguments.max_robots} robots, "
        f"{arguments.beat_budget:g} s of beating per server)",
        "beats",
        bench_beats,
        arguments,
    )
