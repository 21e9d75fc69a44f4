"""The backend a run configuration names, and the schema it generates under."""

from __future__ import annotations

import hashlib
import json
from typing import Any

from txrobot.shared.locations import DEFAULT_LOCATIONS

from .. import backends
from ..backends import Backend, LocalModelConfig
from ..vocabulary import response_schema
from .config import RunConfig

__all__ = ["make_backend", "schema_digest", "schema_for"]


def make_backend(config: RunConfig) -> Backend:
    """A new backend for ``config`` (the local model loads on first use)."""
    if config.backend == "openai":
        return backends.make_backend("openai", model=config.model, base_url=config.base_url)
    return backends.make_backend(config.backend, **_local_options(config))


def local_model_config(config: RunConfig) -> LocalModelConfig:
    """The local backend's settings for ``config`` (model, adapter, guide and batch size)."""
    return backends.local_config(**_local_options(config))


def _local_options(config: RunConfig) -> dict[str, Any]:
    # RunConfig.adapter None means the untuned model (the CLI resolves the default adapter itself)
    guide = config.guide if config.guided else None
    return {
        "model": config.model,
        "adapter": config.adapter,
        "guide": guide,
        "max_batch": config.batch,
        "engine": config.engine,
    }


def schema_for(config: RunConfig) -> dict[str, Any] | None:
    """The guided-generation schema, or None for unguided runs.

    The one the chat serves (``llm.choices``): bounded list lengths and named
    locations limited to the map's (the runner's prompt names the default map).
    """
    return response_schema(bounded=True, locations=DEFAULT_LOCATIONS) if config.guided else None


def schema_digest(schema: dict[str, Any] | None) -> str | None:
    """SHA-256 of a guide's schema (canonical JSON), recorded so results of another guide are not mixed."""
    if schema is None:
        return None
    return hashlib.sha256(json.dumps(schema, sort_keys=True, separators=(",", ":")).encode()).hexdigest()
