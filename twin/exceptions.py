"""Why a task fails on the twin: robot-node errors that carry a :class:`FailureCode`.

Hierarchy (the bases are :mod:`txrobot.shared.robot.exceptions`)::

    TaskFailed
    ├── TaskRefused
    │   ├── InvalidTaskParameter   a parameter of the wrong type or out of range
    │   ├── UnknownLocation        a NamedLocation the map does not have
    │   ├── OutsideMap             a target beyond the map's bounds
    │   └── TargetInObstacle       a target inside (or too close to) a wall or furniture
    ├── Unreachable                no path from the robot to a free target
    ├── Collision                  the robot touched the map or another robot
    ├── TaskTimeout                the task did not complete in time
    ├── SimulationStopped          the world is not running (a task sent after shutdown)
    └── BadUserResponse            the simulated user answered wrongly, or not at all
"""

from __future__ import annotations

from typing import ClassVar

from txrobot.shared.failures import FailureCode
from txrobot.shared.robot import TaskFailed, TaskRefused

__all__ = [
    "BadUserResponse",
    "Collision",
    "FailureCode",
    "InvalidTaskParameter",
    "OutsideMap",
    "SimulationStopped",
    "TargetInObstacle",
    "TaskTimeout",
    "TwinFailure",
    "Unreachable",
    "UnknownLocation",
    "failure_code",
]


class TwinFailure:
    """Mixin: the failure's code."""

    code: ClassVar[FailureCode]


class InvalidTaskParameter(TwinFailure, TaskRefused):
    """A parameter of the wrong type or outside its range."""

    code = FailureCode.INVALID_PARAMETER


class UnknownLocation(TwinFailure, TaskRefused):
    """A named location the map does not know."""

    code = FailureCode.UNKNOWN_LOCATION


class OutsideMap(TwinFailure, TaskRefused):
    """A target beyond the map's bounds."""

    code = FailureCode.OUTSIDE_MAP


class TargetInObstacle(TwinFailure, TaskRefused):
    """A target inside a wall or furniture, or closer to one than the robot's radius."""

    code = FailureCode.COLLISION


class Unreachable(TwinFailure, TaskFailed):
    """No path leads from the robot to the (free) target."""

    code = FailureCode.UNREACHABLE


class Collision(TwinFailure, TaskFailed):
    """The robot touched a wall, furniture or another robot."""

    code = FailureCode.COLLISION


class TaskTimeout(TwinFailure, TaskFailed):
    """The task did not complete within its time limit."""

    code = FailureCode.TIMEOUT


class SimulationStopped(TwinFailure, TaskFailed):
    """The simulation is not running, so the task cannot."""

    code = FailureCode.NODE_ERROR


class BadUserResponse(TwinFailure, TaskFailed):
    """The simulated user gave the wrong answer, or none."""

    code = FailureCode.BAD_USER_RESPONSE


def failure_code(exc: BaseException) -> FailureCode:
    """The code of a twin failure; other refusals are bad parameters, anything else a node error."""
    if isinstance(exc, TwinFailure):
        return exc.code
    if isinstance(exc, TaskRefused):
        return FailureCode.INVALID_PARAMETER
    return FailureCode.NODE_ERROR
