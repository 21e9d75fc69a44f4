"""A value a service has validated, so that passing it on does not validate it again.

:meth:`TransactionService.check <txrobot.services.transaction.TransactionService.check>`
and :meth:`TriggerService.check <txrobot.services.trigger.TriggerService.check>`
return one; their ``register`` and the evaluation service's ``evaluate`` take it
as it is. The seal is the service that checked it: a value checked by another
instance (another catalogue, other weights) is validated again, and a plain
model always is.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Generic, TypeVar

__all__ = ["Checked"]

T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class Checked(Generic[T]):
    """``value`` as ``checker`` accepted it (treat it as read-only)."""

    value: T
    checker: object = field(repr=False, compare=False)

    def checked_by(self, checker: object) -> bool:
        """Whether ``checker`` itself validated the value."""
        return self.checker is checker
