"""Code shared by the services, the robot nodes, the twin and the client."""

from .exceptions import TxrobotError

__all__ = ["TxrobotError"]
