"""The LLM service: plain-language requests → choices → twin verdict → execution."""

from .collaborators import Evaluator, Locations, Transactions, Triggers
from .config import LLMServiceConfig
from .exceptions import Busy, InvalidTransition, NoSuchChoice, TwinUnavailable, UnknownRequest
from .records import Attempt, Execution, RequestRecord, RequestState
from .service import LLMService

__all__ = [
    "Attempt",
    "Busy",
    "Evaluator",
    "Execution",
    "InvalidTransition",
    "LLMService",
    "LLMServiceConfig",
    "Locations",
    "NoSuchChoice",
    "RequestRecord",
    "RequestState",
    "Transactions",
    "Triggers",
    "TwinUnavailable",
    "UnknownRequest",
]
