"""The domain types as pydantic models, derived from ``idl/txrobot.thrift``.

Nothing here is written by hand: each model and Enum is generated from the
IDL by :mod:`txrobot.shared._derive`, so the JSON API, the services and the
robot nodes cannot drift apart. ``tests/test_models_match_idl.py`` checks the
derivation field by field.
"""

from __future__ import annotations

from txrobot.idl import txrobot_thrift as _t

from ._derive import derive_enum, derive_model, model_to_thrift, thrift_to_model

__all__ = [
    "Event",
    "Lease",
    "Resource",
    "Robot",
    "ResourceState",
    "RobotPose",
    "Sharing",
    "Task",
    "TaskList",
    "TaskResult",
    "TaskStatus",
    "Transaction",
    "TransactionState",
    "Trigger",
    "TriggerMode",
    "model_to_thrift",
    "thrift_to_model",
]

Sharing = derive_enum(_t.Sharing)
ResourceState = derive_enum(_t.ResourceState)
TransactionState = derive_enum(_t.TransactionState)
TriggerMode = derive_enum(_t.TriggerMode)
TaskStatus = derive_enum(_t.TaskStatus)
Resource = derive_model(_t.Resource)
Lease = derive_model(_t.Lease)
Task = derive_model(_t.Task)
TaskList = derive_model(_t.TaskList)
Transaction = derive_model(_t.Transaction)
Trigger = derive_model(_t.Trigger)
Event = derive_model(_t.Event)
RobotPose = derive_model(_t.RobotPose)
TaskResult = derive_model(_t.TaskResult)
Robot = derive_model(_t.Robot)
