"""A weight: the straight-line distance from the robot to its task list's drive target."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from txrobot.shared.loomo import LOOMO_DRIVE
from txrobot.shared.world import WorldView

from .base import AttributeWeight

__all__ = ["StraightLineDistance"]


class StraightLineDistance(AttributeWeight):
    """Centimetres from the robot's last pose to the first drive target of the list.

    The ``distance`` weight of a control plane without the twin (the twin's
    :class:`~txrobot.services.evaluation.PathLengthDistance` knows walls): with
    it, "drive to the kitchen" goes to the closer robot. A list without a
    drive, or a robot without a known pose, weighs 0 (no preference).
    """

    name = "distance"

    def __init__(self, world: WorldView) -> None:
        self._world = world

    def weight(self, argument: str, tasks: Sequence[Any], robot: str) -> float:
        drive = next((task for task in tasks if task.kind == LOOMO_DRIVE), None)
        start = self._world.position(robot)
        if drive is None or start is None:
            return 0.0
        params = drive.parameters
        if params.get("frame") == "local":
            return math.hypot(_number(params.get("x_cm")), _number(params.get("y_cm")))
        if "location" in params:
            target = self._world.location(str(params["location"]))
        else:
            target = (_number(params.get("x_cm")), _number(params.get("y_cm")))
        if target is None:
            return 0.0
        return math.hypot(target[0] - start[0], target[1] - start[1])


def _number(value: Any) -> float:
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else 0.0
