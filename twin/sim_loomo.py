"""A Loomo robot node whose every task runs on the MuJoCo :class:`~txrobot.twin.SimWorld`.

It takes the same task kinds, parameters and resource ids as
:class:`~txrobot.twin.FakeLoomo`; drives are planned on the map and
followed by the controller, and fail with the reason a real robot would hit
(:mod:`txrobot.twin.exceptions`).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from typing import Any

from txrobot.shared.clock import Clock
from txrobot.shared.loomo import LOOMO_LIMITS
from txrobot.shared.robot import TaskContext, TaskFailed
from txrobot.shared.robot.node import Publisher

from ._body import Motion
from ._loomo_node import LoomoNode
from ._params import Locations, number
from .controller import PathFollower, RotateInPlace
from .exceptions import BadUserResponse, Collision, TaskTimeout
from .sensors import Sighting
from .user import SimulatedUser
from .world import SimWorld

__all__ = ["SimLoomo"]

_PROGRESS_EVERY_S = 1.0
_HEAD_TIMEOUT_S = LOOMO_LIMITS.head_timeout_s


class SimLoomo(LoomoNode):
    """One simulated Loomo: base, voice, head, display and sensors in a :class:`SimWorld`."""

    def __init__(
        self,
        robot_id: str,
        world: SimWorld,
        *,
        locations: Locations | None = None,
        user: SimulatedUser | None = None,
        clock: Clock | None = None,
    ) -> None:
        super().__init__(robot_id, locations=locations, clock=clock)
        if robot_id not in world.bodies:
            raise ValueError(f"the world has no robot {robot_id!r}; it has {sorted(world.bodies)}")
        self.world = world
        self.body = world.bodies[robot_id]
        self.user = user or SimulatedUser()
        self.shown: str | None = None

    @property
    def responses(self) -> deque[str | None]:
        """The simulated user's scripted answers (as :attr:`FakeLoomo.responses`)."""
        return self.user.answers

    def bind(self, publish: Publisher | None) -> None:
        """Publish ``PersonDetected`` through ``publish`` (a link's) when the head camera sees a person."""

        async def detected(sighting: Sighting) -> None:
            await publish("PersonDetected", sighting.payload())

        self.world.on_sighting(self.robot_id, None if publish is None else detected)

    async def stop_motion(self) -> None:
        await super().stop_motion()
        self.body.halt()

    # -- base ------------------------------------------------------------------

    async def _do_LoomoDrive(self, params: Mapping[str, Any], context: TaskContext) -> Mapping[str, Any]:
        x, y, _ = self._where()
        goal = self._drive_goal(params)
        path = self.world.map.planner.plan((x, y), goal)
        follower = PathFollower(path, self.world.spec)
        limit = path.length_cm / 100.0 / self.world.spec.max_linear_speed_m_s * 3.0 + 10.0
        await self._move(follower, limit, context, what=f"drive to ({goal[0]:.0f}, {goal[1]:.0f})")
        x, y, _ = self.body.pose()
        return {
            "x_cm": x,
            "y_cm": y,
            "distance_cm": path.length_cm,
            "path": [[round(px, 1), round(py, 1)] for px, py in path.points],
        }

    async def _do_LoomoRotate(self, params: Mapping[str, Any], context: TaskContext) -> Mapping[str, Any]:
        degrees = number(params, "degrees")
        target = self.body.pose()[2] + math.radians(degrees)
        limit = abs(degrees) / self.world.spec.max_angular_speed_deg_s * 3.0 + 5.0
        await self._move(
            RotateInPlace(target, self.world.spec), limit, context, what=f"rotate {degrees:g} deg"
        )
        return {"theta_deg": _degrees(self.body.pose()[2])}

    async def _move(self, motion: Motion, limit_s: float, context: TaskContext, *, what: str) -> None:
        """Run a base motion until done, a contact or ``limit_s``; the base stops in every case."""
        start = self.world.now()
        self.body.motion = motion
        try:
            while not motion.done:
                if self.body.motion is not motion:
                    raise TaskFailed(f"{what} was stopped (emergency stop)")
                if self.body.touching is not None:
                    raise Collision(
                        f"{self.robot_id} hit {self.body.touching} during {what}", obstacle=self.body.touching
                    )
                if self.world.now() - start > limit_s:
                    raise TaskTimeout(f"{what} did not finish within {limit_s:.0f} s", limit_s=limit_s)
                await self.world.wait_until(
                    lambda: motion.done or self.body.touching is not None or self.body.motion is not motion,
                    timeout=_PROGRESS_EVERY_S,
                )
                await context.progress(min(1.0, (self.world.now() - start) / limit_s), what)
        finally:
            self.body.halt()

    # -- head -----------------------------------------------------------------------

    async def _do_LoomoRotateHead(self, params: Mapping[str, Any], context: TaskContext) -> Mapping[str, Any]:
        pitch, yaw = self._head_angles(params)
        self.body.head_target = (pitch, yaw)
        if not await self.world.wait_until(self.body.head_reached, timeout=_HEAD_TIMEOUT_S):
            raise TaskTimeout(f"the head did not reach pitch {pitch}, yaw {yaw}", limit_s=_HEAD_TIMEOUT_S)
        return {"pitch": pitch, "yaw": yaw}

    # -- LoomoNode ---------------------------------------------------------------

    def _where(self) -> tuple[float, float, float]:
        x, y, theta = self.body.pose()
        return x, y, _degrees(theta)

    async def _sleep(self, seconds: float) -> None:
        await self.world.sleep(seconds)

    async def _user_answer(self, expected: str, timeout: float) -> str | None:
        """Show the question on the display while the simulated user answers."""
        self.shown = f"Please answer: {expected}?"
        try:
            answer = self.user.answer(expected)
            await self.world.sleep(self.user.response_time_s if answer is not None else timeout)
        finally:
            self.shown = None
        return answer

    def _response_timeout(self, params: Mapping[str, Any]) -> float:
        return number({"timeout": params.get("timeout", LOOMO_LIMITS.default_response_timeout)}, "timeout")

    def _wrong_answer(self, answer: str | None, expected: str) -> TaskFailed:
        return BadUserResponse(f"user answered {answer!r}, expected {expected!r}", response=answer)

    @property
    def _seconds_per_word(self) -> float:
        return self.world.spec.seconds_per_word

    @property
    def _head_range(self) -> tuple[tuple[float, float], tuple[float, float]]:
        return self.world.spec.head_pitch_deg, self.world.spec.head_yaw_deg


def _degrees(theta: float) -> float:
    return (math.degrees(theta) + 180.0) % 360.0 - 180.0
