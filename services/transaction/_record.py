"""A transaction's runtime record and its state machine (figure 3.1)."""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field

from txrobot.services.exceptions import InvalidTransition
from txrobot.shared.models import Lease, Transaction, TransactionState
from txrobot.shared.timestamps import wall_time

from ._planner import Plan

__all__ = ["ENDED", "TRANSITIONS", "Record"]

TRANSITIONS: dict[TransactionState, frozenset[TransactionState]] = {
    TransactionState.QUEUED: frozenset({TransactionState.RUNNING, TransactionState.REMOVED}),
    TransactionState.RUNNING: frozenset({TransactionState.FINISHED, TransactionState.ABORTED}),
    TransactionState.FINISHED: frozenset(),
    TransactionState.ABORTED: frozenset(),
    TransactionState.REMOVED: frozenset(),
}

ENDED = frozenset({TransactionState.FINISHED, TransactionState.ABORTED, TransactionState.REMOVED})


@dataclass(eq=False)
class Record:
    """What the service keeps per transaction besides the public model."""

    tx: Transaction
    order: int
    needs: tuple[tuple[str, ...], ...]
    emergency: bool = False
    leases: dict[str, Lease] = field(default_factory=dict)
    robots: dict[str, str] = field(default_factory=dict)
    plan: Plan | None = None
    runner: asyncio.Task[None] | None = None
    waits_for: list[Record] = field(default_factory=list)
    settled: asyncio.Event = field(default_factory=asyncio.Event)

    @property
    def id(self) -> str:
        return self.tx.id

    @property
    def state(self) -> TransactionState:
        return self.tx.state

    @property
    def signature(self) -> tuple:
        """Transactions with the same signature fit the same resources."""
        return (self.tx.priority, self.needs)

    @property
    def sort_key(self) -> tuple[int, int]:
        """Queue order: highest priority first, then first registered."""
        return (-self.tx.priority, self.order)

    def move(self, new: TransactionState, *, call: str, reason: str = "", now: float = 0.0) -> None:
        """Change state, or raise :class:`InvalidTransition` naming ``call``.

        ``ended_at`` is the wall-clock moment (:func:`wall_time`), not ``now`` (the scheduling clock).
        """
        if new not in TRANSITIONS[self.tx.state]:
            raise InvalidTransition(
                f"{call}: transaction {self.id!r} is {self.tx.state.value} and cannot become {new.value}",
                call=call,
                transaction=self.id,
                state=self.tx.state.value,
            )
        self.tx.assign_trusted(state=new)  # a member of the enum, checked against TRANSITIONS above
        if reason:
            self.tx.reason = reason
        if new in ENDED:
            self.tx.ended_at = wall_time()
