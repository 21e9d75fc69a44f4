"""Trigger service: reactive behaviour on events."""

from .service import TriggerAction, TriggerService

__all__ = ["TriggerAction", "TriggerService"]
