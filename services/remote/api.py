"""What a service offers to callers in other processes: one Protocol per served service.

Each Protocol names the async methods served on ``rpc.<service>.<method>`` and their types; the
server validates the arguments against these hints and the proxies validate the results against
them (each once, at its side of the bus). They are the remote part of the real services'
signatures: the real service satisfies its Protocol as it is (``tests/test_remote_rpc.py`` checks
the parameter names), with one narrowing: ``register`` takes JSON data only, never a
:class:`~txrobot.services.checked.Checked` value (a seal of one process's service object).
"""

from __future__ import annotations

from typing import Any, Protocol

from txrobot.llm.backends import GenerationRequest, Message
from txrobot.llm.choices import ChoiceSettings
from txrobot.services.chat import ChatSessionView
from txrobot.services.llm import Execution, RequestRecord
from txrobot.services.llm.status import BackendStatus, LLMStatus
from txrobot.shared.models import Lease, Resource, RobotPose, Transaction, TransactionState, Trigger

__all__ = [
    "LEADING_TOPIC",
    "SERVICES",
    "ChatApi",
    "GenerationApi",
    "LanguageApi",
    "ParametersApi",
    "PlaneReadsApi",
    "ResourcesApi",
    "RobotsApi",
    "TransactionsApi",
    "TriggersApi",
]


class TransactionsApi(Protocol):
    """The transaction service, as served: register, read, remove, abort, emergency stop."""

    async def register(self, data: dict[str, Any]) -> Transaction:
        """Validate and queue a transaction."""
        ...

    async def list(self, state: TransactionState | None = None) -> list[Transaction]:
        """Known transactions, oldest first."""
        ...

    async def get(self, transaction_id: str) -> Transaction:
        """One transaction."""
        ...

    async def remove(self, transaction_id: str) -> Transaction:
        """Remove a queued transaction."""
        ...

    async def abort(self, transaction_id: str, reason: str = "aborted on request") -> Transaction:
        """Abort a running transaction."""
        ...

    async def emergency_stop(self, *, label: str = "emergency stop") -> Transaction:
        """Register an emergency stop."""
        ...


class TriggersApi(Protocol):
    """The trigger service, as served (templates only: a Python action lives in one process)."""

    async def register(self, data: dict[str, Any]) -> Trigger:
        """Validate and register a trigger."""
        ...

    async def list(self) -> list[Trigger]:
        """Every trigger, oldest first."""
        ...

    async def get(self, trigger_id: str) -> Trigger:
        """One trigger."""
        ...

    async def remove(self, trigger_id: str) -> Trigger:
        """Remove a trigger."""
        ...


class ResourcesApi(Protocol):
    """The resource service's reads."""

    async def get(self, resource_id: str) -> Resource:
        """One resource."""
        ...

    async def list_resources(self, robot: str | None = None) -> list[Resource]:
        """Every resource, or those of one robot."""
        ...

    async def robots(self) -> dict[str, list[str]]:
        """Robot id -> its resource ids."""
        ...

    async def snapshot(self) -> tuple[list[Resource], list[Lease]]:
        """Every resource and every lease, at one instant (what a twin evaluation copies)."""
        ...


class ParametersApi(Protocol):
    """The parameter server."""

    async def get(self, name: str) -> Any:
        """One parameter's value."""
        ...

    async def set(self, name: str, value: Any) -> Any:
        """Validate and set a parameter; returns the stored value."""
        ...

    async def list(self) -> dict[str, Any]:
        """Every parameter's value."""
        ...


class PlaneReadsApi(Protocol):
    """What the control plane answers synchronously in its own process, as awaitable reads."""

    async def map_locations(self) -> dict[str, dict[str, float]]:
        """The map's named locations now."""
        ...

    async def robot_pose(self, robot: str) -> RobotPose | None:
        """The robot's last reported pose, if any."""
        ...

    async def robot_unreachable(self, robot: str) -> str | None:
        """Why the robot is unreachable, or None."""
        ...

    async def robot_runs(self, robot: str) -> list[str]:
        """The robot's task runs whose results are awaited (a robot port it reconnects to takes them)."""
        ...


