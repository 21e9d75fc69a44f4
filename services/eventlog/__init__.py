"""The event log: every event with a durable id, paged over REST and replayed to resuming websockets."""

from ._logged_bus import LoggedBus
from .log import UNLOGGED, EventLog, EventLogConfig

__all__ = ["UNLOGGED", "EventLog", "EventLogConfig", "LoggedBus"]
