"""Which robot each task list would run on: the scheduler's choice, closest by path length."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from txrobot.shared.failures import FailureCode
from txrobot.shared.models import Sharing, Transaction
from txrobot.shared.verdict import Failure

from .path_length import PathLengthDistance

__all__ = ["Robot", "assign"]


@dataclass(frozen=True)
class Robot:
    """A robot as the evaluation sees it."""

    id: str
    """Robot id."""
    online: frozenset[str]
    """Kinds of its resources that are online."""
    pose: tuple[float, float, float]
    """x_cm, y_cm, theta_deg."""


def assign(
    tx: Transaction,
    robots: Mapping[str, Robot],
    distance: PathLengthDistance,
    sharing: Mapping[str, Sharing],
    *,
    trigger: int | None = None,
) -> tuple[list[str | None], list[Failure]]:
    """A robot per task list (``None`` for lists that need no robot) and the lists no robot can take."""
    taken: dict[str, set[str]] = {}
    chosen: list[str | None] = []
    failures = []
    preferred = tx.attributes.get("prefer_robot")
    for index, task_list in enumerate(tx.task_lists):
        needed = {kind for task in task_list.tasks for kind in task.resources}
        if not needed:
            chosen.append(None)
            continue
        exclusive = {kind for kind in needed if sharing.get(kind) is not Sharing.SHARED}
        candidates = [
            robot
            for robot in robots.values()
            if needed <= robot.online and not exclusive & taken.get(robot.id, set())
        ]
        if not candidates:
            chosen.append(None)
            failures.append(_unavailable(needed, robots, index, trigger))
            continue
        best = min(
            candidates, key=lambda r: (r.id != preferred, distance.weight("", task_list.tasks, r.id), r.id)
        )
        taken.setdefault(best.id, set()).update(exclusive)
        chosen.append(best.id)
    return chosen, failures


def _unavailable(needed: set[str], robots: Mapping[str, Robot], index: int, trigger: int | None) -> Failure:
    online = ", ".join(f"{r.id} ({', '.join(sorted(r.online)) or 'offline'})" for r in robots.values())
    return Failure(
        code=FailureCode.RESOURCE_UNAVAILABLE,
        message=f"no robot offers {', '.join(sorted(needed))} online; robots: {online or 'none'}",
        task_list=index,
        trigger=trigger,
    )
