"""Request dependencies: the control plane and the caller.

Who may call what is decided once, by :class:`~._limits.TokenGate` from the role table in
``_roles.py``, before a route runs; the routes only read the outcome.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from fastapi import HTTPException, Request

from ._auth import Principal

if TYPE_CHECKING:
    from .plane import PlaneView

__all__ = ["plane_of", "principal_of", "require_token", "rate_key"]


def plane_of(request: Request) -> PlaneView:
    """The control plane the app serves (in this process or, as a ``RemotePlane``, in another)."""
    return request.app.state.plane


def principal_of(request: Request) -> Principal | None:
    """The caller's token (id and role) as the gate identified it; None for an open call without one."""
    return getattr(request.state, "principal", None)


def rate_key(request: Request) -> str:
    """The key a per-token rate limit counts on: the token's id."""
    principal = principal_of(request)
    return principal.id if principal is not None else ""


def require_token(request: Request) -> None:
    """401 unless the gate identified a token (the role itself comes from the table in ``_roles.py``)."""
    if principal_of(request) is None:
        raise HTTPException(401, "a valid bearer token is required", headers={"WWW-Authenticate": "Bearer"})
