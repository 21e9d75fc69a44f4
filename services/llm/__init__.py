"""The LLM service: plain-language requests → choices → twin verdict → execution."""

from .collaborators import Evaluator, Locations, Transactions, Triggers
from .config import LLMServiceConfig
from .exceptions import Busy, InvalidTransition, NoSuchChoice, TwinUnavailable, UnknownRequest
from .records import Attempt, Execution, RequestRecord, RequestState
from .service import LLMService
from .status import BackendStatus, LLMStatus, backend_status

__all__ = [
    "Attempt",
    "BackendStatus",
    "Busy",
    "Evaluator",
    "Execution",
    "InvalidTransition",
    "LLMService",
    "LLMServiceConfig",
    "LLMStatus",
    "Locations",
    "NoSuchChoice",
    "RequestRecord",
    "RequestState",
    "Transactions",
    "Triggers",
    "TwinUnavailable",
    "UnknownRequest",
    "backend_status",
]
