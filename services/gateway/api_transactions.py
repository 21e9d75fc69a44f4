"""Transactions: register, list, get, remove, abort; the emergency stop."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Query, Request

from txrobot.shared.models import Transaction, TransactionState

from ._deps import plane_of, require_token
from ._errors import ERROR_RESPONSES
from .schemas import AbortRequest, TransactionRequest

__all__ = ["router"]

router = APIRouter(tags=["transactions"], responses=ERROR_RESPONSES)
_AUTH = [Depends(require_token)]


@router.post("/transactions", response_model=Transaction, status_code=201, dependencies=_AUTH)
async def register_transaction(request: Request, body: TransactionRequest) -> Transaction:
    """Queue a transaction; it starts when its resources are free (or can be taken over)."""
    return await plane_of(request).transactions.register(body.model_dump())


@router.get("/transactions", response_model=list[Transaction], summary="List transactions")
async def list_transactions(
    request: Request,
    state: TransactionState | None = None,
    limit: int = Query(1000, ge=1, le=10_000),
) -> list[Transaction]:
    """Queued, running and recently ended transactions, oldest first (the newest ``limit``)."""
    found = await plane_of(request).transactions.list(state)
    return found[-limit:]


@router.get("/transactions/{transaction_id}", response_model=Transaction, summary="Get a transaction")
async def get_transaction(request: Request, transaction_id: str) -> Transaction:
    """One transaction with its state and, once ended, the reason."""
    return await plane_of(request).transactions.get(transaction_id)


@router.delete("/transactions/{transaction_id}", response_model=Transaction, dependencies=_AUTH)
async def remove_transaction(request: Request, transaction_id: str) -> Transaction:
    """Remove a queued transaction (409 if it is running or ended)."""
    return await plane_of(request).transactions.remove(transaction_id)


@router.post("/transactions/{transaction_id}/abort", response_model=Transaction, dependencies=_AUTH)
async def abort_transaction(
    request: Request, transaction_id: str, body: AbortRequest | None = None
) -> Transaction:
    """Abort a running transaction (409 if it is not running); its leases are freed."""
    reason = (body or AbortRequest()).reason
    return await plane_of(request).transactions.abort(transaction_id, reason)


@router.post(
    "/estop", response_model=Transaction, status_code=201, dependencies=_AUTH, summary="Emergency stop"
)
async def emergency_stop(request: Request) -> Transaction:
    """Stop every robot's base now, above every priority."""
    return await plane_of(request).transactions.emergency_stop()
