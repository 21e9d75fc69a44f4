"""The REST half of the client: :class:`TxRobotClient`."""

from __future__ import annotations

import asyncio
import contextlib
import weakref
from collections.abc import Callable, Iterable, Mapping
from typing import Any, TypeVar
from urllib.parse import quote

import httpx
from pydantic import BaseModel, ConfigDict, ValidationError

from txrobot.shared.models import Event, Resource, Robot, Transaction, TransactionState, Trigger

from .events import EventStream, connect_reason
from .exceptions import (
    ApiError,
    AuthError,
    ConnectionFailed,
    EventStreamClosed,
    ServerError,
    WaitTimeout,
    error_for_status,
)

__all__ = ["ENDED_STATES", "Health", "TxRobotClient"]

Model = TypeVar("Model", bound=BaseModel)

#: States a transaction never leaves.
ENDED_STATES = frozenset({TransactionState.FINISHED, TransactionState.ABORTED, TransactionState.REMOVED})

#: Transaction fields the server sets; a submitted model leaves them out.
_TX_SERVER_FIELDS = {"state", "reason", "leased", "created_at", "ended_at"}
_TRIGGER_SERVER_FIELDS = {"fired"}


class Health(BaseModel):
    """The answer of ``GET /health``."""

    model_config = ConfigDict(extra="allow")

    status: str
    """``ok`` while the gateway serves."""
    version: str
    """The server's txrobot version."""
    robots: int
    """Registered robots."""
    robot_port: int
    """The Thrift port robot nodes connect to."""


