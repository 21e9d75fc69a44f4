"""Why a plan fails on the twin: the machine-readable codes robot nodes and the evaluation report."""

from __future__ import annotations

from enum import StrEnum

__all__ = ["FailureCode"]


class FailureCode(StrEnum):
    """Machine-readable reason a plan fails on the twin."""

    UNKNOWN_LOCATION = "unknown_location"
    UNREACHABLE = "unreachable"
    OUTSIDE_MAP = "outside_map"
    COLLISION = "collision"
    TIMEOUT = "timeout"
    RESOURCE_UNAVAILABLE = "resource_unavailable"
    INVALID_PARAMETER = "invalid_parameter"
    UNKNOWN_TASK = "unknown_task"
    BAD_USER_RESPONSE = "bad_user_response"
    NODE_ERROR = "node_error"
