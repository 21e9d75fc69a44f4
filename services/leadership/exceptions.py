"""Errors of the leader lease.

Hierarchy::

    Unavailable (txrobot.services.exceptions; the gateway answers 503)
    └── LeadershipError               the lease's backend cannot be reached or refuses its set-up
        ├── NotLeader                 a leader-only call (a lease grant) in a process that does not lead
        └── LeaseLost                 a renewal found the lease taken over or expired
"""

from __future__ import annotations

from txrobot.services.exceptions import Unavailable

__all__ = ["LeadershipError", "LeaseLost", "NotLeader"]


class LeadershipError(Unavailable):
    """Base of the leader lease's errors; the context names the lease (``name``) and more."""


class NotLeader(LeadershipError):
    """This process does not hold the leader lease (or its term is over)."""


class LeaseLost(LeadershipError):
    """The leader lease was taken over or expired before it was renewed."""
