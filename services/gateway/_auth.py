"""API tokens with roles: configured (environment, a file), generated once, or created over the API.

Every token has a :class:`Role`. The store keeps only SHA-256 digests and
compares a presented token against every one of them with
:func:`hmac.compare_digest`, so neither the match nor its position leaks
through timing. Tokens created over the API are persisted as digests in
``$TXROBOT_STATE_DIR/tokens.json`` (mode 0600); the generated first token is
kept in plain text in ``$TXROBOT_STATE_DIR/token`` (the CLI and the login link
read it) and is an admin token.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import json
import os
import re
import secrets
import time
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from txrobot.services.exceptions import Conflict, NotFound, TooManyRequests

__all__ = [
    "TOKEN_FILE",
    "TOKENS_STATE_FILE",
    "Principal",
    "Role",
    "TokenFileError",
    "TokenRecord",
    "TokenStore",
    "bearer_of",
    "load_tokens",
    "resolve_token",
]

TOKEN_FILE = "token"
TOKENS_STATE_FILE = "tokens.json"
MAX_TOKENS = 1000
_ID = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


class Role(enum.StrEnum):
    """What a token may do; each role includes the ones before it."""

    VIEWER = "viewer"
    """Reads and the event websocket."""
    OPERATOR = "operator"
    """Requests, choices, transactions, triggers, events, the emergency stop, the chat."""
    ADMIN = "admin"
    """Parameters, robot credentials, tokens: everything."""

    @property
    def rank(self) -> int:
        return list(Role).index(self)

    def allows(self, needed: Role) -> bool:
        """Whether this role may do what ``needed`` may."""
        return self.rank >= needed.rank


class UnknownToken(NotFound):
    """No token with that id."""


class TokenNotRevocable(Conflict):
    """A configured or generated token: change the configuration instead."""


class TokenFileError(ValueError):
    """The tokens file (``TXROBOT_TOKENS``) cannot be read or is malformed."""


@dataclass(frozen=True)
class TokenRecord:
    """One token as the store knows it: never the secret, only its digest."""

    id: str
    role: Role
    digest: bytes
    source: str
    """``environment`` (TXROBOT_TOKEN), ``file`` (TXROBOT_TOKENS), ``generated`` or ``api``."""
    label: str = ""
    created_at: float = 0.0
    """Wall-clock seconds since the epoch."""


@dataclass(frozen=True)
class Principal:
    """Who made a request: the token's id and role."""

    id: str
    role: Role


def _digest(token: str) -> bytes:
    return hashlib.sha256(token.encode("utf-8", "surrogatepass")).digest()


def bearer_of(header: str | None) -> str:
    """The token of an ``Authorization`` header (``Bearer TOKEN``, any case, or a bare token)."""
    if not header:
        return ""
    scheme, _, value = header.partition(" ")
    return (value if scheme.lower() == "bearer" else header).strip()


class TokenStore:
    """Every valid token, by digest; API-created ones persisted to ``persist`` (a JSON file)."""

    def __init__(self, records: Iterable[TokenRecord] = (), persist: Path | None = None) -> None:
        self._records: dict[str, TokenRecord] = {}
        self._persist = persist
        for record in records:
            if record.id in self._records:
                raise TokenFileError(f"token id {record.id!r} is configured twice")
            self._records[record.id] = record

    @classmethod
    def single(cls, token: str, role: Role = Role.ADMIN) -> TokenStore:
        """A store holding one configured token."""
        return cls([TokenRecord("environment", role, _digest(token), "environment")])

    def identify(self, presented: str) -> Principal | None:
        """The principal of a presented token, or None; compares against every token in constant time."""
        if not presented:
            return None
        digest, found = _digest(presented), None
        for record in list(self._records.values()):
            if hmac.compare_digest(digest, record.digest):
                found = record
        return Principal(found.id, found.role) if found is not None else None

    def valid(self, token_id: str) -> bool:
        """Whether the token with this id is still valid (not revoked)."""
        return token_id in self._records

    def list(self) -> list[TokenRecord]:
        """Every token, oldest first (API-created ones after the configured ones)."""
        return list(self._records.values())

    def create(self, role: Role, label: str = "") -> tuple[TokenRecord, str]:
        """A new token with ``role``; returns its record and the secret (shown this once)."""
        if len(self._records) >= MAX_TOKENS:
            raise TooManyRequests(f"at most {MAX_TOKENS} tokens; revoke some first")
        secret = secrets.token_urlsafe(32)
        record = TokenRecord(
            f"tok-{secrets.token_hex(6)}", role, _digest(secret), "api", label, round(time.time(), 3)
        )
        self._records[record.id] = record
        self._save()
        return record, secret

    def revoke(self, token_id: str) -> TokenRecord:
        """Forget an API-created token; configured and generated ones are changed where they are kept."""
        record = self._records.get(token_id)
        if record is None:
            raise UnknownToken(f"no token {token_id!r}", field="token_id")
        if record.source != "api":
            raise TokenNotRevocable(
                f"token {token_id!r} comes from the {record.source} configuration; change it there",
                field="token_id",
            )
        del self._records[token_id]
        self._save()
        return record

    def _save(self) -> None:
        if self._persist is None:
            return
        rows = [
            {"id": r.id, "role": r.role.value, "sha256": r.digest.hex(), "label": r.label,
             "created_at": r.created_at}
            for r in self._records.values()
            if r.source == "api"
        ]
        _write_private(self._persist, json.dumps({"tokens": rows}, indent=1) + "\n")


