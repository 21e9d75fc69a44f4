"""Generation backends behind one small interface."""

from ._default_adapter import DEFAULT_ADAPTER, default_adapter
from ._guides import GUIDES
from .base import Backend, GenerationRequest, Message
from .local import Generation, LocalBackend, RunStats
from .local_config import EMBEDDED_GGUF, EMBEDDED_MODEL_DIR, LocalModelConfig, model_location
from .openai_compatible import OpenAICompatibleBackend

__all__ = [
    "DEFAULT_ADAPTER",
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
    "model_location",
]
