"""Evaluation service: plans run on the MuJoCo digital twin before they run on the robots."""

from txrobot.shared.verdict import Failure, FailureCode, TraceEntry, Verdict

from .path_length import UNREACHABLE_CM, PathLengthDistance
from .service import EvaluationConfig, EvaluationService

__all__ = [
    "UNREACHABLE_CM",
    "EvaluationConfig",
    "EvaluationService",
    "Failure",
    "FailureCode",
    "PathLengthDistance",
    "TraceEntry",
    "Verdict",
]
