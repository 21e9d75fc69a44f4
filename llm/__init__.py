"""The LLM interface: the instruction vocabulary and the evaluation metric (more with the LLM issue)."""

from .metric import (
    instruction_similarity,
    list_compatibility,
    list_similarity,
    response_similarity,
    score,
    sequence_similarity,
)
from .vocabulary import Response, response_schema

__all__ = [
    "Response",
    "instruction_similarity",
    "list_compatibility",
    "list_similarity",
    "response_similarity",
    "response_schema",
    "score",
    "sequence_similarity",
]
