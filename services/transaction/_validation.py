"""Checking a transaction request before it is accepted."""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

from pydantic import ValidationError
from pydantic_core import ErrorDetails

from txrobot.services._ids import check_id
from txrobot.services.exceptions import (
    EmptyTransaction,
    InvalidArgument,
    InvalidPriority,
    UnknownTaskKind,
)
from txrobot.shared.catalogue import EMERGENCY_STOP, Catalogue, TaskKind
from txrobot.shared.models import Task, Transaction

from .weights import AttributeWeight

__all__ = [
    "EVENT_REFERENCE",
    "MAX_TASKS_PER_LIST",
    "MAX_TASK_LISTS",
    "Locations",
    "check_parameters",
    "parse_transaction",
]

MAX_TASK_LISTS = 16
MAX_TASKS_PER_LIST = 64
MAX_LABEL = 200
MAX_PARAMETER_BYTES = 16 << 10
_SERVER_FIELDS = ("state", "reason", "leased", "created_at", "ended_at")

#: A trigger template's parameter ``"$event.PATH"`` is replaced when the trigger fires (the
#: trigger service's ``EVENT_PREFIX``); until then only the template's other parameters are checked.
EVENT_REFERENCE = "$event."

#: The map's named locations: name -> ``{"x_cm", "y_cm"}``.
Locations = Mapping[str, Mapping[str, float]]


def parse_transaction(
    data: Transaction | Mapping[str, Any],
    *,
    catalogue: Catalogue,
    weights: Mapping[str, AttributeWeight],
    max_priority: int,
    locations: Locations | None = None,
    template: bool = False,
) -> Transaction:
    """A validated copy of ``data`` with each task's resource kinds filled in.

    A drive's named location must be one of ``locations`` (not checked when ``None``); in a
    ``template`` (a trigger's) any parameter may be an ``"$event.PATH"`` reference.
    """
    tx = _model(data)
    if tx.id:
        check_id(tx.id, "transaction id", field="id")
    if not 0 <= tx.priority <= max_priority:
        raise InvalidPriority(
            f"priority {tx.priority} is outside 0..{max_priority}",
            field="priority",
            priority=tx.priority,
            max_priority=max_priority,
        )
    _check_shape(tx)
    _check_sizes(tx)
    for index, task_list in enumerate(tx.task_lists):
        for position, task in enumerate(task_list.tasks):
            _fill_task(task, catalogue, where=f"task_lists.{index}.tasks.{position}")
    _check_emergency(tx)
    check_parameters(tx, catalogue, locations=locations, template=template)
    _check_attributes(tx, weights)
    return tx


def check_parameters(
    tx: Transaction, catalogue: Catalogue, *, locations: Locations | None = None, template: bool = False
) -> None:
    """The checks that depend on the tasks' parameters alone (all a trigger's substitution can change).

    Each task's parameters must fit the schema of its kind (the catalogue's task table); the
    first misfit raises :class:`InvalidArgument` naming its field, e.g.
    ``task_lists.0.tasks.1.parameters.text``.
    """
    for index, task_list in enumerate(tx.task_lists):
        for position, task in enumerate(task_list.tasks):
            where = f"task_lists.{index}.tasks.{position}"
            if len(json.dumps(task.parameters)) > MAX_PARAMETER_BYTES:
                raise InvalidArgument(
                    f"task parameters over {MAX_PARAMETER_BYTES} bytes", field=f"{where}.parameters"
                )
            error = _misfit(catalogue.task_kinds[task.kind], task, locations, template)
            if error is not None:
                raise _invalid(error, task.kind, where, index, position)


def _misfit(kind: TaskKind, task: Task, locations: Locations | None, template: bool) -> ErrorDetails | None:
    """The first schema error of the task's parameters, leaving out what references may still fix."""
    references = {name for name, value in task.parameters.items() if template and _is_reference(value)}
    given = {name: value for name, value in task.parameters.items() if name not in references}
    try:
        kind.check(given, locations=locations)
    except ValidationError as exc:
        errors = [e for e in exc.errors() if not references or (e["loc"] and e["loc"][0] not in references)]
        return errors[0] if errors else None
    return None


