"""Every task kind's parameters have one schema (the catalogue's task table), checked on submission.

Issue 15, item 9: parameters used to be accepted with 201 and fail later on the robot (a missing
text, ``text: 5``, an unknown location, ``x_cm: NaN``, ``1e12``, ``frame: "mars"``, ``pitch: "up"``,
``timeout: -5``, ``expected: "maybe"``; ``LoomoRotate {"degrees": 1e308}`` held the base for over a
minute).
"""

from __future__ import annotations

import json
import math
from typing import Any

import httpx
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from txrobot.llm.evalset import load_evaluation_set
from txrobot.llm.translation import translate
from txrobot.services.exceptions import InvalidArgument
from txrobot.services.parameters import DEFAULT_LOCATIONS
from txrobot.shared.catalogue import default_catalogue
from txrobot.shared.loomo import LOOMO_LIMITS, LOOMO_TASKS
from txrobot.shared.models import TransactionState
from txrobot.shared.task_parameters import TASK_TIMING, TaskSite
from txrobot.twin import _params
from txrobot.twin.exceptions import InvalidTaskParameter, UnknownLocation

from conftest import TOKEN, eventually

AUTH = {"Authorization": f"Bearer {TOKEN}"}
CATALOGUE = default_catalogue()


def task(kind: str, **parameters: Any) -> dict[str, Any]:
    return {"kind": kind, "parameters": parameters}


def two_tasks(second: dict[str, Any]) -> dict[str, Any]:
    """A transaction whose second task is ``second`` (so the field names ``tasks.1``)."""
    return {"priority": 1, "task_lists": [{"tasks": [task("LoomoTalk", text="Hello."), second]}]}


REFUSED = [
    pytest.param(task("LoomoTalk"), "text", id="missing-text"),
    pytest.param(task("LoomoTalk", text=5), "text", id="text-not-a-string"),
    pytest.param(task("LoomoTalk", text="   "), "text", id="blank-text"),
    pytest.param(task("LoomoTalk", text="a" * 501), "text", id="text-too-long"),
    pytest.param(task("LoomoCallForHelp", text="Help!", volume=11), "volume", id="unknown-key"),
    pytest.param(task("LoomoDrive", location="atlantis"), "location", id="unknown-location"),
    pytest.param(task("LoomoDrive", x_cm=math.nan, y_cm=0), "x_cm", id="nan"),
    pytest.param(task("LoomoDrive", x_cm=math.inf, y_cm=0), "x_cm", id="infinity"),
    pytest.param(task("LoomoDrive", x_cm=1e12, y_cm=0), "x_cm", id="far-away"),
    pytest.param(task("LoomoDrive", x_cm=None, y_cm=0), "x_cm", id="null"),
    pytest.param(task("LoomoDrive", x_cm="1", y_cm=0), "x_cm", id="number-as-string"),
    pytest.param(task("LoomoDrive", x_cm=1, y_cm=2, frame="mars"), "frame", id="frame"),
    pytest.param(task("LoomoDrive", x_cm=1), "parameters", id="no-y"),
    pytest.param(task("LoomoDrive"), "parameters", id="no-target"),
    pytest.param(task("LoomoDrive", location="kitchen", x_cm=1, y_cm=2), "parameters", id="two-targets"),
    pytest.param(task("LoomoRotate", degrees=1e308), "degrees", id="rotate-forever"),
    pytest.param(task("LoomoRotate", degrees=True), "degrees", id="bool-is-no-number"),
    pytest.param(task("LoomoRotateHead", pitch="up", yaw=0), "pitch", id="pitch-up"),
    pytest.param(task("LoomoRotateHead", pitch=0, yaw=151), "yaw", id="yaw-beyond-the-head"),
    pytest.param(task("LoomoWaitForUserResponse", expected="maybe"), "expected", id="maybe"),
    pytest.param(task("LoomoWaitForUserResponse", timeout=-5), "timeout", id="negative-timeout"),
    pytest.param(task("LoomoWaitForUserResponse", timeout=1e9), "timeout", id="endless-wait"),
    pytest.param(task("LoomoTalk", text="Hi", timeout_s=0), "timeout_s", id="zero-timeout"),
    pytest.param(task("LoomoTalk", text="Hi", timeout_s=1e6), "timeout_s", id="timeout-over-max"),
    pytest.param(task("Wait", seconds=-1), "seconds", id="wait-negative"),
    pytest.param(task("EmergencyStop", robot="loomo-1"), "robot", id="estop-takes-nothing"),
]


