"""The trigger service (thesis 3.2.1, figure 3.3).

A trigger reacts to events of a type (a topic pattern), optionally filtered on
the payload, and returns a transaction, which is registered with the
transaction service. After firing it is removed, unless it repeats a number of
times or is permanent. With transactions this expresses cyclic (a trigger on
the end of its own transaction), periodic (a ``Wait`` task before the work),
event-driven and priority-based behaviour.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
from collections.abc import Awaitable, Callable, Mapping
from typing import Any

from pydantic import ValidationError

from txrobot.services._ids import check_id
from txrobot.services.checked import Checked
from txrobot.services.durable import Durable
from txrobot.services.exceptions import (
    DuplicateId,
    InvalidArgument,
    InvalidTemplate,
    ServiceError,
    UnknownEventType,
    UnknownTrigger,
)
from txrobot.services.transaction import TransactionInput, TransactionService
from txrobot.shared.bus import Bus, InvalidTopic, SubscriptionClosed, matches, validate_pattern
from txrobot.shared.catalogue import Catalogue, default_catalogue
from txrobot.shared.models import Event, Transaction, TransactionState, Trigger, TriggerMode
from txrobot.shared.store import FREEZE_FROM, Store, paused_gc

from ._template import check_filter, check_references, matches_filter, substitute

__all__ = ["TriggerAction", "TriggerInput", "TriggerService"]

log = logging.getLogger(__name__)

#: What :meth:`TriggerService.register` takes: a checked trigger, a model or its JSON data.
TriggerInput = Checked[Trigger] | Trigger | Mapping[str, Any]
#: A Python trigger: called with the event, may return a transaction.
TriggerResult = TransactionInput | None
TriggerAction = Callable[[Event], TriggerResult | Awaitable[TriggerResult]]

_ACTIVE = frozenset({TransactionState.QUEUED, TransactionState.RUNNING})


class TriggerService:
    """Registers triggers and fires them on matching events."""

    def __init__(
        self,
        bus: Bus,
        transactions: TransactionService,
        *,
        catalogue: Catalogue | None = None,
        store: Store | None = None,
    ) -> None:
        """``store``: where triggers with a transaction template are kept with their counts (a Python
        action lives in this process only); :meth:`start` restores them."""
        self._bus = bus
        self._transactions = transactions
        self._catalogue = catalogue or default_catalogue()
        self._triggers: dict[str, Trigger] = {}
        self._actions: dict[str, TriggerAction] = {}
        self._last_tx: dict[str, str] = {}
        self._templates: dict[str, Checked[Transaction]] = {}
        self._ids = itertools.count(1)
        self._reader: asyncio.Task[None] | None = None
        self._events = None
        self._durable = Durable(store, "triggers")
        self._restored = False

    async def start(self) -> None:
        """Start listening to the bus (idempotent)."""
        if self._reader is None:
            await self._restore()
            self._events = self._bus.subscribe("**", maxsize=65536, owner=None)
            self._reader = asyncio.create_task(self._read(self._events), name="triggers")

    async def stop(self) -> None:
        """Stop listening (idempotent)."""
        if self._reader is not None:
            self._reader.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._reader
            self._reader = None
        if self._events is not None:
            self._events.close()

    @property
    def dropped(self) -> int:
        """Events the trigger service lost because it fell behind."""
        return self._events.dropped if self._events is not None else 0

    def check(self, data: TriggerInput, *, has_action: bool = False) -> Checked[Trigger]:
        """The trigger as :meth:`register` would accept it (its template checked once, here)."""
        if isinstance(data, Checked) and data.checked_by(self):
            return data
        return Checked(
            self._parse(data.value if isinstance(data, Checked) else data, has_action=has_action), self
        )

    def template_of(self, checked: Checked[Trigger]) -> Checked[Transaction]:
        """The transaction template of a trigger this service checked, as its transaction service checked it.

        Each firing checks only the parameters its substitution changes; the template's own id is
        never reused.
        """
        if not checked.checked_by(self) or checked.value.transaction is None:
            raise ValueError("a trigger with a template, checked by this service, is needed")
        # check() validated the template with self._transactions, so the seal is that service's.
        template = checked.value.transaction.model_copy(update={"id": ""}, deep=True)
        return Checked(template, self._transactions)

    async def register(self, data: TriggerInput, action: TriggerAction | None = None) -> Trigger:
        """Validate (unless this service checked it already) and register a trigger.

        ``action`` replaces its transaction template.
        """
        trigger = self.check(data, has_action=action is not None).value.model_copy(deep=True)
        trigger.id = trigger.id or self._next_id()
        if trigger.id in self._triggers:
            raise DuplicateId(f"trigger id {trigger.id!r} is taken", trigger=trigger.id)
        self._triggers[trigger.id] = trigger
        if action is not None:
            self._actions[trigger.id] = action
        elif trigger.transaction is not None:
            self._templates[trigger.id] = self.template_of(Checked(trigger, self))
        await self._publish("trigger.registered", trigger)
        registered = trigger.model_copy(deep=True)
        await self._durable.commit()  # acknowledged only once committed
        return registered

    async def remove(self, trigger_id: str) -> Trigger:
        """Remove a trigger."""
        trigger = self._get(trigger_id)
        await self._drop(trigger)
        await self._durable.commit()
        return trigger.model_copy(deep=True)

    async def get(self, trigger_id: str) -> Trigger:
        """One trigger, as a copy."""
        return self._get(trigger_id).model_copy(deep=True)

    async def list(self) -> list[Trigger]:
        """Every registered trigger, oldest first."""
        return [t.model_copy(deep=True) for t in self._triggers.values()]

    async def handle(self, event: Event) -> list[str]:
        """Fire every trigger matching ``event``; returns the registered transaction ids."""
        registered = []
        for trigger in list(self._triggers.values()):
            if (
                trigger.id in self._triggers
                and self._matches(trigger, event)
                and await self._may_fire(trigger)
            ):
                tx_id = await self._fire(trigger, event)
                if tx_id:
                    registered.append(tx_id)
        return registered

    # -- internals -------------------------------------------------------

    def _parse(self, data: Trigger | Mapping[str, Any], *, has_action: bool) -> Trigger:
        raw = data.model_dump() if isinstance(data, Trigger) else dict(data)
        raw.pop("fired", None)
        try:
            trigger = Trigger.model_validate(raw)
        except ValidationError as exc:
            error = exc.errors()[0]
            where = ".".join(str(p) for p in error["loc"]) or "body"
            raise InvalidArgument(f"invalid trigger: {where}: {error['msg']}", errors=exc.errors()) from exc
        if trigger.id:
            check_id(trigger.id, "trigger id", field="id")
        if len(trigger.label) > 200:
            raise InvalidArgument("label longer than 200 characters", field="label")
        self._check_event_type(trigger.event_type)
        check_filter(trigger.filter)
        if trigger.mode is TriggerMode.REPEAT and trigger.remaining < 1:
            raise InvalidArgument("a repeating trigger needs remaining >= 1", field="remaining")
        if trigger.transaction is None and not has_action:
            raise InvalidArgument("a trigger needs a transaction (or a Python action)", field="transaction")
        if trigger.transaction is not None:
            for index, task_list in enumerate(trigger.transaction.task_lists):
                for position, task in enumerate(task_list.tasks):
                    where = f"transaction.task_lists.{index}.tasks.{position}.parameters"
                    check_references(task.parameters, where)
            trigger.transaction = _validate_template(self._transactions, trigger.transaction)
        return trigger

    def _check_event_type(self, pattern: str) -> None:
        try:
            validate_pattern(pattern)
        except InvalidTopic as exc:
            raise UnknownEventType(str(exc), field="event_type", event_type=pattern) from exc
        if not self._catalogue.knows_event_pattern(pattern):
            known = ", ".join(sorted(t for t in self._catalogue.event_types if "." not in t))
            raise UnknownEventType(
                f"no known event type matches {pattern!r} (robot events: {known}; system: resource.*, "
                "transaction.*, task.*, trigger.*, parameter.changed)",
                field="event_type",
                event_type=pattern,
            )

    @staticmethod
    def _matches(trigger: Trigger, event: Event) -> bool:
        return matches(trigger.event_type, event.type) and matches_filter(trigger.filter, event.payload)

    async def _may_fire(self, trigger: Trigger) -> bool:
        if not trigger.skip_while_active or trigger.id not in self._last_tx:
            return True
        with contextlib.suppress(ServiceError):
            previous = await self._transactions.get(self._last_tx[trigger.id])
            return previous.state not in _ACTIVE
        return True

    async def _fire(self, trigger: Trigger, event: Event) -> str:
        try:
            tx = await self._build(trigger, event)
            registered = await self._transactions.register(tx) if tx is not None else None
        except (ServiceError, InvalidTemplate, ValueError, TypeError) as exc:
            log.info("trigger %s failed on %s: %s", trigger.id, event.type, exc)
            await self._publish("trigger.failed", trigger, event=event.seq, reason=str(exc))
            return ""
        trigger.fired += 1
        tx_id = registered.id if registered is not None else ""
        if tx_id:
            self._last_tx[trigger.id] = tx_id
        await self._publish("trigger.fired", trigger, event=event.seq, transaction=tx_id)
        if trigger.mode is TriggerMode.ONCE or (
            trigger.mode is TriggerMode.REPEAT and _decrement(trigger) == 0
        ):
            await self._drop(trigger)
        elif trigger.id in self._templates:
            self._durable.save(trigger.id, trigger.model_dump(mode="json"))  # the count after this firing
        return tx_id

    async def _build(self, trigger: Trigger, event: Event) -> TriggerResult:
        action = self._actions.get(trigger.id)
        if action is not None:
            result = action(event)
            return await result if asyncio.iscoroutine(result) else result
        template = self._templates[trigger.id]
        parameters = [
            [substitute(task.parameters, event.payload) for task in task_list.tasks]
            for task_list in template.value.task_lists
        ]
        return self._transactions.with_parameters(template, parameters)

    async def _drop(self, trigger: Trigger) -> None:
        self._triggers.pop(trigger.id, None)
        self._actions.pop(trigger.id, None)
        self._templates.pop(trigger.id, None)
        self._last_tx.pop(trigger.id, None)
        await self._publish("trigger.removed", trigger)

    def _get(self, trigger_id: str) -> Trigger:
        trigger = self._triggers.get(trigger_id)
        if trigger is None:
            raise UnknownTrigger(f"no trigger {trigger_id!r}", trigger=trigger_id)
        return trigger

    async def _publish(self, topic: str, trigger: Trigger, **extra: Any) -> None:
        # The stored trigger changes with the event that announces it (same commit).
        if topic == "trigger.removed":
            self._durable.drop(trigger.id)
        elif trigger.id in self._templates:
            self._durable.save(trigger.id, trigger.model_dump(mode="json"))
        await self._bus.publish(
            topic, {"trigger": trigger.model_dump(mode="json"), **extra}, source="trigger"
        )

    def _next_id(self) -> str:
        while (candidate := f"trigger-{(n := next(self._ids))}") in self._triggers:
            pass
        self._durable.count(n)  # ids are never reused, across restarts too
        return candidate

    async def _restore(self) -> None:
        """Bring back the stored triggers with their counts (each template is checked again)."""
        if self._restored or not self._durable.kept:
            return
        self._restored = True
        self._ids = itertools.count(await self._durable.counter() + 1)
        docs = await self._durable.load()
        with paused_gc(keep=len(docs) >= FREEZE_FROM):  # the collector cost most of a large restore
            for key, doc in docs.items():
                try:
                    trigger = self.check(doc).value  # a fresh model of its own: no copy needed
                    trigger.fired = int(doc.get("fired", 0))
                except (ServiceError, ValueError) as exc:  # e.g. a location the map no longer has
                    log.warning("stored trigger %s is no longer valid and was not restored: %s", key, exc)
                    continue
                self._triggers[trigger.id] = trigger
                self._templates[trigger.id] = self.template_of(Checked(trigger, self))

    async def _read(self, events) -> None:
        with contextlib.suppress(SubscriptionClosed):
            async for event in events:
                try:
                    await self.handle(event)
                except Exception:  # one bad trigger must not stop the others
                    log.exception("handling %s failed", event.type)


def _validate_template(transactions: TransactionService, template: Transaction) -> Transaction:
    """The validated template (resource kinds filled in); errors name their field relative to the trigger."""
    try:
        return transactions.validate(template, template=True)
    except ServiceError as exc:
        field = exc.context.get("field")
        context = {**exc.context, "field": f"transaction.{field}" if field else "transaction"}
        raise type(exc)(f"transaction: {exc.message}", **context) from exc


def _decrement(trigger: Trigger) -> int:
    trigger.remaining -= 1
    return trigger.remaining
