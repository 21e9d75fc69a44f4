"""How the transaction service has a robot run a task.

:class:`TaskDispatcher` is the seam between the scheduler and the robots:
:class:`~txrobot.services.transaction.BusTaskDispatcher` sends commands over
the bus (robot nodes in this process, or the gateway's Thrift bridge for
remote ones). Cancelling the coroutine of :meth:`TaskDispatcher.run` cancels
the task on the robot.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

from txrobot.shared.models import Lease, Task, TaskResult

__all__ = ["TaskDispatcher"]


class TaskDispatcher(ABC):
    """Runs one task on one robot and returns its result."""

    async def start(self) -> None:  # noqa: B027 - optional hook
        """Prepare (e.g. subscribe to results)."""

    async def stop(self) -> None:  # noqa: B027 - optional hook
        """Release what :meth:`start` took (idempotent)."""

    async def robot_lost(self, robot: str) -> None:  # noqa: B027 - optional hook
        """``robot`` went offline: its runs end now instead of awaiting a reply.

        The robot may still hear commands (only its heartbeats stopped): tell it to cancel them.
        """

    def runs_of(self, robot: str) -> list[str]:
        """The runs sent to ``robot`` whose results are still awaited (a gateway a robot reconnects
        to accepts these results from it); dispatchers that do not track them have none."""
        return []

    @abstractmethod
    async def run(self, robot: str, task: Task, leases: Sequence[Lease], run_id: str) -> TaskResult:
        """Run ``task`` on ``robot`` under ``leases``; cancelling cancels it on the robot."""
