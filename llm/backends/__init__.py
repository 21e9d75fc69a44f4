"""Generation backends behind one small interface.

The names are imported on first use, so that importing the interface
(:mod:`.base`) loads neither torch nor transformers: only the backend that
is used pulls its libraries in (the llama.cpp engine never imports torch).
"""

from typing import TYPE_CHECKING

from txrobot.shared._lazy import lazy_exports

if TYPE_CHECKING:
    from ._default_adapter import DEFAULT_ADAPTER, adapter_prompt, default_adapter
    from ._guides import GUIDES
    from ._named_models import DEFAULT_MODEL_NAME, NAMED_MODELS, committed_adapter, model_terms
    from ._readiness import Readiness, WarmUp, readiness_of, warm_backend
    from ._results import Generation, RunStats
    from .base import Backend, GenerationRequest, Message
    from .factory import BACKENDS, DEFAULT_ADAPTER_CHOICE, ENGINES, default_engine, local_config, make_backend
    from .llamacpp import LlamaCppBackend
    from .local import LocalBackend
    from .local_config import EMBEDDED_GGUF, EMBEDDED_MODEL_DIR, LocalModelConfig, model_location
    from .openai_compatible import OpenAICompatibleBackend

__all__ = [
    "BACKENDS",
    "DEFAULT_ADAPTER",
    "DEFAULT_ADAPTER_CHOICE",
    "DEFAULT_MODEL_NAME",
    "EMBEDDED_GGUF",
    "EMBEDDED_MODEL_DIR",
    "ENGINES",
    "GUIDES",
    "Backend",
    "Generation",
    "GenerationRequest",
    "LlamaCppBackend",
    "LocalBackend",
    "LocalModelConfig",
    "Message",
    "NAMED_MODELS",
    "OpenAICompatibleBackend",
    "Readiness",
    "RunStats",
    "WarmUp",
    "adapter_prompt",
    "committed_adapter",
    "default_adapter",
    "default_engine",
    "local_config",
    "make_backend",
    "model_location",
    "model_terms",
    "readiness_of",
    "warm_backend",
]

lazy_exports(
    __name__,
    {
        "._default_adapter": ("DEFAULT_ADAPTER", "adapter_prompt", "default_adapter"),
        "._guides": ("GUIDES",),
        "._named_models": ("DEFAULT_MODEL_NAME", "NAMED_MODELS", "committed_adapter", "model_terms"),
        "._readiness": ("Readiness", "WarmUp", "readiness_of", "warm_backend"),
        ".base": ("Backend", "GenerationRequest", "Message"),
        "._results": ("Generation", "RunStats"),
        ".factory": (
            "BACKENDS",
            "DEFAULT_ADAPTER_CHOICE",
            "ENGINES",
            "default_engine",
            "local_config",
            "make_backend",
        ),
        ".llamacpp": ("LlamaCppBackend",),
        ".local": ("LocalBackend",),
        ".local_config": ("EMBEDDED_GGUF", "EMBEDDED_MODEL_DIR", "LocalModelConfig", "model_location"),
        ".openai_compatible": ("OpenAICompatibleBackend",),
    },
)