class TxRobotClient:
    """Async client of the txrobot gateway.

    ``base_url`` is the API root (e.g. ``http://127.0.0.1:8765``, or ``https://``
    when the gateway serves TLS); ``token`` the bearer token: a viewer token
    reads and streams events, an operator token also submits, aborts, stops
    and publishes, an admin token sets parameters (reads are open unless the
    gateway turned that off). ``transport`` is handed to :class:`httpx.AsyncClient` (e.g.
    ``httpx.ASGITransport(app)``); the event stream always uses a real
    websocket to ``base_url``. Use ``async with`` or call :meth:`aclose`.

    Every failure raises an :class:`~txrobot.client.ApiError` subclass.
    """

    def __init__(
        self,
        base_url: str,
        token: str | None = None,
        *,
        timeout: float = 10.0,
        transport: httpx.AsyncBaseTransport | None = None,
    ) -> None:
        try:
            parsed = httpx.URL(base_url)
            parsed.port  # noqa: B018 - parsing checks it
        except (httpx.InvalidURL, TypeError, ValueError) as exc:
            raise ValueError(f"invalid base_url {base_url!r}: {exc}") from None
        if parsed.scheme not in ("http", "https") or not parsed.host:
            raise ValueError(f"base_url must be http:// or https:// and name a host, got {base_url!r}")
        self.base_url = base_url.rstrip("/")
        self.token = token or None
        self.timeout = timeout
        self._transport = transport
        headers = {"Accept": "application/json", "User-Agent": "txrobot-client"}
        if self.token:
            headers["Authorization"] = f"Bearer {self.token}"
        self._http = httpx.AsyncClient(
            base_url=self.base_url + "/", headers=headers, timeout=timeout, transport=transport
        )
        self._streams: weakref.WeakSet[EventStream] = weakref.WeakSet()

    def __repr__(self) -> str:
        return f"<TxRobotClient {self.base_url} token={'set' if self.token else 'none'}>"

    async def __aenter__(self) -> TxRobotClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    async def aclose(self) -> None:
        """Close the HTTP connections and every event stream this client opened (idempotent)."""
        for stream in list(self._streams):
            await stream.aclose()
        await self._http.aclose()

    # -- health, resources, robots ----------------------------------------

    async def health(self) -> Health:
        """Liveness and a summary (open without a token)."""
        return _one(Health, await self._request("GET", "health"), "GET /health")

    async def resources(self, robot: str | None = None) -> list[Resource]:
        """Every resource, or those of ``robot``."""
        params = {"robot": robot} if robot is not None else None
        return _many(Resource, await self._request("GET", "resources", params=params), "GET /resources")

    async def resource(self, resource_id: str) -> Resource:
        """One resource with its state, holders and epoch."""
        return _one(Resource, await self._request("GET", _path("resources", resource_id)), "GET /resources")

    async def robots(self) -> list[Robot]:
        """Every registered robot with its resources, online state and last pose."""
        return _many(Robot, await self._request("GET", "robots"), "GET /robots")

    async def robot(self, robot_id: str) -> Robot:
        """One robot."""
        return _one(Robot, await self._request("GET", _path("robots", robot_id)), "GET /robots")

    # -- transactions -------------------------------------------------------

    async def transactions(
        self, state: TransactionState | str | None = None, *, limit: int | None = None
    ) -> list[Transaction]:
        """Queued, running and recently ended transactions, oldest first (the newest ``limit``)."""
        params: dict[str, Any] = {}
        if state is not None:
            params["state"] = TransactionState(state).value
        if limit is not None:
            params["limit"] = limit
        data = await self._request("GET", "transactions", params=params or None)
        return _many(Transaction, data, "GET /transactions")

    async def transaction(self, transaction_id: str) -> Transaction:
        """One transaction with its state and, once ended, the reason."""
        data = await self._request("GET", _path("transactions", transaction_id))
        return _one(Transaction, data, "GET /transactions")

    async def submit_transaction(self, transaction: Transaction | Mapping[str, Any]) -> Transaction:
        """Register a transaction; returns it as queued (with its id)."""
        body = _body(transaction, Transaction, _TX_SERVER_FIELDS)
        return _one(Transaction, await self._request("POST", "transactions", json=body), "POST /transactions")

    async def remove_transaction(self, transaction_id: str) -> Transaction:
        """Remove a queued transaction (:class:`ConflictError` once it runs or has ended)."""
        data = await self._request("DELETE", _path("transactions", transaction_id))
        return _one(Transaction, data, "DELETE /transactions")

    async def abort_transaction(self, transaction_id: str, reason: str | None = None) -> Transaction:
        """Abort a running transaction (:class:`ConflictError` if it is not running)."""
        body = {"reason": reason} if reason is not None else None
        data = await self._request("POST", _path("transactions", transaction_id, "abort"), json=body)
        return _one(Transaction, data, "POST /transactions/{id}/abort")

    async def estop(self) -> Transaction:
        """Emergency stop: stop every robot's base now; returns the stop's transaction."""
        return _one(Transaction, await self._request("POST", "estop"), "POST /estop")

    async def wait_transaction(
        self, transaction_id: str, timeout: float | None = 30.0, *, poll_interval: float = 0.1
    ) -> Transaction:
        """Wait until the transaction has ended (finished, aborted or removed) and return it.

        With a token it listens to ``transaction.*`` events (subscribing before
        it reads the current state, so no end is missed); without one, or if
        the event stream fails, it polls every ``poll_interval`` seconds.
        Raises :class:`WaitTimeout` (a ``TimeoutError``) after ``timeout`` seconds.
        """
        seen: list[Transaction] = []
        try:
            async with asyncio.timeout(timeout):
                if self.token and self._transport is None:
                    with contextlib.suppress(EventStreamClosed, AuthError, ConnectionFailed):
                        return await self._wait_by_events(transaction_id, seen)
                return await self._wait_by_polling(transaction_id, poll_interval, seen)
        except TimeoutError:
            last = seen[-1] if seen else await self._last_state(transaction_id)
            state = f"still {last.state.value}" if last is not None else "not ended"
            raise WaitTimeout(
                f"transaction {transaction_id!r} {state} after {timeout} s", transaction=last
            ) from None

    async def _last_state(self, transaction_id: str) -> Transaction | None:
        # The wait can end before its first read came back (a slow event
        # stream handshake under load); one bounded read still gives the
        # caller the state the transaction was left in.
        with contextlib.suppress(TimeoutError, ApiError):
            async with asyncio.timeout(5.0):
                return await self.transaction(transaction_id)
        return None

    async def _wait_by_events(self, transaction_id: str, seen: list[Transaction]) -> Transaction:
        async with self.events(["transaction.*"]) as stream:
            tx = await self.transaction(transaction_id)
            seen.append(tx)
            while tx.state not in ENDED_STATES:
                event = await stream.get()
                data = event.payload.get("transaction")
                if isinstance(data, dict) and data.get("id") == transaction_id:
                    tx = _one(Transaction, data, f"event {event.type}")
                    seen.append(tx)
            return tx

    async def _wait_by_polling(
        self, transaction_id: str, interval: float, seen: list[Transaction]
    ) -> Transaction:
        while True:
            tx = await self.transaction(transaction_id)
            seen.append(tx)
            if tx.state in ENDED_STATES:
                return tx
            await asyncio.sleep(interval)

    # -- triggers -------------------------------------------------------------

    async def triggers(self) -> list[Trigger]:
        """Every registered trigger, oldest first."""
        return _many(Trigger, await self._request("GET", "triggers"), "GET /triggers")

    async def trigger(self, trigger_id: str) -> Trigger:
        """One trigger, with how often it fired."""
        return _one(Trigger, await self._request("GET", _path("triggers", trigger_id)), "GET /triggers")

    async def submit_trigger(self, trigger: Trigger | Mapping[str, Any]) -> Trigger:
        """Register a trigger; returns it with its id."""
        body = _body(trigger, Trigger, _TRIGGER_SERVER_FIELDS)
        return _one(Trigger, await self._request("POST", "triggers", json=body), "POST /triggers")

    async def remove_trigger(self, trigger_id: str) -> Trigger:
        """Remove a trigger; returns it as it was."""
        data = await self._request("DELETE", _path("triggers", trigger_id))
        return _one(Trigger, data, "DELETE /triggers")

    # -- parameters -------------------------------------------------------------

    async def parameters(self) -> dict[str, Any]:
        """Every parameter's current value."""
        data = await self._request("GET", "parameters")
        if not isinstance(data, dict):
            raise ServerError(f"GET /parameters answered {type(data).__name__}, not an object")
        return data

    async def parameter(self, name: str) -> Any:
        """One parameter's value."""
        return _value(await self._request("GET", _path("parameters", name)), "GET /parameters")

    async def set_parameter(self, name: str, value: Any) -> Any:
        """Validate and set a parameter; returns the value as stored."""
        data = await self._request("PUT", _path("parameters", name), json={"value": value})
        return _value(data, "PUT /parameters")

    # -- events -------------------------------------------------------------------

    async def publish(self, type: str, payload: Mapping[str, Any] | None = None) -> Event:
        """Publish an event (e.g. ``PersonFall``) over HTTP; returns it with its ``seq``."""
        body = {"type": type, "payload": dict(payload or {})}
        return _one(Event, await self._request("POST", "events", json=body), "POST /events")

    def events(
        self,
        topics: str | Iterable[str] = ("**",),
        *,
        max_queue: int = 1000,
        after: int | None = None,
        reconnect: float | None = None,
        on_notice: Callable[[str], None] | None = None,
    ) -> EventStream:
        """The live event stream for ``topics`` (patterns: ``*`` one segment, ``**`` any rest).

        Use ``async with client.events([...]) as stream: async for event in stream``.
        ``after=ID`` replays the events logged after that id first; ``reconnect=SECONDS`` reopens
        a dropped connection for up to that long, resuming after the last event received (see
        :class:`EventStream`).
        """
        stream = EventStream(
            self.ws_url,
            self.token,
            topics,
            open_timeout=self.timeout,
            max_queue=max_queue,
            after=after,
            reconnect=reconnect,
            on_notice=on_notice,
            origin=self.last_event_id,
        )
        self._streams.add(stream)
        return stream

    async def last_event_id(self) -> int:
        """The id of the newest event the gateway published (where a resume starts from)."""
        data = await self._request("GET", "events", params={"after": 2**62, "limit": 1})
        if not isinstance(data, dict) or not isinstance(data.get("last_id"), int):
            raise ServerError(f"GET /events answered {data!r}")
        return data["last_id"]

    @property
    def ws_url(self) -> str:
        """The websocket URL of the event stream."""
        scheme, rest = self.base_url.split("://", 1)
        return f"{'wss' if scheme == 'https' else 'ws'}://{rest}/ws"

    # -- plumbing -------------------------------------------------------------------

    async def _request(
        self,
        method: str,
        path: str,
        *,
        json: Any = None,
        params: Mapping[str, Any] | None = None,
    ) -> Any:
        what = f"{method} {self.base_url}/{path}"
        try:
            response = await self._http.request(method, path, json=json, params=params)
        except httpx.TimeoutException as exc:
            raise ConnectionFailed(f"no answer to {what} within {self.timeout} s") from exc
        except httpx.ConnectError as exc:
            raise ConnectionFailed(
                f"cannot reach the txrobot gateway at {self.base_url}: {connect_reason(exc)}"
            ) from exc
        except httpx.TransportError as exc:
            raise ConnectionFailed(f"{what} failed: {_reason(exc)}") from exc
        try:
            data = response.json() if response.content else None
        except ValueError:
            data = None
            if response.is_success:
                raise ServerError(
                    f"{what} answered {response.status_code} with a body that is not JSON",
                    status=response.status_code,
                ) from None
        if response.is_success:
            return data
        raise error_for_status(response.status_code, data, response.text)


