"""The LLM interface: the instruction vocabulary (more arrives with the LLM issue)."""

from .vocabulary import Response, response_schema

__all__ = ["Response", "response_schema"]