@pytest.mark.parametrize(("bad", "field"), REFUSED)
async def test_bad_parameters_are_refused_on_submission_naming_the_field(plane, bad, field):
    """Item 9: each of these used to be accepted and fail later on the robot."""
    body = two_tasks(bad) if bad["kind"] != "EmergencyStop" else {"task_lists": [{"tasks": [bad]}]}
    position = 1 if bad["kind"] != "EmergencyStop" else 0
    where = f"task_lists.0.tasks.{position}.parameters"
    expected = where if field == "parameters" else f"{where}.{field}"
    with pytest.raises(InvalidArgument, match=bad["kind"]) as refused:
        await plane.transactions.register(body)
    assert refused.value.context["field"] == expected
    assert await plane.transactions.list() == []


@pytest.mark.parametrize(
    "good",
    [
        pytest.param(task("LoomoDrive", location="kitchen"), id="named"),
        pytest.param(task("LoomoDrive", x_cm=100, y_cm=-50.5), id="global"),
        pytest.param(task("LoomoDrive", x_cm=100, y_cm=0, frame="local", timeout_s=30), id="local"),
        pytest.param(task("LoomoRotate", degrees=-90), id="rotate"),
        pytest.param(task("LoomoRotateHead", pitch=-90, yaw=150), id="head-at-its-limits"),
        pytest.param(task("LoomoWaitForUserResponse"), id="wait-defaults"),
        pytest.param(task("LoomoWaitForUserResponse", expected="no", timeout=4), id="wait"),
        pytest.param(task("LoomoCallForHelp", text="Help!"), id="help"),
        pytest.param(task("Wait", seconds=0), id="no-wait"),
    ],
)
async def test_good_parameters_are_accepted(plane, good):
    registered = await plane.transactions.register(two_tasks(good))
    assert registered.state is TransactionState.QUEUED
    assert registered.task_lists[0].tasks[1].parameters == good["parameters"]


async def test_a_named_location_is_checked_against_the_current_map(plane):
    body = two_tasks(task("LoomoDrive", location="garage"))
    with pytest.raises(InvalidArgument, match="unknown location 'garage'"):
        plane.transactions.validate(body)
    await plane.parameters.set("map.locations", {**DEFAULT_LOCATIONS, "garage": {"x_cm": 100, "y_cm": 900}})
    await eventually(lambda: "garage" in plane.world.locations)
    assert plane.transactions.validate(body).task_lists[0].tasks[1].parameters == {"location": "garage"}


@pytest.mark.parametrize(
    ("bad", "field", "words"),
    [
        pytest.param(task("LoomoTalk"), "text", "Field required", id="missing-text"),
        pytest.param(task("LoomoDrive", x_cm=math.nan, y_cm=0), "x_cm", "finite", id="nan"),
        pytest.param(task("LoomoRotate", degrees=1e308), "degrees", "3600", id="rotate-forever"),
    ],
)
async def test_the_api_answers_422_naming_the_field_and_queues_nothing(plane, gateway, bad, field, words):
    """Item 9 over HTTP: these were 201 (a NaN stored as null)."""
    async with httpx.AsyncClient(base_url=gateway.url, timeout=10) as http:
        body = json.dumps(two_tasks(bad))  # Python writes NaN as JSON's NaN, as the finding's client did
        headers = {**AUTH, "Content-Type": "application/json"}
        response = await http.post("/transactions", content=body, headers=headers)
        assert response.status_code == 422, response.text
        error = response.json()["error"]
        assert error["type"] == "InvalidArgument"
        assert error["field"] == f"task_lists.0.tasks.1.parameters.{field}"
        assert words in error["message"]
        assert (await http.get("/transactions")).json() == []


