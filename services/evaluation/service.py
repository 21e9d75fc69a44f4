"""The evaluation service: a plan runs on the digital twin before the robots (thesis 3.1, fig. 4.1).

:meth:`EvaluationService.evaluate` copies the current world (robot poses from
the :class:`~txrobot.shared.world.WorldView`, online resources, the named
locations) into a fresh MuJoCo twin, assigns each task list to the robot the
scheduler would choose (closest by path length), runs the plan there to the
end as fast as possible, and returns a :class:`Verdict`: pass / fail with
reasons and a trace. Each trigger's transaction is evaluated the same way,
from the current state.
"""

from __future__ import annotations

import asyncio
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

from pydantic import ValidationError

from txrobot.services.checked import Checked
from txrobot.services.exceptions import InvalidArgument, UnknownTaskKind
from txrobot.services.transaction import TransactionInput
from txrobot.services.trigger import TriggerInput
from txrobot.shared.catalogue import EMERGENCY_STOP, Catalogue
from txrobot.shared.failures import FailureCode
from txrobot.shared.models import Lease, Resource, ResourceState, Transaction, Trigger
from txrobot.shared.verdict import Failure, Verdict
from txrobot.shared.world import WorldView
from txrobot.twin import APARTMENT, Apartment, SimConfig, twin_map

from ._assignment import Robot, assign
from ._simulation import Outcome, simulate
from .path_length import PathLengthDistance

__all__ = ["EvaluationConfig", "EvaluationService"]


@dataclass(frozen=True)
class EvaluationConfig:
    """Limits of one evaluation."""

    max_sim_s: float = 600.0
    """Simulated seconds a transaction may take before it fails with ``timeout``."""
    max_wall_s: float = 20.0
    """Wall-clock seconds one evaluation may take (a guard; plans take milliseconds)."""
    sim: SimConfig = field(default_factory=lambda: SimConfig(real_time_factor=None))
    """The twin's simulation settings: as fast as possible."""


class ResourceSnapshots(Protocol):
    """What the evaluation reads of the resources: the resource service, or its proxy in a worker."""

    async def snapshot(self) -> tuple[list[Resource], list[Lease]]: ...


class TransactionChecker(Protocol):
    """Checks a transaction as registering it would (the transaction service's ``check``)."""

    def check(self, data: TransactionInput, *, template: bool = False) -> Checked[Transaction]: ...


class TriggerTemplates(Protocol):
    """The transaction template of a trigger its service checked (the trigger service's)."""

    def template_of(self, checked: Checked[Trigger]) -> Checked[Transaction]: ...


