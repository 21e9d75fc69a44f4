"""Simulated robots: the Loomo test double (the MuJoCo twin comes later)."""

from .fake_loomo import FakeLoomo, LoomoLimits

__all__ = ["FakeLoomo", "LoomoLimits"]
