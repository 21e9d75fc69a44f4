"""The evaluation service: plans run on the twin first; bad plans fail there with their reason."""

from __future__ import annotations

import dataclasses
import json

import pytest

from txrobot.examples import figure_3_6_triggers, patrol_transaction
from txrobot.services.evaluation import EvaluationConfig, EvaluationService, FailureCode
from txrobot.services.exceptions import InvalidArgument
from txrobot.twin import APARTMENT, Box

from conftest import eventually


def tx(*tasks, **extra):
    return {"priority": 3, "label": "eval", "task_lists": [{"tasks": list(tasks)}], **extra}


def task(kind, **parameters):
    return {"kind": kind, "parameters": parameters}


@pytest.fixture
async def two_loomos(plane, add_loomo):
    links = [
        await add_loomo("loomo-1", x_cm=250.0, y_cm=250.0),  # living room
        await add_loomo("loomo-2", x_cm=750.0, y_cm=750.0),  # bathroom
    ]
    await eventually(lambda: len(plane.world.poses) == 2)
    return links


FIVE = tx(
    task("LoomoDrive", location="kitchen"),
    task("LoomoTalk", text="I am in the kitchen now."),
    task("LoomoRotateHead", pitch=10, yaw=-30),
    task("LoomoRotate", degrees=-90),
    task("LoomoDrive", x_cm=100, y_cm=0, frame="local"),
)


async def test_a_five_instruction_plan_passes_with_a_trace(plane, two_loomos):
    verdict = await plane.evaluation.evaluate(FIVE)
    assert verdict.passed, verdict.reasons
    assert [entry.kind for entry in verdict.trace] == [t["kind"] for t in FIVE["task_lists"][0]["tasks"]]
    assert {entry.robot for entry in verdict.trace} == {"loomo-1"}  # the closer one
    assert verdict.assignment == {"tx.0": "loomo-1"}
    ends = [entry.end_s for entry in verdict.trace]
    assert ends == sorted(ends) and verdict.duration_s >= ends[-1] > 5
    drive = verdict.trace[0]
    assert drive.path[0] == (250.0, 250.0) and drive.path[-1] == (750.0, 250.0)
    assert drive.path_length_cm == pytest.approx(500, abs=1)
    assert verdict.trace[-1].path[-1] == pytest.approx((750, 150), abs=5)  # 1 m forward after turning right
    json.dumps(verdict.model_dump(mode="json"))


async def test_evaluation_leaves_the_real_robots_alone(plane, two_loomos):
    await plane.evaluation.evaluate(FIVE)
    assert [link.node.log for link in two_loomos] == [[], []]
    assert plane.world.position("loomo-1") == (250.0, 250.0)
    assert await plane.transactions.list() == []


ON_THE_TWIN = [True, False]  # the first task ran, the bad one failed there
BEFORE_THE_TWIN: list[bool] = []  # the task schemas refuse it on submission: nothing runs


@pytest.mark.parametrize(
    ("bad", "code", "message", "trace"),
    [
        pytest.param(
            task("LoomoDrive", location="garage"),
            FailureCode.UNKNOWN_LOCATION,
            "garage",
            BEFORE_THE_TWIN,
            id="unknown",
        ),
        pytest.param(
            task("LoomoDrive", x_cm=400, y_cm=100),
            FailureCode.COLLISION,
            "inside",
            ON_THE_TWIN,
            id="into-a-wall",
        ),
        pytest.param(
            task("LoomoDrive", x_cm=100, y_cm=850),
            FailureCode.COLLISION,
            "inside",
            ON_THE_TWIN,
            id="into-the-bed",
        ),
        pytest.param(
            task("LoomoDrive", x_cm=2000, y_cm=0),
            FailureCode.OUTSIDE_MAP,
            "outside",
            ON_THE_TWIN,
            id="outside",
        ),
        pytest.param(
            task("LoomoDrive", x_cm=-1000, y_cm=0, frame="local"),
            FailureCode.OUTSIDE_MAP,
            "outside",
            ON_THE_TWIN,
            id="local",
        ),
        pytest.param(
            task("LoomoRotateHead", pitch=0, yaw=200),
            FailureCode.INVALID_PARAMETER,
            "yaw",
            BEFORE_THE_TWIN,
            id="head",
        ),
        pytest.param(
            task("LoomoTalk", text=""), FailureCode.INVALID_PARAMETER, "text", BEFORE_THE_TWIN, id="silence"
        ),
    ],
)
async def test_bad_plans_fail_on_the_twin_with_their_reason(plane, two_loomos, bad, code, message, trace):
    verdict = await plane.evaluation.evaluate(tx(task("LoomoTalk", text="Here I go."), bad))
    assert not verdict.passed
    (failure,) = verdict.reasons
    assert (failure.code, failure.task_list, failure.task, failure.trigger) == (code, 0, 1, None)
    assert message in failure.message
    assert [entry.ok for entry in verdict.trace] == trace


async def test_an_unknown_task_kind_fails_before_the_twin(plane, two_loomos):
    verdict = await plane.evaluation.evaluate(tx(task("LoomoFly", height=3)))
    assert [r.code for r in verdict.reasons] == [FailureCode.UNKNOWN_TASK]
    assert verdict.trace == []


