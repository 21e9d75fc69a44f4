"""Errors of the evaluation runner.

Every error keeps its keyword arguments as attributes (``path``, ``field`` ...),
so callers and tests can tell what went wrong without parsing the message.

Hierarchy::

    RunnerError            base of every runner error (a ValueError)
    ├── ResultFileError    a result file that cannot be read: missing, not JSON, not a result file
    ├── ConfigMismatch     resuming into a file written by a different run configuration; ``differences``
    ├── SelectionError     a subset filter that names an unknown category, subcategory or item id
    └── GenerationFailed   the backend failed mid-run; what was done before is kept in the file
"""

from __future__ import annotations

from txrobot.shared.exceptions import TxrobotError

__all__ = ["ConfigMismatch", "GenerationFailed", "ResultFileError", "RunnerError", "SelectionError"]


class RunnerError(TxrobotError, ValueError):
    """Base of the runner's errors; keyword arguments are kept as attributes."""


class ResultFileError(RunnerError):
    """A result file that is missing, unreadable, not JSON or not in the result format."""


class ConfigMismatch(RunnerError):
    """The output file holds results of another configuration (``differences``: field -> (file, now))."""


class SelectionError(RunnerError):
    """A category, subcategory or id filter that matches nothing known."""


class GenerationFailed(RunnerError):
    """The backend raised; ``done`` results were saved before it did."""
