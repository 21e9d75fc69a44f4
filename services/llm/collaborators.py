"""What the LLM service needs of the rest of the control plane (typed collaborators).

The LLM service reaches the other services only through these small
Protocols; the transaction, trigger and evaluation services and the world
view satisfy them as they are, and tests may pass anything that does.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Protocol

from txrobot.services.checked import Checked
from txrobot.shared.models import Transaction, Trigger
from txrobot.shared.verdict import Verdict

__all__ = ["Evaluator", "Locations", "Transactions", "Triggers"]


class Transactions(Protocol):
    """The transaction service's part: check once, register, undo."""

    @property
    def weights(self) -> Mapping[str, object]:
        """The attribute weights the scheduler knows (by name)."""

    def check(self, data: Transaction) -> Checked[Transaction]:
        """Validate; the result registers without validating again."""

    async def register(self, data: Checked[Transaction]) -> Transaction:
        """Queue a checked transaction."""

    async def remove(self, transaction_id: str) -> Transaction:
        """Remove a queued transaction."""

    async def emergency_stop(self, *, label: str = ...) -> Transaction:
        """Register an emergency stop."""


class Triggers(Protocol):
    """The trigger service's part: check once, register, undo."""

    def check(self, data: Trigger) -> Checked[Trigger]:
        """Validate; the result registers without validating again."""

    async def register(self, data: Checked[Trigger]) -> Trigger:
        """Register a checked trigger."""

    async def remove(self, trigger_id: str) -> Trigger:
        """Remove a trigger."""


class Evaluator(Protocol):
    """The evaluation service's part: run a checked plan on the twin."""

    async def evaluate(
        self, transaction: Checked[Transaction] | None = None, triggers: Sequence[Checked[Trigger]] = ()
    ) -> Verdict:
        """The twin's verdict on the plan."""


class Locations(Protocol):
    """The world view's part: the map's named locations now."""

    @property
    def locations(self) -> Mapping[str, Mapping[str, float]]:
        """Named location -> ``{"x_cm": ..., "y_cm": ...}``."""