def _invalid(error: ErrorDetails, kind: str, where: str, index: int, position: int) -> InvalidArgument:
    field = ".".join([f"{where}.parameters", *(str(part) for part in error["loc"])])
    message = error["msg"].removeprefix("Value error, ")
    context: dict[str, Any] = {"field": field, "kind": kind, "task_list": index, "task": position}
    if error["type"] == "unknown_location":
        context["location"] = error["input"]
    return InvalidArgument(f"{field}: {kind}: {message}", **context)


def _is_reference(value: object) -> bool:
    return isinstance(value, str) and value.startswith(EVENT_REFERENCE)


def _model(data: Transaction | Mapping[str, Any]) -> Transaction:
    raw = data.model_dump() if isinstance(data, Transaction) else dict(data)
    for name in _SERVER_FIELDS:  # set by the service, never by a client
        raw.pop(name, None)
    try:
        return Transaction.model_validate(raw)
    except ValidationError as exc:
        raise InvalidArgument(f"invalid transaction: {_first_error(exc)}", errors=exc.errors()) from exc


def _first_error(exc: ValidationError) -> str:
    error = exc.errors()[0]
    where = ".".join(str(p) for p in error["loc"]) or "body"
    return f"{where}: {error['msg']}"


def _check_shape(tx: Transaction) -> None:
    if not tx.task_lists:
        raise EmptyTransaction("a transaction needs at least one task list", field="task_lists")
    if len(tx.task_lists) > MAX_TASK_LISTS:
        raise InvalidArgument(f"at most {MAX_TASK_LISTS} task lists per transaction", field="task_lists")
    for index, task_list in enumerate(tx.task_lists):
        if not task_list.tasks:
            raise EmptyTransaction(f"task_lists[{index}] has no tasks", field=f"task_lists.{index}.tasks")
        if len(task_list.tasks) > MAX_TASKS_PER_LIST:
            raise InvalidArgument(
                f"at most {MAX_TASKS_PER_LIST} tasks per task list", field=f"task_lists.{index}.tasks"
            )


def _check_sizes(tx: Transaction) -> None:
    if len(tx.label) > MAX_LABEL:
        raise InvalidArgument(f"label longer than {MAX_LABEL} characters", field="label")
    for name, argument in tx.attributes.items():
        if len(name) > MAX_LABEL or len(argument) > MAX_LABEL:
            raise InvalidArgument(f"attribute longer than {MAX_LABEL} characters", field="attributes")


def _fill_task(task: Any, catalogue: Catalogue, *, where: str) -> None:
    kind = catalogue.task_kinds.get(task.kind)
    if kind is None:
        known = ", ".join(sorted(catalogue.task_kinds))
        raise UnknownTaskKind(
            f"{where}: unknown task kind {task.kind!r} (known: {known})", field=where, kind=task.kind
        )
    if task.resources and sorted(task.resources) != sorted(kind.resources):
        raise InvalidArgument(
            f"{where}: task {task.kind!r} needs {list(kind.resources)}, not {task.resources}", kind=task.kind
        )
    task.resources = list(kind.resources)
    task.status, task.reason, task.output = None, "", {}  # the service records them as the task runs


def _check_emergency(tx: Transaction) -> None:
    kinds = [task.kind for task_list in tx.task_lists for task in task_list.tasks]
    if EMERGENCY_STOP in kinds and len(kinds) != 1:
        raise InvalidArgument(f"{EMERGENCY_STOP} must be the only task of its transaction", transaction=tx.id)


def _check_attributes(tx: Transaction, weights: Mapping[str, AttributeWeight]) -> None:
    for name, argument in tx.attributes.items():
        weight = weights.get(name)
        if weight is None:
            raise InvalidArgument(
                f"unknown attribute {name!r} (known: {', '.join(sorted(weights)) or 'none'})",
                field=f"attributes.{name}",
            )
        try:
            weight.validate(argument)
        except ValueError as exc:
            raise InvalidArgument(f"attribute {name!r}: {exc}", field=f"attributes.{name}") from exc
