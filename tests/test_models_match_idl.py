"""The pydantic models are derived from the IDL, field by field, and round-trip."""

from __future__ import annotations

import enum

import pytest
from thriftpy2.thrift import TType

from txrobot.idl import txrobot_thrift
from txrobot.shared import models
from txrobot.shared._derive import JSON_SUFFIX

STRUCTS = [
    "Resource",
    "Lease",
    "Task",
    "TaskList",
    "Transaction",
    "Trigger",
    "Event",
    "RobotPose",
    "TaskResult",
]
ENUMS = ["Sharing", "ResourceState", "TransactionState", "TriggerMode", "TaskStatus"]


@pytest.mark.parametrize("name", STRUCTS)
def test_model_fields_match_the_idl_struct(name):
    struct = getattr(txrobot_thrift, name)
    model = getattr(models, name)
    expected = []
    for spec in struct.thrift_spec.values():
        field = spec[1]
        if spec[0] == TType.STRING and field.endswith(JSON_SUFFIX):
            field = field[: -len(JSON_SUFFIX)]
        expected.append((field, spec[-1]))
    actual = [(field, info.is_required()) for field, info in model.model_fields.items()]
    assert actual == expected


@pytest.mark.parametrize("name", ENUMS)
def test_enums_match_the_idl(name):
    thrift_enum = getattr(txrobot_thrift, name)
    derived = getattr(models, name)
    assert issubclass(derived, enum.Enum)
    assert [m.name for m in derived] == list(thrift_enum._NAMES_TO_VALUES)
    assert all(m.value == m.name.lower() for m in derived)


def test_defaults_come_from_the_idl():
    resource = models.Resource(id="r", robot="x", kind="LoomoBase", sharing=models.Sharing.EXCLUSIVE)
    assert resource.state is models.ResourceState.OFFLINE
    assert resource.holders == [] and resource.epoch == 0
    assert models.Transaction(task_lists=[]).state is models.TransactionState.QUEUED
    assert models.Trigger(event_type="PersonDetected").mode is models.TriggerMode.ONCE


def test_transaction_round_trips_through_thrift():
    tx = models.Transaction(
        id="tx-1",
        priority=7,
        label="patrol",
        attributes={"prefer_robot": "loomo-2"},
        task_lists=[
            models.TaskList(
                tasks=[models.Task(kind="LoomoDrive", parameters={"location": "T1", "n": [1, 2]})]
            )
        ],
        state=models.TransactionState.RUNNING,
    )
    wire = models.model_to_thrift(tx)
    assert isinstance(wire, txrobot_thrift.Transaction)
    assert wire.state == txrobot_thrift.TransactionState.RUNNING
    assert wire.task_lists[0].tasks[0].parameters_json == '{"location": "T1", "n": [1, 2]}'
    assert models.thrift_to_model(wire) == tx


def test_thrift_binary_round_trip_keeps_everything():
    from thriftpy2.protocol import TBinaryProtocolFactory
    from thriftpy2.utils import deserialize, serialize

    trigger = models.Trigger(
        id="t",
        event_type="PersonFall",
        filter={"room": ["kitchen"]},
        mode=models.TriggerMode.PERMANENT,
        transaction=models.Transaction(task_lists=[models.TaskList(tasks=[models.Task(kind="LoomoTalk")])]),
    )
    data = serialize(models.model_to_thrift(trigger), TBinaryProtocolFactory())
    back = deserialize(txrobot_thrift.Trigger(), data, TBinaryProtocolFactory())
    assert models.thrift_to_model(back) == trigger


def test_bad_json_on_the_wire_is_rejected():
    wire = txrobot_thrift.Event(type="x", payload_json="{not json")
    with pytest.raises(ValueError):
        models.thrift_to_model(wire)


def test_models_reject_unknown_fields():
    with pytest.raises(ValueError, match="extra"):
        models.Lease(resource_id="r", holder="h", epoch=1, priority=1, bogus=True)


def test_assign_trusted_sets_fields_as_an_assignment_would_without_checking_them():
    resource = models.Resource(id="loomo-1-base", robot="loomo-1", kind="LoomoBase", sharing="exclusive")
    checked = resource.model_copy(deep=True)
    checked.epoch, checked.holders = 7, ["tx-1"]
    resource.assign_trusted(epoch=7, holders=["tx-1"])
    assert resource == checked
    unset = {"mode": "json", "exclude_unset": True}
    assert resource.model_dump(**unset) == checked.model_dump(**unset)
    resource.assign_trusted(epoch="not checked")  # the caller's promise: nothing looks at it
    assert resource.epoch == "not checked"
