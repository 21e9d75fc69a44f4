"""A Loomo test double: it completes tasks after realistic delays.

It stands in for a robot where the MuJoCo twin is not wanted (unit tests,
``txrobot up`` before the twin): driving takes distance / speed, speaking
takes time per word, waiting for a user response takes the scripted answer
(or times out). Time runs on an injected clock, scaled by ``time_scale``.

Task parameters (their schemas, checked on submission: ``LOOMO_TASKS`` in
:mod:`txrobot.shared.loomo`; every kind also takes ``timeout_s``, which the
transaction service reads and the robot ignores):

* ``LoomoDrive``: ``{"location": NAME}`` or ``{"x_cm", "y_cm", "frame": "global" | "local"}``
* ``LoomoRotate``: ``{"degrees"}`` (positive = counter-clockwise)
* ``LoomoTalk`` / ``LoomoCallForHelp``: ``{"text"}``
* ``LoomoRotateHead``: ``{"pitch", "yaw"}`` in degrees, within the head's limits
* ``LoomoWaitForUserResponse``: ``{"expected": "yes" | "no", "timeout": seconds}``
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from typing import Any

from txrobot.shared.clock import Clock
from txrobot.shared.loomo import LoomoLimits
from txrobot.shared.robot import TaskContext

from ._loomo_node import LoomoNode
from ._params import Locations, number

__all__ = ["FakeLoomo", "LoomoLimits"]


class FakeLoomo(LoomoNode):
    """A simulated Loomo with the five resources of thesis 3.2.2; its limits are :class:`LoomoLimits`."""

    def __init__(
        self,
        robot_id: str,
        *,
        x_cm: float = 0.0,
        y_cm: float = 0.0,
        theta_deg: float = 0.0,
        locations: Locations | None = None,
        clock: Clock | None = None,
        time_scale: float = 1.0,
        limits: LoomoLimits | None = None,
    ) -> None:
        super().__init__(robot_id, locations=locations, clock=clock)
        if time_scale <= 0:
            raise ValueError(f"time_scale must be positive, got {time_scale}")
        self.x_cm, self.y_cm, self.theta_deg = x_cm, y_cm, theta_deg
        self.head = (0.0, 0.0)
        self.time_scale = time_scale
        self.limits = limits or LoomoLimits()
        self.responses: deque[str | None] = deque()

    # -- tasks ------------------------------------------------------------

    async def _do_LoomoDrive(self, params: Mapping[str, Any], context: TaskContext) -> Mapping[str, Any]:
        x, y = self._drive_goal(params)
        distance = math.hypot(x - self.x_cm, y - self.y_cm)
        steps = max(1, math.ceil(distance / self.limits.drive_speed_cm_s))
        start = (self.x_cm, self.y_cm)
        for step in range(1, steps + 1):
            await self._sleep(distance / self.limits.drive_speed_cm_s / steps)
            self.x_cm = start[0] + (x - start[0]) * step / steps
            self.y_cm = start[1] + (y - start[1]) * step / steps
            await context.progress(step / steps, f"{self.x_cm:.0f},{self.y_cm:.0f}")
        return {"x_cm": self.x_cm, "y_cm": self.y_cm, "distance_cm": distance}

    async def _do_LoomoRotate(self, params: Mapping[str, Any], context: TaskContext) -> Mapping[str, Any]:
        degrees = number(params, "degrees")
        await self._sleep(abs(degrees) / self.limits.turn_speed_deg_s)
        self.theta_deg = (self.theta_deg + degrees + 180.0) % 360.0 - 180.0
        return {"theta_deg": self.theta_deg}

    async def _do_LoomoRotateHead(self, params: Mapping[str, Any], context: TaskContext) -> Mapping[str, Any]:
        pitch, yaw = self._head_angles(params)
        await self._sleep(0.5)
        self.head = (pitch, yaw)
        return {"pitch": pitch, "yaw": yaw}

    # -- LoomoNode --------------------------------------------------------

    def _where(self) -> tuple[float, float, float]:
        return self.x_cm, self.y_cm, self.theta_deg

    async def _sleep(self, seconds: float) -> None:
        await self._clock.sleep(seconds * self.time_scale)

    async def _user_answer(self, expected: str, timeout: float) -> str | None:
        answer = self.responses.popleft() if self.responses else None
        await self._sleep(1.0 if answer is not None else timeout)
        return answer

    def _response_timeout(self, params: Mapping[str, Any]) -> float:
        return float(params.get("timeout", self.limits.default_response_timeout))

    @property
    def _seconds_per_word(self) -> float:
        return self.limits.seconds_per_word

    @property
    def _head_range(self) -> tuple[tuple[float, float], tuple[float, float]]:
        return self.limits.head_pitch_deg, self.limits.head_yaw_deg
