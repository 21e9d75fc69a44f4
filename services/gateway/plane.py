"""What the gateway serves: a :class:`PlaneView` of the control plane.

:class:`~txrobot.system.ControlPlane` (everything in this process) and
:class:`~txrobot.services.remote.RemotePlane` (the services in another process, over the bus) both
satisfy it; the routes only await what it offers, so they cannot tell the two apart.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

from txrobot.services.remote import ChatApi, LanguageApi, ServedPlane
from txrobot.shared.bus import Bus
from txrobot.shared.catalogue import Catalogue

if TYPE_CHECKING:
    from txrobot.services.eventlog import EventHistory

__all__ = ["PlaneView", "RobotPort"]


class RobotPort(Protocol):
    """The Thrift robot port, as ``/health`` reports it."""

    @property
    def port(self) -> int: ...


class PlaneView(ServedPlane, Protocol):
    """The services and the awaitable reads (map locations, poses, reachability), the bus, the rest."""

    @property
    def bus(self) -> Bus: ...

    @property
    def catalogue(self) -> Catalogue: ...

    @property
    def events(self) -> EventHistory | None:
        """The event log (None: live events only, no ``after=`` resume, no ``GET /events``)."""
        ...

    @property
    def llm(self) -> LanguageApi | None:
        """The LLM service, awaited (:class:`~txrobot.services.llm.LLMService` or its proxy)."""
        ...

    @property
    def chat(self) -> ChatApi | None:
        """The chat, awaited (:class:`~txrobot.services.chat.ChatService` or its proxy)."""
        ...

    @property
    def bridge(self) -> RobotPort | None: ...
