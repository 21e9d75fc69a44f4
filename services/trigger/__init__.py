"""Trigger service: reactive behaviour on events."""

from .service import TriggerAction, TriggerInput, TriggerService

__all__ = ["TriggerAction", "TriggerInput", "TriggerService"]
