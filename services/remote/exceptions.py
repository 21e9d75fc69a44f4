"""Errors of remote service calls (services in other processes, over the bus).

A service error raised by the remote method crosses as an error of the same class with the same
message and context (so the gateway maps it to the same HTTP status); these are the errors of the
call itself. Both are service errors, mapped by the gateway like any other.

Hierarchy::

    ServiceError                     txrobot.services.exceptions
    ├── Unavailable
    │   ├── ServiceUnreachable       no server answered within the call's timeout (none runs,
    │   │                            a standby has not taken over yet, the bus is down)
    │   └── RemoteFailure            the remote method failed unexpectedly (its log has the details)
    └── InvalidArgument
        └── BadRemoteCall            arguments or a result that do not fit the method's types,
                                     or a method the server does not serve
"""

from __future__ import annotations

from txrobot.services.exceptions import InvalidArgument, Unavailable

__all__ = ["BadRemoteCall", "RemoteFailure", "ServiceUnreachable"]


class ServiceUnreachable(Unavailable):
    """No server of the service answered the call in time."""


class RemoteFailure(Unavailable):
    """The remote method raised something other than a service error."""


class BadRemoteCall(InvalidArgument):
    """A call or answer that does not fit the served method's signature."""
