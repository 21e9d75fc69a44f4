"""Request dependencies: the control plane and the bearer token check."""

from __future__ import annotations

from typing import TYPE_CHECKING

from fastapi import HTTPException, Request

from ._auth import token_matches

if TYPE_CHECKING:
    from txrobot.system import ControlPlane

__all__ = ["plane_of", "require_token"]


def plane_of(request: Request) -> ControlPlane:
    """The control plane the app serves."""
    return request.app.state.plane


def require_token(request: Request) -> None:
    """401 unless the request carries the bearer token."""
    if not token_matches(request.headers.get("authorization"), request.app.state.token):
        raise HTTPException(401, "a valid bearer token is required", headers={"WWW-Authenticate": "Bearer"})
