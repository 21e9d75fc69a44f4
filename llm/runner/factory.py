"""The backend a run configuration names, and the schema it generates under."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

from txrobot.services.parameters import DEFAULT_LOCATIONS

from ..backends import Backend, LocalBackend, LocalModelConfig, OpenAICompatibleBackend, model_location
from ..vocabulary import response_schema
from .config import RunConfig

__all__ = ["make_backend", "schema_digest", "schema_for"]


def make_backend(config: RunConfig) -> Backend:
    """A new backend for ``config`` (the local model loads on first use)."""
    if config.backend == "openai":
        assert config.base_url and config.model  # RunConfig checks both
        return OpenAICompatibleBackend(
            config.base_url, config.model, api_key=os.environ.get("OPENAI_API_KEY")
        )
    return LocalBackend(local_model_config(config))


def local_model_config(config: RunConfig) -> LocalModelConfig:
    """The local backend's settings: model, adapter, guide and batch size from ``config``."""
    options: dict[str, Any] = {
        "guide": config.guide if config.guided else None,
        "max_batch": config.batch,
        "adapter": Path(config.adapter) if config.adapter else None,
    }
    if config.model:
        options.update(model_location(config.model))
    return LocalModelConfig(**options)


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
