"""What the bus says about the world: robot poses and the map's named locations.

A read-side cache for code that must answer synchronously (attribute
weights): it follows ``robot.pose`` and ``parameter.changed`` (for
``map.locations``) events.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Mapping
from typing import Any

from txrobot.shared.bus import Bus, Subscription, SubscriptionClosed
from txrobot.shared.models import RobotPose

__all__ = ["LOCATIONS_PARAMETER", "WorldView"]

LOCATIONS_PARAMETER = "map.locations"


class WorldView:
    """Latest pose per robot and the named locations, kept current from the bus."""

    def __init__(self, bus: Bus, locations: Mapping[str, Mapping[str, float]] | None = None) -> None:
        self._bus = bus
        self.poses: dict[str, RobotPose] = {}
        self.locations: dict[str, dict[str, float]] = {k: dict(v) for k, v in (locations or {}).items()}
        self._task: asyncio.Task[None] | None = None

    async def start(self) -> None:
        """Follow the bus (idempotent)."""
        if self._task is None:
            subscription = self._bus.subscribe("robot.pose", maxsize=65536, owner=None)
            changes = self._bus.subscribe("parameter.changed", owner=None)
            self._task = asyncio.create_task(self._follow(subscription, changes), name="world-view")

    async def stop(self) -> None:
        """Stop following (idempotent)."""
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None

    def position(self, robot: str) -> tuple[float, float] | None:
        """The robot's last known map position in centimetres."""
        pose = self.poses.get(robot)
        return None if pose is None else (pose.x_cm, pose.y_cm)

    def location(self, name: str) -> tuple[float, float] | None:
        """A named location's map position in centimetres."""
        place = self.locations.get(name)
        return None if place is None else (float(place["x_cm"]), float(place["y_cm"]))

    async def _follow(self, poses: Subscription, changes: Subscription) -> None:
        try:
            await asyncio.gather(self._read(poses, self._on_pose), self._read(changes, self._on_parameter))
        finally:
            poses.close()
            changes.close()

    @staticmethod
    async def _read(subscription: Subscription, handler) -> None:
        with contextlib.suppress(SubscriptionClosed):
            async for event in subscription:
                with contextlib.suppress(ValueError, KeyError, TypeError):
                    handler(event.payload)

    def _on_pose(self, payload: Mapping[str, Any]) -> None:
        pose = RobotPose.model_validate(payload)
        self.poses[pose.robot] = pose

    def _on_parameter(self, payload: Mapping[str, Any]) -> None:
        if payload["name"] == LOCATIONS_PARAMETER:
            self.locations = {k: dict(v) for k, v in payload["value"].items()}
