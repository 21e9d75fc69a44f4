"""What every simulated Loomo node shares: its resources, the task dispatch, its pose and its voice.

:class:`~txrobot.twin.FakeLoomo` (timings only) and
:class:`~txrobot.twin.SimLoomo` (the MuJoCo twin) derive from
:class:`LoomoNode`; they differ in how the robot moves, waits and hears the
user, which they provide through the hooks below.
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Mapping
from typing import Any, ClassVar

from txrobot.shared.clock import Clock, MonotonicClock
from txrobot.shared.loomo import LOOMO_BAD_USER_RESPONSE, LOOMO_RESOURCES, LOOMO_TASKS
from txrobot.shared.models import Resource, RobotPose, Sharing, Task
from txrobot.shared.robot import RobotNode, TaskContext, TaskFailed, TaskRefused

from ._params import Locations, check_head, drive_target, expected_answer, number, spoken_text

__all__ = ["LoomoNode"]


class LoomoNode(RobotNode):
    """A simulated Loomo with the five resources of thesis 3.2.2 and its task kinds.

    A task of kind ``K`` runs the method ``_do_K``; subclasses implement the
    base's motion (``_do_LoomoDrive``, ``_do_LoomoRotate``) and the head's,
    and the hooks below.
    """

    KINDS: ClassVar[dict[str, tuple[str, Sharing]]] = LOOMO_RESOURCES
    """Resource id suffix -> (kind, sharing), :data:`~txrobot.shared.loomo.LOOMO_RESOURCES`."""

    def __init__(
        self, robot_id: str, *, locations: Locations | None = None, clock: Clock | None = None
    ) -> None:
        super().__init__(robot_id)
        self._locations = locations or dict
        self._clock = clock or MonotonicClock()
        self.said: list[str] = []
        self.log: list[tuple[str, dict[str, Any]]] = []
        self.stopped = 0

    # -- hooks -----------------------------------------------------------------

    @abstractmethod
    def _where(self) -> tuple[float, float, float]:
        """The robot's pose now: x_cm, y_cm, theta_deg."""

    @abstractmethod
    async def _sleep(self, seconds: float) -> None:
        """Let ``seconds`` of the robot's time pass."""

    @abstractmethod
    async def _user_answer(self, expected: str, timeout: float) -> str | None:
        """Wait for the user's answer on the display; ``None`` if none came within ``timeout``."""

    @abstractmethod
    def _response_timeout(self, params: Mapping[str, Any]) -> float:
        """Seconds a ``LoomoWaitForUserResponse`` waits for the answer."""

    @property
    @abstractmethod
    def _seconds_per_word(self) -> float:
        """Speaking time per word."""

    @property
    @abstractmethod
    def _head_range(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """The head's pitch and yaw ranges in degrees."""

    def _wrong_answer(self, answer: str | None, expected: str) -> TaskFailed:
        """The failure of a user-response wait that did not get ``expected``."""
        return TaskFailed(f"user answered {answer!r}, expected {expected!r}")

    # -- RobotNode -------------------------------------------------------------

    def resources(self) -> list[Resource]:
        return [
            Resource(id=f"{self.robot_id}-{suffix}", robot=self.robot_id, kind=kind, sharing=sharing)
            for suffix, (kind, sharing) in self.KINDS.items()
        ]

    def pose(self) -> RobotPose:
        x, y, theta = self._where()
        return RobotPose(robot=self.robot_id, x_cm=x, y_cm=y, theta_deg=theta, timestamp=self._clock.now())

    async def stop_motion(self) -> None:
        self.stopped += 1

    async def execute(self, task: Task, context: TaskContext) -> Mapping[str, Any]:
        handler = getattr(self, f"_do_{task.kind}", None) if task.kind in LOOMO_TASKS else None
        if handler is None:
            raise TaskRefused(f"{self.robot_id} cannot run {task.kind!r}", kind=task.kind)
        self.log.append((task.kind, dict(task.parameters)))
        return await handler(task.parameters, context)

    # -- tasks ------------------------------------------------------------------

    def _drive_goal(self, params: Mapping[str, Any]) -> tuple[float, float]:
        """The ``LoomoDrive`` target in map centimetres."""
        return drive_target(params, self._where(), self._locations)

    def _head_angles(self, params: Mapping[str, Any]) -> tuple[float, float]:
        """The ``LoomoRotateHead`` pitch and yaw, checked against the head's range."""
        pitch, yaw = number(params, "pitch"), number(params, "yaw")
        check_head(pitch, yaw, *self._head_range)
        return pitch, yaw

    async def _do_LoomoTalk(self, params: Mapping[str, Any], context: TaskContext) -> Mapping[str, Any]:
        text = spoken_text(params, "LoomoTalk")
        await self._sleep(len(text.split()) * self._seconds_per_word)
        self.said.append(text)
        return {"said": text}

    _do_LoomoCallForHelp = _do_LoomoTalk

    async def _do_LoomoWaitForUserResponse(
        self, params: Mapping[str, Any], context: TaskContext
    ) -> Mapping[str, Any]:
        expected = expected_answer(params)
        answer = await self._user_answer(expected, self._response_timeout(params))
        if answer != expected:
            await context.publish(LOOMO_BAD_USER_RESPONSE, {"expected": expected, "response": answer})
            raise self._wrong_answer(answer, expected)
        return {"response": answer}