class RobotsApi(Protocol):
    """The resource service's robot-facing part: what a robot port in a gateway process calls."""

    async def register_robot(
        self, robot: str, resources: list[Resource], *, unreachable: str | None = None
    ) -> list[Resource]:
        """Register (or re-register) a robot with its resources."""
        ...

    async def heartbeats(self, robots: list[str]) -> list[str]:
        """One heartbeat of each robot; the ones the service does not know."""
        ...

    async def unregister_robot(self, robot: str) -> None:
        """Remove a robot and its resources."""
        ...

    async def set_reachable(self, robot: str, reason: str | None) -> None:
        """Mark a robot unreachable (the reason) or reachable (None)."""
        ...


class LanguageApi(Protocol):
    """The LLM service: plain-language requests, their choices, the pick (the gateway's /llm)."""

    async def submit(
        self, text: str, *, settings: ChoiceSettings | None = None, fewshot: str | None = None
    ) -> RequestRecord:
        """Accept a request; its choices are generated in the background."""
        ...

    async def wait(
        self, request_id: str, timeout: float | None = None, *, first: bool = False
    ) -> RequestRecord:
        """The request once it has left ``generating`` (``first``: offers a choice), or after ``timeout``."""
        ...

    async def choose(self, request_id: str, index: int) -> Execution:
        """Evaluate a choice on the twin and, if it passes, register it."""
        ...

    async def record(self, request_id: str) -> RequestRecord:
        """One request with its choices."""
        ...

    async def records(self, limit: int = 100) -> list[RequestRecord]:
        """The newest requests first."""
        ...

    async def defaults(self) -> ChoiceSettings:
        """What a request generates with unless it says otherwise."""
        ...

    async def status(self) -> LLMStatus:
        """The backend, its readiness and the defaults (``GET /llm``)."""
        ...


class ChatApi(Protocol):
    """The chat service: figure-4.2 sessions over the LLM service (the gateway's /chat)."""

    async def open(self) -> ChatSessionView:
        """A new session, greeted, once committed."""
        ...

    async def read(self, session_id: str) -> ChatSessionView:
        """One session."""
        ...

    async def say(self, session_id: str, text: str) -> ChatSessionView:
        """Handle a typed line; the session once the bot has replied."""
        ...

    async def choose(self, session_id: str, number: int) -> ChatSessionView:
        """Pick a choice by its number (1-based)."""
        ...

    async def end(self, session_id: str) -> None:
        """Forget a session, once committed."""
        ...


class GenerationApi(Protocol):
    """A language model's generation, served by ``txrobot serve llm`` workers (no plane's service).

    The :class:`~txrobot.llm.backends.Backend` methods by their names, and the worker's
    :class:`~txrobot.services.llm.status.BackendStatus`.
    """

    async def complete(
        self,
        messages: list[Message],
        *,
        temperature: float = 0.0,
        max_tokens: int = 512,
        schema: dict[str, Any] | None = None,
    ) -> str:
        """The assistant's answer text."""
        ...

    async def complete_many(
        self,
        requests: list[GenerationRequest],
        *,
        max_tokens: int = 512,
        schema: dict[str, Any] | None = None,
    ) -> list[str]:
        """One answer per request, in order."""
        ...

    async def describe(self) -> BackendStatus:
        """The worker's backend: name, loaded, readiness, how it constrains."""
        ...


#: Where a scheduler announces, once it serves its services on the bus, that it leads:
#: ``{"term": N}`` (a gateway's robot port sends a heartbeat call in flight again, to it).
LEADING_TOPIC = "scheduler.leading"

SERVICES: dict[str, type[Any]] = {
    "transactions": TransactionsApi,
    "triggers": TriggersApi,
    "resources": ResourcesApi,
    "parameters": ParametersApi,
    "plane": PlaneReadsApi,
    "robots": RobotsApi,
    "llm": LanguageApi,
    "chat": ChatApi,
}
"""Service name (the topic segment) -> its Protocol."""
