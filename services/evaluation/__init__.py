"""Evaluation service: plans run on the MuJoCo digital twin before they run on the robots.

:func:`serve_evaluations` shares the evaluations among worker processes (a
queue group on the bus); :class:`RemoteEvaluator` asks one of them.
"""

from txrobot.shared.verdict import Failure, FailureCode, TraceEntry, Verdict

from .path_length import UNREACHABLE_CM, PathLengthDistance
from .service import (
    EvaluationConfig,
    EvaluationService,
    ResourceSnapshots,
    TransactionChecker,
    TriggerTemplates,
)
from .worker import (
    EVALUATION_GROUP,
    EVALUATION_TOPIC,
    Evaluations,
    RemoteEvaluator,
    WorkerConfig,
    serve_evaluations,
)

__all__ = [
    "ResourceSnapshots",
    "TransactionChecker",
    "TriggerTemplates",
    "EVALUATION_GROUP",
    "EVALUATION_TOPIC",
    "UNREACHABLE_CM",
    "EvaluationConfig",
    "EvaluationService",
    "Evaluations",
    "Failure",
    "FailureCode",
    "PathLengthDistance",
    "RemoteEvaluator",
    "TraceEntry",
    "Verdict",
    "WorkerConfig",
    "serve_evaluations",
]