async def test_a_trigger_template_may_reference_the_event_and_is_checked_when_it_fires(plane):
    fired = plane.bus.subscribe("trigger.*")
    drive = task("LoomoDrive", x_cm="$event.x_cm", y_cm="$event.y_cm")
    trigger = await plane.triggers.register(
        {"event_type": "PersonFall", "mode": "permanent", "transaction": {"task_lists": [{"tasks": [drive]}]}}
    )
    await plane.bus.publish("PersonFall", {"x_cm": "here", "y_cm": 300.0}, source="test")
    await plane.bus.publish("PersonFall", {"x_cm": 700.0, "y_cm": 300.0}, source="test")
    outcomes = [(await fired.get()).type for _ in range(3)]
    assert outcomes == ["trigger.registered", "trigger.failed", "trigger.fired"]
    (tx,) = await plane.transactions.list()
    assert tx.task_lists[0].tasks[0].parameters == {"x_cm": 700.0, "y_cm": 300.0}
    assert trigger.id


async def test_a_plain_transaction_may_not_carry_event_references(plane):
    with pytest.raises(InvalidArgument, match="x_cm"):
        await plane.transactions.register(two_tasks(task("LoomoDrive", x_cm="$event.x_cm", y_cm=0)))


async def test_a_template_still_checks_its_parameters_that_are_not_references(plane):
    template = {"task_lists": [{"tasks": [task("LoomoDrive", x_cm="$event.x_cm", y_cm=1e12)]}]}
    with pytest.raises(InvalidArgument, match="y_cm"):
        await plane.triggers.register({"event_type": "PersonFall", "transaction": template})


async def test_a_client_cannot_set_a_task_s_outcome(plane):
    sent = task("LoomoTalk", text="Hi") | {"status": "succeeded", "reason": "x", "output": {"said": "no"}}
    registered = await plane.transactions.register({"task_lists": [{"tasks": [sent]}]})
    (kept,) = registered.task_lists[0].tasks
    assert (kept.status, kept.reason, kept.output) == (None, "", {})


async def test_every_translated_instruction_of_the_evaluation_set_fits_the_schemas(plane):
    """What the LLM may answer (the labels of the 133 prompts) always passes the submission checks."""
    for item in load_evaluation_set():
        translation = translate(item.label)
        templates = [trigger.transaction for trigger in translation.triggers]
        if translation.transaction is not None:
            plane.transactions.validate(translation.transaction)
        for template in templates:
            plane.transactions.validate(template, template=True)


# -- the schemas against what the robots read ------------------------------------------------

_numbers = st.one_of(
    st.integers(-200_000, 200_000),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 90, -150, 150, 180, 181, 1e308]),
)
_values = st.one_of(
    _numbers,
    st.none(),
    st.booleans(),
    st.text(max_size=8),
    st.sampled_from(["kitchen", "yes", "no", "local"]),
)
_keys = st.sampled_from(
    ["location", "x_cm", "y_cm", "frame", "degrees", "text", "pitch", "yaw", "expected", "timeout", "other"]
)


def _robot_reads(kind: str, params: dict[str, Any]) -> None:
    """What the simulated Loomo reads of a task's parameters (twin/_params.py); raises if it refuses."""
    pose, places = (0.0, 0.0, 0.0), lambda: DEFAULT_LOCATIONS
    if kind == "LoomoDrive":
        _params.drive_target(params, pose, places)
    elif kind == "LoomoRotate":
        _params.number(params, "degrees")
    elif kind in ("LoomoTalk", "LoomoCallForHelp"):
        _params.spoken_text(params, kind)
    elif kind == "LoomoRotateHead":
        pitch, yaw = _params.number(params, "pitch"), _params.number(params, "yaw")
        _params.check_head(pitch, yaw, LOOMO_LIMITS.head_pitch_deg, LOOMO_LIMITS.head_yaw_deg)
    else:
        _params.expected_answer(params)
        _params.number({"timeout": params.get("timeout", 1.0)}, "timeout")


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.sampled_from(sorted(LOOMO_TASKS)), params=st.dictionaries(_keys, _values, max_size=4))
def test_what_a_schema_accepts_the_robot_can_read_and_finishes_in_bounded_time(kind, params):
    try:
        parsed = CATALOGUE.task_kinds[kind].check(params, locations=DEFAULT_LOCATIONS)
    except ValueError:
        return
    try:
        _robot_reads(kind, params)
    except (InvalidTaskParameter, UnknownLocation) as exc:
        pytest.fail(f"{kind} {params} passed the schema but the robot refuses it: {exc}")
    limit = parsed.limit_s(TaskSite(start=(0.0, 0.0), locations=DEFAULT_LOCATIONS))
    assert 0 < limit <= TASK_TIMING.max_s + TASK_TIMING.slack_s
