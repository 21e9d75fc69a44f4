"""A chosen answer's plan: checked once, evaluated on the twin as it is, registered all or nothing."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field

from txrobot.llm import Translation
from txrobot.services.checked import Checked
from txrobot.services.exceptions import ServiceError
from txrobot.shared.loomo import LOOMO_DRIVE
from txrobot.shared.models import Transaction, Trigger

from .collaborators import Transactions, Triggers
from .records import Execution

__all__ = ["Plan", "plan_of", "register_plan"]

_DISTANCE = "distance"


@dataclass(frozen=True)
class Plan:
    """What a chosen answer registers, every part checked by the service that registers it."""

    emergency_stop: bool = False
    transaction: Checked[Transaction] | None = None
    triggers: list[Checked[Trigger]] = field(default_factory=list)

    @property
    def empty(self) -> bool:
        """Nothing for the twin to run (an emergency stop alone, or nothing at all)."""
        return self.transaction is None and not self.triggers


def plan_of(translation: Translation, transactions: Transactions, triggers: Triggers) -> Plan:
    """Check the translation once (a :class:`ServiceError` if the services refuse it).

    A plan that drives asks the scheduler for the closest robot (thesis §4.2.1), and that
    attribute is part of what the twin evaluates, so the twin sees exactly what is registered.
    """
    transaction = translation.transaction
    checked = transactions.check(_with_distance(transaction, transactions)) if transaction else None
    checked_triggers = []
    for trigger in translation.triggers:
        assert trigger.transaction is not None  # translate() gives every trigger its transaction
        template = _with_distance(trigger.transaction, transactions)
        checked_triggers.append(triggers.check(trigger.model_copy(update={"transaction": template})))
    return Plan(translation.emergency_stop, checked, checked_triggers)


async def register_plan(
    plan: Plan, execution: Execution, transactions: Transactions, triggers: Triggers
) -> None:
    """Register the emergency stop, transaction and triggers; undo the done part on failure."""
    try:
        if plan.emergency_stop:
            stop = await transactions.emergency_stop(label=execution.request)
            execution.emergency_stop = stop.id
        if plan.transaction is not None:
            execution.transaction = (await transactions.register(plan.transaction)).id
        for trigger in plan.triggers:
            execution.triggers.append((await triggers.register(trigger)).id)
    except ServiceError:
        await _undo(execution, transactions, triggers)
        raise
    execution.executed = True


def _with_distance(transaction: Transaction, transactions: Transactions) -> Transaction:
    drives = any(task.kind == LOOMO_DRIVE for tl in transaction.task_lists for task in tl.tasks)
    if not drives or _DISTANCE not in transactions.weights:
        return transaction
    return transaction.model_copy(update={"attributes": {**transaction.attributes, _DISTANCE: ""}})


async def _undo(execution: Execution, transactions: Transactions, triggers: Triggers) -> None:
    for trigger in execution.triggers:
        with contextlib.suppress(ServiceError):
            await triggers.remove(trigger)
    if execution.transaction is not None:
        with contextlib.suppress(ServiceError):
            await transactions.remove(execution.transaction)
    execution.triggers.clear()
    execution.transaction = None