def _path(*parts: str) -> str:
    for part in parts:
        if not isinstance(part, str) or not part:
            raise ValueError(f"an id must be a non-empty string, got {part!r}")
    return "/".join(quote(part, safe="") for part in parts)


def _body(obj: BaseModel | Mapping[str, Any], model: type[BaseModel], server_fields: set[str]) -> Any:
    if isinstance(obj, model):
        return obj.model_dump(mode="json", exclude=server_fields)
    if isinstance(obj, Mapping):
        return dict(obj)
    raise TypeError(f"expected a {model.__name__} or a mapping, got {type(obj).__name__}")


def _one(model: type[Model], data: Any, what: str) -> Model:
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ServerError(f"unexpected answer to {what}: {_first_error(exc)}") from exc


def _many(model: type[Model], data: Any, what: str) -> list[Model]:
    if not isinstance(data, list):
        raise ServerError(f"unexpected answer to {what}: expected a list, got {type(data).__name__}")
    return [_one(model, item, what) for item in data]


def _value(data: Any, what: str) -> Any:
    if not isinstance(data, dict) or "value" not in data:
        raise ServerError(f"unexpected answer to {what}: no 'value'")
    return data["value"]


def _first_error(exc: ValidationError) -> str:
    error = exc.errors()[0]
    where = ".".join(str(p) for p in error["loc"]) or "body"
    return f"{where}: {error['msg']}"


def _reason(exc: BaseException) -> str:
    return str(exc) or type(exc).__name__
