"""The evaluation runner (issue 6): a backend over the evaluation set, results, reports, comparisons.

:func:`run_evaluation` writes a resumable JSON result file as results arrive;
:func:`summarize` aggregates parsability and mean score per category and
subcategory; :func:`write_report` renders markdown or HTML with bar charts
like the thesis' figures 5.3-5.6; :func:`compare_results` shows the
difference per category between two runs and :func:`compare_answers` item by
item. How to use it: docs/evaluation-runner.md.
"""

from .aggregate import Group, Summary, summarize
from .compare import (
    AnswerCheck,
    AnswerDifference,
    Comparison,
    compare_answers,
    compare_results,
    format_answer_check,
    format_comparison,
)
from .config import BACKENDS, IDENTITY_FIELDS, RunConfig
from .exceptions import ConfigMismatch, GenerationFailed, ResultFileError, RunnerError, SelectionError
from .factory import local_model_config, make_backend, schema_digest, schema_for
from .report import write_report
from .results import FORMAT, VERSION, ItemResult, ResultFile, load_results
from .runner import open_result_file, run_evaluation
from .scoring import evaluate_answer
from .selection import evalset_digest, select_items

__all__ = [
    "BACKENDS",
    "FORMAT",
    "IDENTITY_FIELDS",
    "VERSION",
    "AnswerCheck",
    "AnswerDifference",
    "Comparison",
    "ConfigMismatch",
    "GenerationFailed",
    "Group",
    "ItemResult",
    "ResultFile",
    "ResultFileError",
    "RunConfig",
    "RunnerError",
    "SelectionError",
    "Summary",
    "compare_answers",
    "compare_results",
    "evalset_digest",
    "evaluate_answer",
    "format_answer_check",
    "format_comparison",
    "load_results",
    "local_model_config",
    "make_backend",
    "open_result_file",
    "run_evaluation",
    "schema_digest",
    "schema_for",
    "select_items",
    "summarize",
    "write_report",
]
