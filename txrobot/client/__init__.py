"""Async Python client of the txrobot API.

::

    from txrobot.client import TxRobotClient

    async with TxRobotClient("http://127.0.0.1:8765", token) as client:
        tx = await client.submit_transaction({"task_lists": [{"tasks": [{"kind": "LoomoTalk"}]}]})
        done = await client.wait_transaction(tx.id, timeout=30)
        async with client.events(["transaction.*"]) as stream:
            async for event in stream:
                print(event.type, event.payload)

Results are the IDL-derived models of :mod:`txrobot.shared.models`
(re-exported here); errors are the typed :class:`ApiError` family of
:mod:`txrobot.client.exceptions`.
"""

from txrobot.shared.models import (
    Event,
    Resource,
    ResourceState,
    Robot,
    RobotPose,
    Task,
    TaskList,
    Transaction,
    TransactionState,
    Trigger,
    TriggerMode,
)

from ._http import ENDED_STATES, Health, TxRobotClient
from .events import EventStream
from .exceptions import (
    ApiError,
    AuthError,
    ConflictError,
    ConnectionFailed,
    EventStreamClosed,
    InvalidRequest,
    NotFoundError,
    PayloadTooLarge,
    ServerError,
    WaitTimeout,
)

__all__ = [
    "ENDED_STATES",
    "ApiError",
    "AuthError",
    "ConflictError",
    "ConnectionFailed",
    "Event",
    "EventStream",
    "EventStreamClosed",
    "Health",
    "InvalidRequest",
    "NotFoundError",
    "PayloadTooLarge",
    "Resource",
    "ResourceState",
    "Robot",
    "RobotPose",
    "ServerError",
    "Task",
    "TaskList",
    "Transaction",
    "TransactionState",
    "Trigger",
    "TriggerMode",
    "TxRobotClient",
    "WaitTimeout",
]