async def test_a_target_behind_closed_doors_is_unreachable(plane, two_loomos):
    closed = dataclasses.replace(APARTMENT, walls=(*APARTMENT.walls, Box("door", 400, 750, 5, 60, 250)))
    service = EvaluationService(
        plane.world, plane.resources, plane.transactions, catalogue=plane.catalogue, apartment=closed
    )
    verdict = await service.evaluate(
        tx(task("LoomoDrive", location="bedroom"), attributes={"prefer_robot": "loomo-1"})
    )
    assert [r.code for r in verdict.reasons] == [FailureCode.UNREACHABLE]


async def test_driving_through_a_parked_robot_is_a_collision(plane, add_loomo):
    await add_loomo("loomo-1", x_cm=250.0, y_cm=250.0)
    await add_loomo("loomo-2", x_cm=500.0, y_cm=250.0, theta_deg=90.0)  # parked in the hallway
    await eventually(lambda: len(plane.world.poses) == 2)
    verdict = await plane.evaluation.evaluate(
        tx(task("LoomoDrive", location="kitchen"), attributes={"prefer_robot": "loomo-1"})
    )
    assert [(r.code, r.task) for r in verdict.reasons] == [(FailureCode.COLLISION, 0)]
    assert "loomo-2" in verdict.reasons[0].message


async def test_without_robots_the_resources_are_unavailable(plane):
    verdict = await plane.evaluation.evaluate(tx(task("LoomoTalk", text="Anyone?")))
    assert [(r.code, r.task_list) for r in verdict.reasons] == [(FailureCode.RESOURCE_UNAVAILABLE, 0)]


async def test_two_lists_for_the_base_need_two_robots(plane, add_loomo):
    await add_loomo("loomo-1", x_cm=250.0, y_cm=250.0)
    await eventually(lambda: len(plane.world.poses) == 1)
    plan = {
        "priority": 3,
        "task_lists": [
            {"tasks": [task("LoomoDrive", location="kitchen")]},
            {"tasks": [task("LoomoRotate", degrees=10)]},
        ],
    }
    verdict = await plane.evaluation.evaluate(plan)
    assert [(r.code, r.task_list) for r in verdict.reasons] == [(FailureCode.RESOURCE_UNAVAILABLE, 1)]


async def test_two_lists_run_at_once_on_both_robots(plane, two_loomos):
    plan = {
        "priority": 3,
        "task_lists": [
            {"tasks": [task("LoomoDrive", location="T1")]},
            {"tasks": [task("LoomoDrive", location="T3")]},
        ],
    }
    verdict = await plane.evaluation.evaluate(plan)
    assert verdict.passed, verdict.reasons
    assert verdict.assignment == {"tx.0": "loomo-1", "tx.1": "loomo-2"}
    assert verdict.duration_s < sum(entry.end_s - entry.start_s for entry in verdict.trace)  # in parallel


async def test_a_plan_longer_than_the_limit_times_out(plane, two_loomos):
    service = EvaluationService(
        plane.world,
        plane.resources,
        plane.transactions,
        catalogue=plane.catalogue,
        config=EvaluationConfig(max_sim_s=5.0),
    )
    verdict = await service.evaluate(tx(task("LoomoDrive", location="T3"), task("LoomoTalk", text="Done.")))
    assert [r.code for r in verdict.reasons] == [FailureCode.TIMEOUT]


async def test_the_figure_3_6_behaviour_passes(plane, two_loomos):
    verdict = await plane.evaluation.evaluate(patrol_transaction(), figure_3_6_triggers())
    assert verdict.passed, verdict.reasons
    fall = [entry for entry in verdict.trace if entry.trigger == 2]
    assert [entry.kind for entry in fall] == ["LoomoDrive", "LoomoTalk", "LoomoWaitForUserResponse"]
    assert "event" in fall[0].note  # the fall's position is only known when it happens
    assert {entry.trigger for entry in verdict.trace} == {None, 0, 1, 2, 3}


async def test_a_trigger_with_a_bad_plan_fails_with_its_index(plane, two_loomos):
    good, bad = figure_3_6_triggers()[0], dict(figure_3_6_triggers()[0])
    bad["transaction"] = tx(task("LoomoDrive", location="attic"))
    verdict = await plane.evaluation.evaluate(triggers=[good, bad])
    assert [(r.code, r.trigger) for r in verdict.reasons] == [(FailureCode.UNKNOWN_LOCATION, 1)]


async def test_an_unknown_event_type_fails(plane, two_loomos):
    trigger = {**figure_3_6_triggers()[0], "event_type": "UfoLanded"}
    verdict = await plane.evaluation.evaluate(triggers=[trigger])
    assert [(r.code, r.trigger) for r in verdict.reasons] == [(FailureCode.INVALID_PARAMETER, 0)]


async def test_nothing_to_evaluate_is_an_error(plane):
    with pytest.raises(InvalidArgument, match="nothing to evaluate"):
        await plane.evaluation.evaluate()
