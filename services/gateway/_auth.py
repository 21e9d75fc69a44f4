"""The bearer token: configured, or generated once and kept in the state folder."""

from __future__ import annotations

import os
import secrets
from pathlib import Path

__all__ = ["TOKEN_FILE", "resolve_token", "token_matches"]

TOKEN_FILE = "token"


def resolve_token(configured: str | None, state_dir: Path) -> tuple[str, bool]:
    """The token to require, and whether it was generated just now."""
    if configured:
        return configured, False
    path = state_dir / TOKEN_FILE
    if path.is_file():
        stored = path.read_text().strip()
        if stored:
            return stored, False
    token = secrets.token_urlsafe(32)
    state_dir.mkdir(parents=True, exist_ok=True)
    descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(descriptor, "w") as handle:
        handle.write(token + "\n")
    return token, True


def token_matches(header: str | None, token: str) -> bool:
    """Whether an ``Authorization`` header (or a bare token) carries ``token``."""
    if not header:
        return False
    scheme, _, value = header.partition(" ")
    candidate = value if scheme.lower() == "bearer" else header
    return secrets.compare_digest(candidate.strip().encode(), token.encode())
