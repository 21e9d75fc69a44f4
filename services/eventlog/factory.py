"""Choosing the event log for a bus: numbered by this process, or by the NATS server's stream."""

from __future__ import annotations

import sys

from txrobot.shared.bus import Bus, InProcessBus
from txrobot.shared.store import Store

from .log import EventLog, EventLogConfig
from .stream import StreamEventLog

__all__ = ["event_log_for"]


def event_log_for(
    store: Store, bus: Bus, config: EventLogConfig | None = None
) -> EventLog | StreamEventLog | None:
    """The event log of what this process publishes on ``bus`` (wrap ``bus`` in a ``LoggedBus`` with it).

    * :class:`InProcessBus`: an :class:`EventLog` in ``store``, ids = the bus's sequence numbers
      (one publishing process; unchanged);
    * :class:`~txrobot.shared.bus.nats.NatsBus`: a :class:`StreamEventLog`, ids = the sequence of the
      log's JetStream stream, one history for every process on that bus and prefix (``store``
      keeps nothing of it);
    * any other bus: ``None`` (live events only).
    """
    if isinstance(bus, InProcessBus):
        return EventLog(store, bus, config)
    nats = sys.modules.get("txrobot.shared.bus.nats")  # not loaded: the bus cannot be a NatsBus
    if nats is not None and isinstance(bus, nats.NatsBus):
        return StreamEventLog(bus, config)
    return None
