"""Errors of the LLM service.

Hierarchy (under :mod:`txrobot.services.exceptions`)::

    NotFound
    └── UnknownRequest         no user request with that id (or it expired)
    Conflict
    └── InvalidTransition      e.g. choosing before the choices are ready, or twice
        └── NoSuchChoice       the request has no choice with that index
    Unavailable
    └── TwinUnavailable        the twin broke while evaluating a chosen plan; nothing was registered
    TooManyRequests
    └── Busy                   too many requests are being generated already
"""

from __future__ import annotations

from txrobot.services.exceptions import Conflict, InvalidTransition, NotFound, TooManyRequests, Unavailable

__all__ = ["Busy", "TwinUnavailable", "InvalidTransition", "NoSuchChoice", "UnknownRequest"]


class UnknownRequest(NotFound):
    """No user request has this id."""


class NoSuchChoice(Conflict):
    """The request has no choice with this index."""


class TwinUnavailable(Unavailable):
    """The twin could not evaluate a chosen plan (it broke, not the plan); nothing was registered."""


class Busy(TooManyRequests):
    """The generation queue is full; try again later."""
