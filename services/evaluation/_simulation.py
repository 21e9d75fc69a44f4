"""Running one validated transaction on a fresh twin, as fast as possible."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Mapping
from typing import Any

from txrobot.services.trigger._template import EVENT_PREFIX
from txrobot.shared.catalogue import EMERGENCY_STOP, INTERNAL_TASKS
from txrobot.shared.failures import FailureCode
from txrobot.shared.models import Task, Transaction
from txrobot.shared.robot import TaskContext, TaskFailed
from txrobot.shared.verdict import Failure, TraceEntry
from txrobot.twin import Apartment, SimConfig, SimLoomo, SimulatedUser, SimWorld, failure_code

from ._assignment import Robot

__all__ = ["Outcome", "simulate"]

Outcome = tuple[list[Failure], list[TraceEntry], float]
"""Failures, trace, simulated duration."""


async def simulate(
    tx: Transaction,
    assignment: list[str | None],
    robots: Mapping[str, Robot],
    locations: Mapping[str, Mapping[str, float]],
    *,
    sim: SimConfig,
    apartment: Apartment,
    max_sim_s: float,
    trigger: int | None = None,
) -> Outcome:
    """Run every task list on its robot at once; the first failure aborts the rest (as a transaction)."""
    world = SimWorld({robot.id: robot.pose for robot in robots.values()}, apartment=apartment, config=sim)
    nodes = {
        robot: SimLoomo(robot, world, locations=lambda: locations, user=SimulatedUser(cooperative=True))
        for robot in robots
    }
    failures: list[Failure] = []
    trace: list[TraceEntry] = []
    async with world:
        runs = [
            asyncio.create_task(
                _run_list(world, nodes.get(robot or ""), index, task_list.tasks, trigger, failures, trace)
            )
            for index, (robot, task_list) in enumerate(zip(assignment, tx.task_lists, strict=True))
        ]
        finished = await world.wait_until(lambda: failures or all(r.done() for r in runs), timeout=max_sim_s)
        for run in runs:
            run.cancel()
        for run in runs:
            with contextlib.suppress(asyncio.CancelledError):
                await run
        if not finished:
            failures.append(
                Failure(
                    code=FailureCode.TIMEOUT,
                    message=f"the plan did not finish within {max_sim_s:.0f} simulated seconds",
                    trigger=trigger,
                )
            )
        duration = world.now()
    trace.sort(key=lambda entry: (entry.start_s, entry.task_list, entry.task))
    return failures, trace, duration


async def _run_list(
    world: SimWorld,
    node: SimLoomo | None,
    index: int,
    tasks: list[Task],
    trigger: int | None,
    failures: list[Failure],
    trace: list[TraceEntry],
) -> None:
    context = TaskContext(run_id=f"eval-{index}", leases=[], publish=_ignore, progress=_ignore)
    for position, task in enumerate(tasks):
        start = world.now()
        entry: dict[str, Any] = {}
        try:
            entry = await _run_task(world, node, task, context)
        except TaskFailed as exc:
            failures.append(
                Failure(
                    code=failure_code(exc),
                    message=f"{task.kind}: {exc}",
                    task_list=index,
                    task=position,
                    trigger=trigger,
                )
            )
            entry = {"ok": False}
        trace.append(
            TraceEntry(
                kind=task.kind,
                robot=node.robot_id if node is not None else None,
                task_list=index,
                task=position,
                trigger=trigger,
                start_s=start,
                end_s=world.now(),
                **{"ok": True, **entry},
            )
        )
        if not trace[-1].ok:
            return


async def _run_task(
    world: SimWorld, node: SimLoomo | None, task: Task, context: TaskContext
) -> dict[str, Any]:
    """The task on the twin; what the trace shows about it."""
    if _from_event(task.parameters):
        # Only the event knows these values; the rest of the plan is still checked.
        return {"note": "parameters come from the triggering event; not simulated"}
    if task.kind in INTERNAL_TASKS:
        await world.sleep(float(task.parameters.get("seconds", 0.0)))
        return {}
    if task.kind == EMERGENCY_STOP or node is None:
        return {}
    output = await node.execute(task, context)
    if "path" in output:
        return {"path_length_cm": output["distance_cm"], "path": [tuple(p) for p in output["path"]]}
    return {}


def _from_event(value: Any) -> bool:
    if isinstance(value, str):
        return value.startswith(EVENT_PREFIX)
    if isinstance(value, Mapping):
        return any(_from_event(item) for item in value.values())
    if isinstance(value, list):
        return any(_from_event(item) for item in value)
    return False


async def _ignore(*_: object) -> None:
    pass
