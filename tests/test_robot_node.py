"""The robot-node runtime: fencing, refusals, re-registration, in-process and over Thrift."""

from __future__ import annotations

from txrobot.shared.models import Lease, Task

from conftest import eventually


def lease(resource_id: str, epoch: int, holder: str = "someone") -> Lease:
    return Lease(resource_id=resource_id, holder=holder, epoch=epoch, priority=1)


async def test_a_node_refuses_foreign_resources_and_stale_epochs(plane, add_loomo):
    link = await add_loomo("loomo-1")
    drive = Task(kind="LoomoDrive", parameters={"location": "kitchen"})
    accepted, reason = link.start_task("r1", drive, [lease("loomo-2-base", 1)])
    assert not accepted and "not loomo-1's" in reason
    link.lease_changed(lease("loomo-1-base", 5))
    accepted, reason = link.start_task("r2", drive, [lease("loomo-1-base", 4)])
    assert not accepted and "stale lease" in reason
    accepted, _ = link.start_task("r3", drive, [lease("loomo-1-base", 5)])
    assert accepted
    accepted, reason = link.start_task("r3", drive, [lease("loomo-1-base", 5)])
    assert not accepted and "already running" in reason
    assert link.refused == 3


async def test_a_newer_lease_cancels_the_running_task(plane, add_loomo):
    """Regression: a task fenced off before its first step was never reported."""
    link = await add_loomo("loomo-1")
    results = plane.bus.subscribe("robot.loomo-1.task.result")
    far = Task(kind="LoomoDrive", parameters={"x_cm": 100_000.0, "y_cm": 0.0})
    assert link.start_task("run", far, [lease("loomo-1-base", 1)])[0]
    link.lease_changed(lease("loomo-1-base", 2))
    result = await results.get(timeout=2)
    assert result.payload["run_id"] == "run" and result.payload["status"] == "cancelled"


async def test_a_node_registers_again_when_the_server_forgot_it(plane, add_loomo):
    """Regression: after a gateway restart, nodes kept beating into UnknownRobot and stayed offline."""
    await add_loomo("loomo-1")
    await plane.resources.unregister_robot("loomo-1")

    async def back():
        return "loomo-1" in await plane.resources.robots()

    await eventually(back, timeout=2)


async def test_a_thrift_node_registers_again_when_the_server_forgot_it(plane, thrift_loomo):
    await thrift_loomo("loomo-1")
    await plane.resources.unregister_robot("loomo-1")

    async def back():
        return "loomo-1" in await plane.resources.robots()

    await eventually(back, timeout=2)


async def test_a_crashed_node_reports_nothing(plane, add_loomo):
    link = await add_loomo("loomo-1")
    results = plane.bus.subscribe("robot.loomo-1.task.result")
    far = Task(kind="LoomoDrive", parameters={"x_cm": 100_000.0, "y_cm": 0.0})
    assert link.start_task("run", far, [lease("loomo-1-base", 1)])[0]
    await link.crash()
    assert results.qsize() == 0
