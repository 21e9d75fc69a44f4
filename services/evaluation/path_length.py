"""The ``distance`` weight on the twin's map: path length from the robot to its drive target."""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence
from typing import Any

from txrobot.services.transaction import AttributeWeight
from txrobot.shared.loomo import LOOMO_DRIVE
from txrobot.shared.robot import TaskFailed
from txrobot.shared.world import WorldView
from txrobot.twin import TwinMap, drive_target, twin_map

__all__ = ["UNREACHABLE_CM", "PathLengthDistance"]

UNREACHABLE_CM = 1e7
"""The weight of a robot that cannot reach the target: any robot that can is preferred."""


class PathLengthDistance(AttributeWeight):
    """Centimetres along the planned path (around walls and furniture) to the list's first drive target.

    With it, "drive to the kitchen" goes to the robot with the shorter way,
    not the one closer through a wall (thesis 4.2.1, figure 4.4). A list
    without a drive, or a robot without a known pose, weighs 0; a target the
    robot cannot reach weighs :data:`UNREACHABLE_CM`.
    """

    name = "distance"

    def __init__(self, world: WorldView, twin: TwinMap | None = None, *, cache_size: int = 1024) -> None:
        self._world = world
        self._map = twin or twin_map()
        self._cache: OrderedDict[tuple, float] = OrderedDict()
        self._cache_size = cache_size

    def weight(self, argument: str, tasks: Sequence[Any], robot: str) -> float:
        drive = next((task for task in tasks if task.kind == LOOMO_DRIVE), None)
        pose = self._world.poses.get(robot)
        if drive is None or pose is None:
            return 0.0
        start = (pose.x_cm, pose.y_cm)
        try:
            goal = drive_target(drive.parameters, (*start, pose.theta_deg), lambda: self._world.locations)
        except TaskFailed:
            return UNREACHABLE_CM
        return self.path_length(start, goal)

    def path_length(self, start: tuple[float, float], goal: tuple[float, float]) -> float:
        """Planned path length in centimetres, or :data:`UNREACHABLE_CM`."""
        grid = self._map.grid
        key = (grid.cell(*start), grid.cell(*goal))
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        try:
            length = self._map.planner.plan(start, goal).length_cm
        except TaskFailed:
            length = UNREACHABLE_CM
        self._cache[key] = length
        if len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return length
