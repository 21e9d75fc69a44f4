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

from txrobot.shared.models import Lease, Resource, RobotPose, Transaction, TransactionState, Trigger

__all__ = ["SERVICES", "ParametersApi", "PlaneReadsApi", "ResourcesApi", "TransactionsApi", "TriggersApi"]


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


SERVICES: dict[str, type[Any]] = {
    "transactions": TransactionsApi,
    "triggers": TriggersApi,
    "resources": ResourcesApi,
    "parameters": ParametersApi,
    "plane": PlaneReadsApi,
}
"""Service name (the topic segment) -> its Protocol."""
