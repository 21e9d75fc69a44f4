"""What ``GET /llm`` says: the backend behind the LLM service, its readiness, the service's defaults.

:class:`BackendStatus` is the backend's part, read from the backend in this process
(:func:`backend_status`) or, for one whose generation runs elsewhere (the ``txrobot serve llm``
workers), from its own ``describe()``; :class:`LLMStatus` adds the service's settings.
"""

from __future__ import annotations

from pydantic import BaseModel, Field

from txrobot.llm.backends import Backend, Readiness, model_terms, readiness_of

__all__ = ["BackendStatus", "LLMStatus", "backend_status"]


class BackendStatus(BaseModel):
    """The language model that generates: its name, whether it is loaded and warm, how it constrains."""

    backend: str
    """The backend's class name (``LlamaCppBackend``, ``OpenAICompatibleBackend``...)."""
    loaded: bool | None = None
    """Whether its model is in memory (None: a backend without a local model)."""
    dialect: str | None = Field(
        None, description="OpenAI-compatible servers: how schemas are sent (None: not yet detected)."
    )
    constrained: bool | None = Field(
        None, description="OpenAI-compatible servers: whether the server constrains answers to the schema."
    )
    note: str | None = Field(None, description="Why answers are unconstrained, or when the dialect is known.")
    state: Readiness = Field(
        Readiness.READY,
        description="cold: loads on the first request; warming: loading now, POST /llm/requests answers "
        "503 with Retry-After; ready; failed: the warm-up failed (warm_error says why).",
    )
    warm_seconds: float | None = Field(None, description="How long the warm-up took (or has taken so far).")
    warm_error: str | None = Field(None, description="Why the warm-up failed.")
    terms: str | None = Field(
        None,
        description="What the users served must be told of the model's licence (Gemma: its Notice and "
        "use restrictions; the chat page shows it); None: nothing beyond the project's own.",
    )


class LLMStatus(BackendStatus):
    """The language model behind the service, and the service's defaults."""

    settings: dict
    """The defaults of a request: n, temperature, max_tokens, guided, prompt, fewshot, examples."""


def backend_status(backend: Backend) -> BackendStatus:
    """``backend``'s status as this process sees it (its readiness: :func:`readiness_of`)."""
    structured = getattr(backend, "structured_output", None) or {}
    warm = readiness_of(backend)
    return BackendStatus(
        backend=type(backend).__name__,
        loaded=getattr(backend, "loaded", None),
        dialect=structured.get("dialect"),
        constrained=structured.get("constrained"),
        note=structured.get("note"),
        state=warm.state,
        warm_seconds=None if warm.seconds is None else round(warm.seconds, 3),
        warm_error=warm.error,
        terms=model_terms(getattr(getattr(backend, "config", None), "gguf_file", None)),
    )
