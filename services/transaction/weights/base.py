"""Attribute weights: how the scheduler breaks ties between resource choices.

A transaction's ``attributes`` map names weights to an argument string. When
the scheduler can lease a task list from several robots, it prefers the
choice with the least total weight (after fewest dangling resources and
lowest priorities taken over; thesis 3.2.1). The ``distance`` weight is the
path length to a drive target on the twin's map
(:class:`~txrobot.services.evaluation.PathLengthDistance`), or the
straight-line distance without the twin (:class:`.StraightLineDistance`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any, ClassVar

__all__ = ["AttributeWeight"]


class AttributeWeight(ABC):
    """A weight function, registered under :attr:`name`."""

    name: ClassVar[str]
    """The attribute name transactions use to ask for this weight."""

    def validate(self, argument: str) -> None:  # noqa: B027 - optional hook
        """Raise ``ValueError`` if ``argument`` is not acceptable."""

    @abstractmethod
    def weight(self, argument: str, tasks: Sequence[Any], robot: str) -> float:
        """The cost of running ``tasks`` (one task list) on ``robot``; lower is better."""
