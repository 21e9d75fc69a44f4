"""Generation backends behind one small interface.

The names are imported on first use, so that importing the interface
(:mod:`.base`) loads neither torch nor transformers: only the backend that
is used pulls its libraries in.
"""

from typing import TYPE_CHECKING

from txrobot.shared._lazy import lazy_exports

if TYPE_CHECKING:
    from ._default_adapter import DEFAULT_ADAPTER, default_adapter
    from ._guides import GUIDES
    from .base import Backend, GenerationRequest, Message
    from .factory import BACKENDS, DEFAULT_ADAPTER_CHOICE, local_config, make_backend
    from .local import Generation, LocalBackend, RunStats
    from .local_config import EMBEDDED_GGUF, EMBEDDED_MODEL_DIR, LocalModelConfig, model_location
    from .openai_compatible import OpenAICompatibleBackend

__all__ = [
    "BACKENDS",
    "DEFAULT_ADAPTER",
    "DEFAULT_ADAPTER_CHOICE",
    "EMBEDDED_GGUF",
    "EMBEDDED_MODEL_DIR",
    "GUIDES",
    "Backend",
    "Generation",
    "GenerationRequest",
    "LocalBackend",
    "LocalModelConfig",
    "Message",
    "OpenAICompatibleBackend",
    "RunStats",
    "default_adapter",
    "local_config",
    "make_backend",
    "model_location",
]

lazy_exports(
    __name__,
    {
        "._default_adapter": ("DEFAULT_ADAPTER", "default_adapter"),
        "._guides": ("GUIDES",),
        ".base": ("Backend", "GenerationRequest", "Message"),
        ".factory": ("BACKENDS", "DEFAULT_ADAPTER_CHOICE", "local_config", "make_backend"),
        ".local": ("Generation", "LocalBackend", "RunStats"),
        ".local_config": ("EMBEDDED_GGUF", "EMBEDDED_MODEL_DIR", "LocalModelConfig", "model_location"),
        ".openai_compatible": ("OpenAICompatibleBackend",),
    },
)