class EvaluationService:
    """Evaluates transactions and triggers on a fresh twin of the current world."""

    def __init__(
        self,
        world: WorldView,
        resources: ResourceSnapshots,
        transactions: TransactionChecker,
        *,
        catalogue: Catalogue,
        triggers: TriggerTemplates | None = None,
        apartment: Apartment = APARTMENT,
        config: EvaluationConfig | None = None,
    ) -> None:
        self._world = world
        self._resources = resources
        self._transactions = transactions
        self._triggers = triggers
        self._catalogue = catalogue
        self.config = config or EvaluationConfig()
        self.apartment = apartment
        self.distance = PathLengthDistance(world, twin_map(apartment, config=self.config.sim.map))

    async def evaluate(
        self, transaction: TransactionInput | None = None, triggers: Sequence[TriggerInput] = ()
    ) -> Verdict:
        """Run ``transaction`` and each trigger's transaction on the twin.

        What the transaction and trigger services checked already is not validated again.
        """
        if transaction is None and not triggers:
            raise InvalidArgument("nothing to evaluate: give a transaction, triggers or both")
        robots = await self._robots()
        verdict = Verdict(passed=True)
        if transaction is not None:
            self._merge(verdict, await self._evaluate_one(transaction, robots, trigger=None), None)
        for index, trigger in enumerate(triggers):
            self._merge(verdict, await self._evaluate_trigger(trigger, robots, index), index)
        verdict.passed = not verdict.reasons
        return verdict

    # -- internals --------------------------------------------------------

    async def _robots(self) -> dict[str, Robot]:
        resources, _ = await self._resources.snapshot()
        online: dict[str, set[str]] = {}
        for resource in resources:
            kinds = online.setdefault(resource.robot, set())
            if resource.state is ResourceState.ONLINE:
                kinds.add(resource.kind)
        return {
            robot: Robot(robot, frozenset(kinds), (pose.x_cm, pose.y_cm, pose.theta_deg))
            for robot, kinds in sorted(online.items())
            if (pose := self._world.poses.get(robot)) is not None
        }

    async def _evaluate_trigger(self, data: TriggerInput, robots: dict[str, Robot], index: int) -> _Result:
        if isinstance(data, Checked) and self._triggers is not None and data.checked_by(self._triggers):
            if data.value.transaction is None:
                return _Result()
            return await self._evaluate_one(self._triggers.template_of(data), robots, trigger=index)
        if isinstance(data, Checked):
            data = data.value
        try:
            raw = data.model_dump() if isinstance(data, Trigger) else dict(data)
            trigger = Trigger.model_validate({k: v for k, v in raw.items() if k != "fired"})
        except ValidationError as exc:
            return _Result.failed(
                FailureCode.INVALID_PARAMETER, f"invalid trigger: {exc.errors()[0]['msg']}", index
            )
        if not self._catalogue.knows_event_pattern(trigger.event_type):
            return _Result.failed(
                FailureCode.INVALID_PARAMETER, f"unknown event type {trigger.event_type!r}", index
            )
        if trigger.transaction is None:
            return _Result()
        return await self._evaluate_one(trigger.transaction, robots, trigger=index)

    async def _evaluate_one(
        self, data: TransactionInput, robots: dict[str, Robot], *, trigger: int | None
    ) -> _Result:
        try:
            tx = self._transactions.check(data, template=trigger is not None).value
        except UnknownTaskKind as exc:
            return _Result.failed(FailureCode.UNKNOWN_TASK, exc.message, trigger)
        except InvalidArgument as exc:
            return _Result.refused(exc, trigger)
        if any(task.kind == EMERGENCY_STOP for tl in tx.task_lists for task in tl.tasks):
            return _Result()  # stopping every base is always possible
        sharing = self._catalogue.resource_kinds
        chosen, failures = assign(tx, robots, self.distance, sharing, trigger=trigger)
        prefix = "tx" if trigger is None else f"trigger-{trigger}"
        assignment = {f"{prefix}.{i}": robot for i, robot in enumerate(chosen)}
        if failures:
            return _Result((failures, [], 0.0), assignment)
        return _Result(await self._simulate(tx, chosen, robots, trigger), assignment)

    async def _simulate(
        self, tx: Transaction, chosen: list[str | None], robots: dict[str, Robot], trigger: int | None
    ) -> Outcome:
        try:
            async with asyncio.timeout(self.config.max_wall_s):
                return await simulate(
                    tx,
                    chosen,
                    robots,
                    dict(self._world.locations),
                    sim=self.config.sim,
                    apartment=self.apartment,
                    max_sim_s=self.config.max_sim_s,
                    trigger=trigger,
                )
        except TimeoutError:
            message = f"the evaluation took longer than {self.config.max_wall_s:.0f} s of wall-clock time"
            return [Failure(code=FailureCode.TIMEOUT, message=message, trigger=trigger)], [], 0.0

    @staticmethod
    def _merge(verdict: Verdict, result: _Result, trigger: int | None) -> None:
        failures, trace, duration = result.outcome
        verdict.reasons += failures
        verdict.trace += trace
        verdict.duration_s = max(verdict.duration_s, duration) if trigger is not None else duration
        verdict.assignment.update(result.assignment)


@dataclass
class _Result:
    outcome: Outcome = ([], [], 0.0)
    assignment: dict[str, str | None] = field(default_factory=dict)

    @classmethod
    def failed(cls, code: FailureCode, message: str, trigger: int | None, **where: int | None) -> _Result:
        return cls(([Failure(code=code, message=message, trigger=trigger, **where)], [], 0.0))

    @classmethod
    def refused(cls, exc: InvalidArgument, trigger: int | None) -> _Result:
        """A transaction the transaction service refused; a task's parameters name their task."""
        code = FailureCode.UNKNOWN_LOCATION if "location" in exc.context else FailureCode.INVALID_PARAMETER
        where = {"task_list": exc.context.get("task_list"), "task": exc.context.get("task")}
        return cls.failed(code, exc.message, trigger, **where)
