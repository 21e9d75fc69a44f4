"""Errors of the services (parameters, resource, transaction, trigger).

Every error carries its context as keyword arguments (kept as attributes and
in :attr:`ServiceError.context`). The gateway maps the three families to HTTP
status codes: :class:`InvalidArgument` 422, :class:`NotFound` 404,
:class:`Conflict` 409. A service that raises has changed nothing.

Hierarchy::

    ServiceError
    ├── InvalidArgument               the request itself is wrong
    │   ├── UnknownResourceKind
    │   ├── UnknownTaskKind
    │   ├── UnknownEventType
    │   ├── InvalidPriority
    │   ├── EmptyTransaction          no task lists, or an empty task list
    │   ├── InvalidParameterValue
    │   └── InvalidTemplate           a trigger's "$event." reference or filter is malformed
    ├── NotFound                      the thing named does not exist
    │   ├── UnknownRobot
    │   ├── UnknownResource
    │   ├── UnknownTransaction
    │   ├── UnknownTrigger
    │   └── UnknownParameter
    └── Conflict                      valid, but not in the current state
        ├── DuplicateId
        ├── ResourceUnavailable       offline, or leased by someone else
        ├── PriorityTooLow            a take-over from an equal or higher priority
        ├── LeaseNotHeld              freeing what the holder does not hold (double free)
        ├── StaleLease                a lease whose epoch was superseded (fencing)
        └── InvalidTransition         a call not allowed in the object's state
    Unavailable                       a dependency cannot serve now (the gateway answers 503)
    TooManyRequests                   a client is over its rate or concurrency limit (429)
"""

from __future__ import annotations

from txrobot.shared.exceptions import TxrobotError

__all__ = [
    "TooManyRequests",
    "Unavailable",
    "Conflict",
    "DuplicateId",
    "EmptyTransaction",
    "InvalidArgument",
    "InvalidParameterValue",
    "InvalidPriority",
    "InvalidTemplate",
    "InvalidTransition",
    "LeaseNotHeld",
    "NotFound",
    "PriorityTooLow",
    "ResourceUnavailable",
    "ServiceError",
    "StaleLease",
    "UnknownEventType",
    "UnknownParameter",
    "UnknownResource",
    "UnknownResourceKind",
    "UnknownRobot",
    "UnknownTaskKind",
    "UnknownTransaction",
    "UnknownTrigger",
]


class ServiceError(TxrobotError):
    """Base of every service error."""


class Unavailable(ServiceError):
    """A dependency (e.g. the language model) cannot serve the request now."""


class TooManyRequests(ServiceError):
    """A client is over its request rate or the service's concurrency limit."""


class InvalidArgument(ServiceError):
    """The request is malformed or names something unsupported."""


class NotFound(ServiceError):
    """The named object does not exist."""


class Conflict(ServiceError):
    """The request is valid but conflicts with the current state."""


class UnknownResourceKind(InvalidArgument):
    """A resource kind missing from the catalogue."""


class UnknownTaskKind(InvalidArgument):
    """A task kind missing from the catalogue."""


class UnknownEventType(InvalidArgument):
    """An event type (or pattern) that matches no known event type."""


class InvalidPriority(InvalidArgument):
    """A priority outside the allowed range."""


class EmptyTransaction(InvalidArgument):
    """A transaction without task lists, or with an empty task list."""


class InvalidParameterValue(InvalidArgument):
    """A parameter value its declaration rejects."""


class InvalidTemplate(InvalidArgument):
    """A malformed trigger filter or ``$event.`` reference."""


class UnknownRobot(NotFound):
    """No robot registered under that id."""


class UnknownResource(NotFound):
    """No resource registered under that id."""


class UnknownTransaction(NotFound):
    """No transaction under that id."""


class UnknownTrigger(NotFound):
    """No trigger under that id."""


class UnknownParameter(NotFound):
    """No parameter declared under that name."""


class DuplicateId(Conflict):
    """An id that is already taken."""


class ResourceUnavailable(Conflict):
    """A resource that is offline, or leased where a free one was required."""


class PriorityTooLow(Conflict):
    """A take-over attempted from an equal or higher priority holder."""


class LeaseNotHeld(Conflict):
    """Freeing a resource the holder does not hold."""


class StaleLease(Conflict):
    """A lease that is no longer current (displaced, freed, or superseded)."""


class InvalidTransition(Conflict):
    """A call that the object's current state does not allow."""
