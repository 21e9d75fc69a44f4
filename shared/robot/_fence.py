"""Epoch fencing on the robot side."""

from __future__ import annotations

__all__ = ["EpochFence"]


class EpochFence:
    """The newest lease epoch seen per exclusive resource.

    A command whose lease epoch is older than the newest seen for that
    resource comes from a displaced holder and is refused.
    """

    def __init__(self) -> None:
        self._newest: dict[str, int] = {}

    def observe(self, resource_id: str, epoch: int) -> bool:
        """Record ``epoch``; True if it is newer than anything seen."""
        if epoch > self._newest.get(resource_id, 0):
            self._newest[resource_id] = epoch
            return True
        return False

    def is_current(self, resource_id: str, epoch: int) -> bool:
        """Whether ``epoch`` is not older than the newest seen."""
        return epoch >= self._newest.get(resource_id, 0)

    def newest(self, resource_id: str) -> int:
        """The newest epoch seen for ``resource_id`` (0 if none)."""
        return self._newest.get(resource_id, 0)
