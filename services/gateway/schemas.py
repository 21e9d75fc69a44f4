"""Request and response bodies of the HTTP API.

Domain bodies are derived from the IDL (:mod:`txrobot.shared.models`); the
request variants leave out the fields the server sets. The few models here
that are not domain types are envelopes (errors, parameter values).
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from txrobot.shared._derive import input_model
from txrobot.shared.models import Event, Transaction, Trigger

__all__ = [
    "AbortRequest",
    "ErrorBody",
    "ErrorDetail",
    "EventPage",
    "EventRequest",
    "LoggedEventView",
    "Health",
    "ParameterValue",
    "TransactionRequest",
    "TriggerRequest",
]

_DRIVE_AND_GREET = {
    "priority": 5,
    "label": "greet in the kitchen",
    "task_lists": [
        {
            "tasks": [
                {"kind": "LoomoDrive", "parameters": {"location": "kitchen"}},
                {"kind": "LoomoTalk", "parameters": {"text": "Hello, dinner is ready."}},
            ]
        }
    ],
    "attributes": {"distance": ""},
}

TransactionRequest = input_model(
    Transaction,
    ("state", "reason", "leased", "created_at", "ended_at"),
    name="TransactionRequest",
    examples=[_DRIVE_AND_GREET],
)

TriggerRequest = input_model(
    Trigger,
    ("fired",),
    name="TriggerRequest",
    examples=[
        {
            "label": "greet",
            "event_type": "PersonDetected",
            "mode": "permanent",
            "skip_while_active": True,
            "transaction": {
                "priority": 2,
                "task_lists": [{"tasks": [{"kind": "LoomoTalk", "parameters": {"text": "Hello!"}}]}],
            },
        }
    ],
)

EventRequest = input_model(
    Event,
    ("source", "seq", "timestamp", "reply_to"),
    name="EventRequest",
    examples=[{"type": "PersonFall", "payload": {"x_cm": 700.0, "y_cm": 300.0}}],
)


class LoggedEventView(BaseModel):
    """One entry of the event log."""

    id: int = Field(description="The event's id: its bus sequence number, never reused")
    type: str
    payload: dict[str, Any]
    source: str
    timestamp: float = Field(description="Wall-clock seconds since the epoch when it was published")

    @classmethod
    def of(cls, event: Any) -> LoggedEventView:
        return cls(
            id=event.id,
            type=event.type,
            payload=event.payload,
            source=event.source,
            timestamp=event.timestamp,
        )


class EventPage(BaseModel):
    """A page of the event log."""

    events: list[LoggedEventView]
    last_id: int = Field(description="The id of the newest event published (a page ends at or below it)")
    oldest_id: int = Field(description="The oldest id still kept (0: the log is empty)")


class ParameterValue(BaseModel):
    """A parameter's value."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"value": 3.0}]})

    name: str = ""
    """The parameter (filled in by the server on reads)."""
    value: Any
    """Any JSON value the parameter's declaration accepts."""


class AbortRequest(BaseModel):
    """Why a transaction is aborted."""

    model_config = ConfigDict(extra="forbid")

    reason: str = Field(default="aborted on request", max_length=200)
    """Free text kept on the transaction."""


class ErrorDetail(BaseModel):
    """What was wrong with a request."""

    type: str
    """Error class, e.g. InvalidPriority, UnknownTransaction, ValidationError."""
    message: str
    """A sentence saying what is wrong."""
    field: str | None = None
    """The offending field, where one is to blame (dotted path)."""
    details: list[dict[str, Any]] = []
    """Every validation problem, for ValidationError."""


class ErrorBody(BaseModel):
    """The body of every 4xx and 5xx response."""

    error: ErrorDetail


class Health(BaseModel):
    """Liveness and a summary."""

    status: str
    version: str
    robots: int
    robot_port: int
    llm: str | None = Field(
        None, description="The language model's readiness (cold, warming, ready, failed); null: none."
    )
