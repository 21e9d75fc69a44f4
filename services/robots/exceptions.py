"""Errors of the robot port (the Thrift ``RobotGateway``).

Each is answered to the node as ``ProtocolError{kind=<class name>, message}``;
a refused call changed nothing. The robot port also answers the services'
own errors (:mod:`txrobot.services.exceptions`) by their class names.

Hierarchy::

    ServiceError                      txrobot.services.exceptions
    ├── RobotPortError
    │   ├── Unauthenticated           no valid secret on this connection yet
    │   └── Forbidden                 the connection speaks for another robot
    └── NotFound
        └── UnknownRun                a result or progress for a run this robot was not given,
                                      or a second result of one
"""

from __future__ import annotations

from txrobot.services.exceptions import NotFound, ServiceError

__all__ = ["Forbidden", "RobotPortError", "Unauthenticated", "UnknownRun"]


class RobotPortError(ServiceError):
    """Base of the robot port's own refusals."""


class Unauthenticated(RobotPortError):
    """The connection has not registered or authenticated with a valid secret."""


class Forbidden(RobotPortError):
    """The connection is bound to another robot than the one the call names."""


class UnknownRun(NotFound):
    """A run the robot's session did not start, or one already reported."""
