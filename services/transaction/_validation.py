"""Checking a transaction request before it is accepted."""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

from pydantic import ValidationError

from txrobot.services._ids import check_id
from txrobot.services.exceptions import (
    EmptyTransaction,
    InvalidArgument,
    InvalidPriority,
    UnknownTaskKind,
)
from txrobot.shared.catalogue import EMERGENCY_STOP, Catalogue
from txrobot.shared.models import Transaction

from .weights import AttributeWeight

__all__ = ["MAX_TASK_LISTS", "MAX_TASKS_PER_LIST", "check_parameters", "parse_transaction"]

MAX_TASK_LISTS = 16
MAX_TASKS_PER_LIST = 64
MAX_WAIT_SECONDS = 3600.0
MAX_LABEL = 200
MAX_PARAMETER_BYTES = 16 << 10
_SERVER_FIELDS = ("state", "reason", "leased", "created_at", "ended_at")


def parse_transaction(
    data: Transaction | Mapping[str, Any],
    *,
    catalogue: Catalogue,
    weights: Mapping[str, AttributeWeight],
    max_priority: int,
) -> Transaction:
    """A validated copy of ``data`` with each task's resource kinds filled in."""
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
    check_parameters(tx)
    _check_emergency(tx)
    _check_attributes(tx, weights)
    return tx


def check_parameters(tx: Transaction) -> None:
    """The checks that depend on the tasks' parameters alone (all a trigger's substitution can change)."""
    for index, task_list in enumerate(tx.task_lists):
        for position, task in enumerate(task_list.tasks):
            where = f"task_lists.{index}.tasks.{position}"
            if len(json.dumps(task.parameters)) > MAX_PARAMETER_BYTES:
                raise InvalidArgument(
                    f"task parameters over {MAX_PARAMETER_BYTES} bytes", field=f"{where}.parameters"
                )
            if task.kind == "Wait":
                _check_wait(task.parameters.get("seconds"), where)


def _check_wait(seconds: object, where: str) -> None:
    if (
        isinstance(seconds, bool)
        or not isinstance(seconds, int | float)
        or not 0 <= seconds <= MAX_WAIT_SECONDS
    ):
        raise InvalidArgument(
            f"{where}: Wait needs 'seconds' between 0 and {MAX_WAIT_SECONDS}",
            field=f"{where}.parameters.seconds",
        )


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
