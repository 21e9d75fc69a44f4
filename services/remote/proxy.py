"""Typed proxies: the served methods of a service in another process, called over the bus."""

from __future__ import annotations

from typing import Any

from txrobot.services.exceptions import ServiceError
from txrobot.shared.bus import Bus, RequestTimeout
from txrobot.shared.models import Lease, Resource, RobotPose, Transaction, TransactionState, Trigger

from ._wire import methods_of, rpc_topic
from .api import ParametersApi, PlaneReadsApi, ResourcesApi, TransactionsApi, TriggersApi
from .error_wire import decode_error
from .exceptions import RemoteFailure, ServiceUnreachable

__all__ = [
    "DEFAULT_TIMEOUT",
    "RemoteParameters",
    "RemotePlaneReads",
    "RemoteResources",
    "RemoteService",
    "RemoteTransactions",
    "RemoteTriggers",
]

#: Seconds a call waits for its answer before it is :class:`ServiceUnreachable`.
DEFAULT_TIMEOUT = 10.0


class RemoteService:
    """Calls ``service``'s methods of ``api`` over ``bus``; subclasses give them their typed names.

    A call waits at most ``timeout`` seconds (on NATS, a service nobody serves fails at once); a
    service error of the remote method is raised here as the same class.
    """

    api: type[Any]
    service: str

    def __init__(self, bus: Bus, *, timeout: float = DEFAULT_TIMEOUT) -> None:
        if not timeout > 0:
            raise ValueError(f"timeout must be positive, got {timeout}")
        self._bus = bus
        self.timeout = timeout
        self._methods = methods_of(self.api)

    async def _call(self, method: str, *args: Any, **kwargs: Any) -> Any:
        spec = self._methods[method]
        payload = {"args": spec.dump_arguments(args, kwargs)}
        topic = rpc_topic(self.service, method)
        try:
            reply = await self._bus.request(topic, payload, timeout=self.timeout, source="rpc")
        except RequestTimeout as exc:
            raise ServiceUnreachable(
                f"the {self.service} service did not answer {method} ({exc})",
                service=self.service,
                method=method,
                timeout=self.timeout,
            ) from exc
        answer = reply.payload
        if "error" in answer:
            raise decode_error(answer["error"], within=ServiceError, fallback=RemoteFailure)
        if "result" not in answer:
            raise RemoteFailure(f"a malformed answer to {topic}", service=self.service, method=method)
        return spec.load_result(answer["result"])


class RemoteTransactions(RemoteService):
    """:class:`~.api.TransactionsApi` over the bus."""

    api = TransactionsApi
    service = "transactions"

    async def register(self, data: dict[str, Any]) -> Transaction:
        return await self._call("register", data)

    async def list(self, state: TransactionState | None = None) -> list[Transaction]:
        return await self._call("list", state)

    async def get(self, transaction_id: str) -> Transaction:
        return await self._call("get", transaction_id)

    async def remove(self, transaction_id: str) -> Transaction:
        return await self._call("remove", transaction_id)

    async def abort(self, transaction_id: str, reason: str = "aborted on request") -> Transaction:
        return await self._call("abort", transaction_id, reason)

    async def emergency_stop(self, *, label: str = "emergency stop") -> Transaction:
        return await self._call("emergency_stop", label=label)


class RemoteTriggers(RemoteService):
    """:class:`~.api.TriggersApi` over the bus."""

    api = TriggersApi
    service = "triggers"

    async def register(self, data: dict[str, Any]) -> Trigger:
        return await self._call("register", data)

    async def list(self) -> list[Trigger]:
        return await self._call("list")

    async def get(self, trigger_id: str) -> Trigger:
        return await self._call("get", trigger_id)

    async def remove(self, trigger_id: str) -> Trigger:
        return await self._call("remove", trigger_id)


class RemoteResources(RemoteService):
    """:class:`~.api.ResourcesApi` over the bus."""

    api = ResourcesApi
    service = "resources"

    async def get(self, resource_id: str) -> Resource:
        return await self._call("get", resource_id)

    async def list_resources(self, robot: str | None = None) -> list[Resource]:
        return await self._call("list_resources", robot)

    async def robots(self) -> dict[str, list[str]]:
        return await self._call("robots")

    async def snapshot(self) -> tuple[list[Resource], list[Lease]]:
        return await self._call("snapshot")


class RemoteParameters(RemoteService):
    """:class:`~.api.ParametersApi` over the bus."""

    api = ParametersApi
    service = "parameters"

    async def get(self, name: str) -> Any:
        return await self._call("get", name)

    async def set(self, name: str, value: Any) -> Any:
        return await self._call("set", name, value)

    async def list(self) -> dict[str, Any]:
        return await self._call("list")


class RemotePlaneReads(RemoteService):
    """:class:`~.api.PlaneReadsApi` over the bus: the world view and reachability of the plane."""

    api = PlaneReadsApi
    service = "plane"

    async def map_locations(self) -> dict[str, dict[str, float]]:
        return await self._call("map_locations")

    async def robot_pose(self, robot: str) -> RobotPose | None:
        return await self._call("robot_pose", robot)

    async def robot_unreachable(self, robot: str) -> str | None:
        return await self._call("robot_unreachable", robot)
