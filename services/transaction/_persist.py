"""How a transaction is kept in the store, and what a restart makes of it.

One document per transaction (collection ``transactions``): the public model,
its queue order and the robots it ran on. On a restart, queued transactions
return queued in their order; transactions that were running return aborted
with :data:`RESTART_REASON` (nothing can tell how far their robots got), and
the runs they may still have going on their robots are cancelled when those
robots register again (:func:`orphan_runs`).
"""

from __future__ import annotations

from typing import Any

from pydantic import ValidationError

from txrobot.shared.models import TaskResult, TaskStatus, Transaction
from txrobot.shared.store import FREEZE_FROM, StoreError, paused_gc

from ._record import Record

__all__ = [
    "COLLECTION",
    "RESTART_REASON",
    "apply_results",
    "doc_of",
    "orphan_runs",
    "parse_doc",
    "parse_docs",
]

COLLECTION = "transactions"
RESTART_REASON = "gateway restarted"

_DONE = frozenset({TaskStatus.SUCCEEDED, TaskStatus.FAILED, TaskStatus.CANCELLED})


def doc_of(record: Record) -> dict[str, Any]:
    """The stored form of ``record``."""
    return {
        "tx": record.tx.model_dump(mode="json"),
        "order": record.order,
        "robots": sorted(set(record.robots.values())),
    }


def parse_doc(doc: dict[str, Any]) -> tuple[Transaction, int, list[str]]:
    """The transaction, its queue order and its robots from a stored document."""
    return Transaction.model_validate(doc["tx"]), int(doc["order"]), list(doc.get("robots", []))


def parse_docs(docs: dict[str, dict[str, Any]]) -> list[tuple[Transaction, int, list[str]]]:
    """Every stored transaction (:func:`parse_doc`), in queue order; a document that is not one is a
    :class:`StoreError` naming it (the store holds another program's data, or was edited by hand).

    Each document is validated in full: the store holds this service's own output, but a restart
    must not bring back a transaction the service could not have made. The collector is paused
    meanwhile, and what a large restore built is frozen (:func:`~txrobot.shared.store.paused_gc`):
    most of the restart's time went to the collector.
    """
    parsed = []
    with paused_gc(keep=len(docs) >= FREEZE_FROM):
        for key, doc in docs.items():
            try:
                parsed.append(parse_doc(doc))
            except (ValidationError, KeyError, TypeError, ValueError) as exc:
                raise StoreError(
                    f"the stored transaction {key!r} cannot be read back: {exc}",
                    collection=COLLECTION,
                    key=key,
                ) from exc
    parsed.sort(key=lambda entry: entry[1])
    return parsed


def apply_results(tx: Transaction, results: dict[str, dict[str, Any]]) -> bool:
    """Record in ``tx`` the stored results of its runs (``TX/LIST/POSITION[/ROBOT]``); True if every
    task then succeeded (the transaction finished before the restart, only its end was not kept)."""
    for run_id, doc in results.items():
        parts = run_id.split("/")
        if len(parts) < 3 or parts[0] != tx.id or not (parts[1].isdigit() and parts[2].isdigit()):
            continue
        index, position = int(parts[1]), int(parts[2])
        if index >= len(tx.task_lists) or position >= len(tx.task_lists[index].tasks):
            continue
        result = TaskResult.model_validate(doc["result"])
        task = tx.task_lists[index].tasks[position]
        if task.status is not None:  # recorded by the transaction service already
            continue
        task.status, task.reason, task.output = result.status, result.reason, dict(result.output)
    tasks = [task for task_list in tx.task_lists for task in task_list.tasks]
    return all(task.status is TaskStatus.SUCCEEDED for task in tasks)


def orphan_runs(tx: Transaction, robots: list[str]) -> dict[str, list[str]]:
    """The run ids a transaction that was running may still have on each of its robots.

    Each task list runs its first unfinished task; the run id format is the
    dispatcher's (``TX/LIST/POSITION``). A robot told to cancel a run it does
    not have ignores it, so every robot of the transaction gets every such run.
    """
    runs = []
    for index, task_list in enumerate(tx.task_lists):
        for position, task in enumerate(task_list.tasks):
            if task.status not in _DONE:
                runs.append(f"{tx.id}/{index}/{position}")
                break
    return {robot: list(runs) for robot in robots} if runs else {}