class _Entry(BaseModel):
    """A token in the tokens file: its id, role and either the token or its SHA-256 (hex)."""

    model_config = ConfigDict(extra="forbid")

    id: str = Field(pattern=_ID.pattern)
    role: Role
    token: str | None = Field(None, min_length=16)
    sha256: str | None = Field(None, pattern=r"^[0-9a-fA-F]{64}$")
    label: str = Field("", max_length=200)
    created_at: float = 0.0

    @model_validator(mode="after")
    def _one_secret(self) -> _Entry:
        if (self.token is None) == (self.sha256 is None):
            raise ValueError("give exactly one of 'token' and 'sha256'")
        return self

    def record(self, source: str) -> TokenRecord:
        digest = bytes.fromhex(self.sha256) if self.sha256 else _digest(self.token or "")
        return TokenRecord(self.id, self.role, digest, source, self.label, self.created_at)


def _read_entries(path: Path) -> list[_Entry]:
    try:
        text = path.read_text(encoding="utf-8")
        data: Any = tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise TokenFileError(f"cannot read the tokens file {path}: {exc}") from exc
    rows = data.get("tokens") if isinstance(data, dict) else data
    if not isinstance(rows, list):
        raise TokenFileError(f"{path}: expected a list of tokens, or an object with a 'tokens' list")
    try:
        return [_Entry.model_validate(row) for row in rows]
    except ValidationError as exc:
        error = exc.errors()[0]
        where = ".".join(str(p) for p in error["loc"])
        raise TokenFileError(f"{path}: {where}: {error['msg']}") from exc


def resolve_token(configured: str | None, state_dir: Path) -> tuple[str, bool]:
    """The admin token: ``configured``, else the one kept in the state folder, else a new one.

    Returns the token and whether it was generated just now.
    """
    if configured:
        return configured, False
    path = state_dir / TOKEN_FILE
    if path.is_file():
        stored = path.read_text().strip()
        if stored:
            return stored, False
    token = secrets.token_urlsafe(32)
    _write_private(path, token + "\n")
    return token, True


def load_tokens(
    configured: str | None, tokens_file: Path | None, state_dir: Path
) -> tuple[TokenStore, str | None, bool]:
    """The store, the admin token to print in a login link (or None) and whether it was generated.

    ``configured`` (TXROBOT_TOKEN) is an admin token; ``tokens_file`` (TXROBOT_TOKENS) adds tokens
    with roles; with neither, the first start generates an admin token. API-created tokens are
    read back from the state folder.
    """
    records: list[TokenRecord] = []
    admin, generated = None, False
    if configured or tokens_file is None:
        admin, generated = resolve_token(configured, state_dir)
        source = "environment" if configured else "generated"
        records.append(TokenRecord(source, Role.ADMIN, _digest(admin), source))
    if tokens_file is not None:
        records += [entry.record("file") for entry in _read_entries(tokens_file)]
    persisted = state_dir / TOKENS_STATE_FILE
    if persisted.is_file():
        records += [entry.record("api") for entry in _read_entries(persisted)]
    return TokenStore(records, persist=persisted), admin, generated


def _write_private(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(descriptor, "w") as handle:
        handle.write(text)

