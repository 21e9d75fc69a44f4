"""Generation backends behind one small interface."""

from .base import Backend, Message
from .openai_compatible import OpenAICompatibleBackend

__all__ = ["Backend", "Message", "OpenAICompatibleBackend"]
