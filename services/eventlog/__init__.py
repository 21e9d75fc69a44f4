"""The event log: every event with a durable id, paged over REST and replayed to resuming websockets.

:class:`EventLog` numbers the events of one process and keeps them in the store;
:class:`StreamEventLog` lets a NATS JetStream stream number and keep them for
every process on the bus; :func:`event_log_for` picks one for a bus.
"""

from ._logged_bus import LoggedBus
from .factory import event_log_for
from .history import EventHistory
from .log import UNLOGGED, EventLog, EventLogConfig
from .stream import StreamEventLog

__all__ = [
    "UNLOGGED",
    "EventHistory",
    "EventLog",
    "EventLogConfig",
    "LoggedBus",
    "StreamEventLog",
    "event_log_for",
]
