"""Every task has a bounded duration, and a robot nobody holds is told to stop (issue 15).

* Each task's timeout is derived from its parameters (or its ``timeout_s``); past it the
  transaction aborts with the reason and the robot is told to cancel.
* Item 4: a robot whose heartbeats stop was never told to stop: its transaction was aborted and
  the lease freed, but no cancel was sent though the node could still be reached.
* The node runtime stops its own tasks when it cannot reach the gateway for the heartbeat timeout.
* A result on another robot's topic is not taken for the run (defence in depth for item 1).
* Task outputs are kept on the transaction; an emergency stop names every robot that did not confirm.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import AsyncIterator, Callable, Sequence
from typing import Any

import httpx
import pytest

from txrobot.services.parameters import DEFAULT_LOCATIONS
from txrobot.services.resource import ResourceConfig, ResourceService
from txrobot.services.transaction import TaskDispatcher, TransactionService
from txrobot.shared.bus import InProcessBus
from txrobot.shared.clock import ManualClock
from txrobot.shared.models import (
    Lease,
    Resource,
    RobotPose,
    Task,
    TaskResult,
    TaskStatus,
    TransactionState,
)
from txrobot.shared.robot import NodeRuntime, RobotNode
from txrobot.shared.robot.bus_protocol import publish_result
from txrobot.shared.robot.uplink import Uplink
from txrobot.twin import FakeLoomo

from conftest import TOKEN, eventually

AUTH = {"Authorization": f"Bearer {TOKEN}"}
ABORTED, FINISHED = TransactionState.ABORTED, TransactionState.FINISHED
#: 100 m; with ``time_scale=100`` a FakeLoomo needs hours for it: a drive that never finishes.
FAR = {"kind": "LoomoDrive", "parameters": {"x_cm": 10_000.0, "y_cm": 0.0}}
ENDLESS = 100.0


def one_task(kind: str, **parameters: Any) -> dict[str, Any]:
    return {"priority": 1, "task_lists": [{"tasks": [{"kind": kind, "parameters": parameters}]}]}


def spy_cancels(link: NodeRuntime) -> list[str]:
    """The run ids of every cancel command the node receives."""
    calls: list[str] = []
    original = link.cancel_task

    def cancel_task(run_id: str) -> None:
        calls.append(run_id)
        original(run_id)

    link.cancel_task = cancel_task  # type: ignore[method-assign]
    return calls


# -- the timeout of a task, derived from its parameters -------------------------------------------


class NeverFinishes(TaskDispatcher):
    """A robot that accepts every task and never reports a result."""

    def __init__(self) -> None:
        self.cancelled: list[str] = []

    async def run(self, robot: str, task: Task, leases: Sequence[Lease], run_id: str) -> TaskResult:
        try:
            await asyncio.Event().wait()
        except asyncio.CancelledError:
            self.cancelled.append(run_id)
            raise
        raise AssertionError("unreachable")


@pytest.fixture
async def stuck() -> AsyncIterator[tuple[ManualClock, TransactionService, NeverFinishes]]:
    """A transaction service on a manual clock whose one robot (at 0, 0) never finishes a task."""
    clock = ManualClock()
    bus = InProcessBus(clock)
    resources = ResourceService(bus, clock=clock, config=ResourceConfig(heartbeat_timeout=1e6))
    robot = NeverFinishes()
    service = TransactionService(
        bus,
        resources,
        clock=clock,
        dispatcher=robot,
        locations=lambda: DEFAULT_LOCATIONS,
        positions=lambda _robot: (0.0, 0.0),
    )
    await resources.register_robot("loomo-1", FakeLoomo("loomo-1").resources())
    await resources.start()
    await service.start()
    yield clock, service, robot
    await service.stop()
    await resources.stop()


@pytest.mark.parametrize(
    ("kind", "parameters", "limit_s"),
    [
        pytest.param("LoomoRotate", {"degrees": -90}, 90 / 90 * 3 + 10, id="rotate: degrees / yaw rate"),
        pytest.param("LoomoTalk", {"text": "one two three four"}, 4 * 0.35 * 3 + 10, id="talk: words"),
        pytest.param("LoomoRotateHead", {"pitch": 10, "yaw": 0}, 5 * 3 + 10, id="head"),
        pytest.param("LoomoWaitForUserResponse", {"timeout": 4}, 4 + 10, id="user: its timeout"),
        pytest.param("LoomoWaitForUserResponse", {}, 10 + 10, id="user: the default timeout"),
        pytest.param("LoomoDrive", {"x_cm": 300, "y_cm": 0, "frame": "local"}, 3 * 2 * 3 + 10, id="local"),
        pytest.param("LoomoDrive", {"x_cm": 400, "y_cm": 300}, 5 * 2 * 3 + 10, id="global: from the pose"),
        pytest.param("LoomoDrive", {"location": "T1"}, math.hypot(150, 150) * 2 / 100 * 3 + 10, id="named"),
        pytest.param("LoomoRotate", {"degrees": 3600, "timeout_s": 7.5}, 7.5, id="timeout_s overrides"),
    ],
)
async def test_a_task_that_never_finishes_fails_after_the_timeout_its_parameters_give(
    stuck, kind, parameters, limit_s
):
    clock, service, robot = stuck
    registered = await service.register(one_task(kind, **parameters))
    await clock.advance(0, settle=100)  # started at t = 0
    assert (await service.get(registered.id)).state is TransactionState.RUNNING
    await clock.advance(limit_s - 0.01)
    assert (await service.get(registered.id)).state is TransactionState.RUNNING
    assert robot.cancelled == []
    await clock.advance(0.02)
    done = await service.wait(registered.id, timeout=2)
    assert done.state is ABORTED
    assert f"timed out: no result within {limit_s:g} s" in done.reason and kind in done.reason
    assert robot.cancelled == [f"{registered.id}/0/0"]
    (task,) = done.task_lists[0].tasks
    assert task.status is TaskStatus.FAILED and "timed out" in task.reason


async def test_a_drive_that_never_finishes_aborts_and_the_robot_is_told_to_cancel(plane, thrift_loomo):
    """Over Thrift: the transaction aborts with the reason and the node gets ``cancelTask``."""
    link = await thrift_loomo("loomo-1", time_scale=ENDLESS)
    cancels = spy_cancels(link)
    drive = {**FAR, "parameters": {**FAR["parameters"], "timeout_s": 0.3}}
    registered = await plane.transactions.register({"priority": 1, "task_lists": [{"tasks": [drive]}]})
    done = await plane.transactions.wait(registered.id, timeout=5)
    assert done.state is ABORTED and "LoomoDrive on loomo-1 failed: timed out" in done.reason
    assert cancels == [f"{registered.id}/0/0"]
    await eventually(lambda: not link._running)
    assert link.node.x_cm < 10_000.0
    assert await plane.resources.leases() == []


# -- item 4: a robot whose heartbeats stop is told to stop --------------------------------------


async def _lost(robot: str) -> None:
    """A heartbeat that never arrives (the node believes it went out)."""


async def _heartbeats_stop_mid_drive(plane, link: NodeRuntime) -> None:
    cancels = spy_cancels(link)
    registered = await plane.transactions.register({"priority": 1, "task_lists": [{"tasks": [FAR]}]})
    await eventually(lambda: link.node.log)
    link.uplink.heartbeat = _lost  # type: ignore[method-assign] - the node still hears commands
    done = await plane.transactions.wait(registered.id, timeout=5)
    assert done.state is ABORTED and "went offline" in done.reason
    await eventually(lambda: cancels == [f"{registered.id}/0/0"])
    await eventually(lambda: not link._running)
    assert link.node.x_cm < 10_000.0


async def test_a_robot_whose_heartbeats_stop_is_told_to_cancel_its_task(plane, thrift_loomo):
    """Item 4 (over Thrift): the transaction was aborted and the lease freed, but the robot kept driving."""
    await _heartbeats_stop_mid_drive(plane, await thrift_loomo("loomo-1", time_scale=ENDLESS))


async def test_an_in_process_robot_whose_heartbeats_stop_is_told_to_cancel_its_task(plane, add_loomo):
    await _heartbeats_stop_mid_drive(plane, await add_loomo("loomo-1", time_scale=ENDLESS))


# -- the node stops its own tasks when it cannot reach the gateway ---------------------------------


class Unreachable(ConnectionError):
    pass


class FlakyUplink(Uplink):
    """An uplink that works until ``up`` is False; it records every result the node tried to send."""

    def __init__(self) -> None:
        self.up = True
        self.results: list[TaskResult] = []

    def _reach(self) -> None:
        if not self.up:
            raise Unreachable("the gateway cannot be reached")

    async def register(self, robot: str, resources: Sequence[Resource]) -> list[Resource]:
        self._reach()
        return list(resources)

    async def heartbeat(self, robot: str) -> None:
        self._reach()

    async def unregister(self, robot: str) -> None:
        self._reach()

    async def report_result(self, robot: str, result: TaskResult) -> None:
        self.results.append(result)
        self._reach()

    async def report_progress(self, robot: str, run_id: str, fraction: float, message: str) -> None:
        self._reach()

    async def publish_event(self, robot: str, event_type: str, payload: Any) -> None:
        self._reach()

    async def publish_pose(self, pose: RobotPose) -> None:
        self._reach()


def _fake_loomo() -> tuple[RobotNode, Callable[[], float]]:
    node = FakeLoomo("loomo-1", time_scale=1.0)
    return node, lambda: node.x_cm


def _sim_loomo() -> tuple[RobotNode, Callable[[], float]]:
    from txrobot.twin import SimConfig, SimLoomo, SimWorld

    world = SimWorld({"loomo-1": (150.0, 150.0, 0.0)}, config=SimConfig(real_time_factor=1.0))
    node = SimLoomo("loomo-1", world, locations=lambda: DEFAULT_LOCATIONS)
    node.world_context = world  # type: ignore[attr-defined]
    return node, lambda: node.body.pose()[0]


@pytest.mark.parametrize("make", [_fake_loomo, _sim_loomo], ids=["fake-loomo", "sim-loomo"])
async def test_a_node_that_cannot_reach_the_gateway_cancels_its_running_drive(make):
    node, x_of = make()
    world = getattr(node, "world_context", None)
    if world is not None:
        await world.start()
    uplink = FlakyUplink()
    runtime = NodeRuntime(node, uplink, heartbeat_interval=0.05, gateway_timeout=0.3)
    await runtime.start()
    try:
        drive = Task(kind="LoomoDrive", parameters={"x_cm": 850.0, "y_cm": 150.0})
        base = Lease(resource_id="loomo-1-base", holder="tx-1", epoch=1, priority=1)
        assert runtime.start_task("run-1", drive, [base]) == (True, "")
        await asyncio.sleep(0.5)  # the gateway answers: the drive goes on past the timeout
        assert runtime._running
        uplink.up = False
        await eventually(lambda: not runtime._running, timeout=2)
        (result,) = uplink.results
        assert result.status is TaskStatus.CANCELLED and "gateway was unreachable" in result.reason
        stopped_at = x_of()
        await asyncio.sleep(0.2)
        assert x_of() == pytest.approx(stopped_at, abs=1.0) and stopped_at < 800.0
    finally:
        await runtime.stop()
        if world is not None:
            await world.stop()


# -- defence in depth: only the run's robot may answer for it --------------------------------------


async def test_a_result_on_another_robot_s_topic_does_not_end_the_run(plane, add_loomo):
    await add_loomo("loomo-1", time_scale=ENDLESS)
    registered = await plane.transactions.register({"priority": 1, "task_lists": [{"tasks": [FAR]}]})
    run_id = f"{registered.id}/0/0"
    await eventually(lambda: plane.transactions._dispatcher._pending.get(run_id))
    forged = TaskResult(run_id=run_id, status=TaskStatus.SUCCEEDED, output={"x_cm": 10_000.0})
    await publish_result(plane.bus, "loomo-2", forged)
    await asyncio.sleep(0.2)
    assert (await plane.transactions.get(registered.id)).state is TransactionState.RUNNING
    await publish_result(plane.bus, "loomo-1", forged)
    done = await plane.transactions.wait(registered.id, timeout=3)
    assert done.state is FINISHED and done.task_lists[0].tasks[0].output == {"x_cm": 10_000.0}


# -- item 11: task outputs on the transaction; an emergency stop names who did not confirm -------------


async def test_task_outputs_and_statuses_are_readable_over_rest(plane, gateway, thrift_loomo):
    await thrift_loomo("loomo-1")
    body = {
        "priority": 1,
        "task_lists": [
            {
                "tasks": [
                    {"kind": "LoomoDrive", "parameters": {"location": "T1"}},
                    {"kind": "LoomoTalk", "parameters": {"text": "I am at T1."}},
                ]
            }
        ],
    }
    async with httpx.AsyncClient(base_url=gateway.url, timeout=10) as http:
        created = await http.post("/transactions", json=body, headers=AUTH)
        assert created.status_code == 201, created.text
        assert [t["status"] for t in created.json()["task_lists"][0]["tasks"]] == [None, None]
        await plane.transactions.wait(created.json()["id"], timeout=5)
        read = (await http.get(f"/transactions/{created.json()['id']}")).json()
    drive, talk = read["task_lists"][0]["tasks"]
    assert read["state"] == "finished"
    assert drive["status"] == "succeeded" and drive["output"]["x_cm"] == pytest.approx(150.0)
    assert talk["status"] == "succeeded" and talk["output"] == {"said": "I am at T1."}


async def _never_confirm() -> None:
    await asyncio.Event().wait()


async def test_an_emergency_stop_some_robots_never_confirm_names_every_such_robot(plane, thrift_loomo):
    links = [await thrift_loomo(robot) for robot in ("loomo-1", "loomo-2", "loomo-3")]
    for link in links[1:]:
        link.node.stop_motion = _never_confirm  # type: ignore[method-assign]
    aborted = plane.bus.subscribe("transaction.aborted")
    stop = {"task_lists": [{"tasks": [{"kind": "EmergencyStop", "parameters": {"timeout_s": 0.3}}]}]}
    registered = await plane.transactions.register(stop)
    done = await plane.transactions.wait(registered.id, timeout=5)
    assert done.state is ABORTED
    assert done.reason.startswith("emergency stop not confirmed by loomo-2 (failed: timed out")
    assert "loomo-3 (failed: timed out" in done.reason and "loomo-1" not in done.reason
    (task,) = done.task_lists[0].tasks
    assert task.output == {"confirmed": ["loomo-1"], "unconfirmed": ["loomo-2", "loomo-3"]}
    event = await aborted.get(timeout=2)
    assert event.payload["transaction"]["reason"] == done.reason
