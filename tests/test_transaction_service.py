"""Transaction service: validation, lifecycle, scheduling, take-over, failures, emergency stop."""

from __future__ import annotations

import asyncio

import pytest

from txrobot.services.exceptions import (
    DuplicateId,
    EmptyTransaction,
    InvalidArgument,
    InvalidPriority,
    InvalidTransition,
    UnknownTaskKind,
    UnknownTransaction,
)
from txrobot.shared.loomo import LoomoLimits
from txrobot.shared.models import TransactionState

from conftest import eventually

QUEUED, RUNNING, FINISHED, ABORTED, REMOVED = (
    TransactionState.QUEUED,
    TransactionState.RUNNING,
    TransactionState.FINISHED,
    TransactionState.ABORTED,
    TransactionState.REMOVED,
)


def task(kind: str, **parameters):
    return {"kind": kind, "parameters": parameters}


def tx(*lists, priority: int = 1, **extra):
    return {"priority": priority, "task_lists": [{"tasks": list(tasks)} for tasks in lists], **extra}


def drive(location: str = "kitchen"):
    return task("LoomoDrive", location=location)


def long_drive():
    # 100 m at 1 m/s, scaled by 0.01: one second, long enough to be preempted.
    return task("LoomoDrive", x_cm=10_000.0, y_cm=0.0)


@pytest.mark.parametrize(
    ("body", "error", "match"),
    [
        pytest.param(tx(), EmptyTransaction, "at least one task list", id="no-task-lists"),
        pytest.param(tx([]), EmptyTransaction, "no tasks", id="empty-task-list"),
        pytest.param(tx([task("Fly")]), UnknownTaskKind, "Fly", id="unknown-task"),
        pytest.param(tx([drive()], priority=101), InvalidPriority, "outside", id="priority-too-high"),
        pytest.param(tx([drive()], priority=-1), InvalidPriority, "outside", id="priority-negative"),
        pytest.param(tx([task("Wait", seconds=-1)]), InvalidArgument, "seconds", id="bad-wait"),
        pytest.param(tx([task("Wait", seconds="soon")]), InvalidArgument, "seconds", id="wait-not-a-number"),
        pytest.param(
            tx([drive()], attributes={"speed": "1"}), InvalidArgument, "unknown attribute", id="attribute"
        ),
        pytest.param(
            tx([drive()], attributes={"prefer_robot": ""}),
            InvalidArgument,
            "robot id",
            id="attribute-argument",
        ),
        pytest.param(tx([task("EmergencyStop"), drive()]), InvalidArgument, "only task", id="estop-mixed"),
        pytest.param({"priority": "high", "task_lists": []}, InvalidArgument, "priority", id="wrong-type"),
        pytest.param(
            {"task_lists": [{"tasks": [{"kind": 3}]}]}, InvalidArgument, "kind", id="kind-not-string"
        ),
        pytest.param(
            tx([{"kind": "LoomoDrive", "resources": ["LoomoVoice"]}]), InvalidArgument, "needs", id="res"
        ),
        pytest.param(tx(*[[drive()]] * 17), InvalidArgument, "at most 16", id="too-many-lists"),
        pytest.param(tx([drive()], id="bad id"), InvalidArgument, "invalid transaction id", id="bad-id"),
    ],
)
async def test_bad_transactions_are_refused_and_nothing_is_queued(plane, body, error, match):
    events = plane.bus.subscribe("transaction.*")
    with pytest.raises(error, match=match):
        await plane.transactions.register(body)
    assert await plane.transactions.list() == []
    assert events.qsize() == 0


async def test_duplicate_ids_are_refused(plane):
    await plane.transactions.register(tx([drive()], id="mine"))
    with pytest.raises(DuplicateId):
        await plane.transactions.register(tx([drive()], id="mine"))


async def test_lifecycle_queued_running_finished_with_events(plane, add_loomo):
    await add_loomo("loomo-1")
    events = plane.bus.subscribe("transaction.*")
    tasks = plane.bus.subscribe("task.*")
    registered = await plane.transactions.register(tx([drive(), task("LoomoTalk", text="I am here")]))
    assert registered.state is QUEUED and registered.id
    done = await plane.transactions.wait(registered.id, timeout=3)
    assert done.state is FINISHED and done.leased == ["loomo-1-base", "loomo-1-voice"]
    assert [(await events.get()).type for _ in range(3)] == [
        "transaction.queued",
        "transaction.running",
        "transaction.finished",
    ]
    kinds = [(e.type, e.payload["kind"]) for e in [await tasks.get() for _ in range(4)]]
    assert kinds == [
        ("task.started", "LoomoDrive"),
        ("task.finished", "LoomoDrive"),
        ("task.started", "LoomoTalk"),
        ("task.finished", "LoomoTalk"),
    ]
    assert await plane.resources.leases() == []


async def test_task_lists_run_concurrently_on_different_robots(plane, add_loomo):
    one, two = await add_loomo("loomo-1"), await add_loomo("loomo-2")
    registered = await plane.transactions.register(tx([drive("kitchen")], [drive("bedroom")]))
    done = await plane.transactions.wait(registered.id, timeout=3)
    assert done.state is FINISHED
    assert {one.node.log[0][1]["location"], two.node.log[0][1]["location"]} == {"kitchen", "bedroom"}


async def test_a_task_list_takes_its_resources_from_one_robot(plane, add_loomo):
    await add_loomo("loomo-1")
    await add_loomo("loomo-2")
    await plane.resources.acquire("someone", ["loomo-1-voice"], 50)
    registered = await plane.transactions.register(tx([drive(), task("LoomoTalk", text="hi")]))
    done = await plane.transactions.wait(registered.id, timeout=3)
    assert done.leased == ["loomo-2-base", "loomo-2-voice"]


async def test_queue_runs_by_priority_then_first_come(plane, add_loomo):
    await add_loomo("loomo-1")
    blocker = await plane.transactions.register(tx([long_drive()], priority=100))
    await eventually(lambda: plane.transactions.queued_count() == 0)
    order = []
    ids = {}
    for name, priority in [("low", 1), ("high-a", 5), ("mid", 3), ("high-b", 5)]:
        registered = await plane.transactions.register(tx([drive()], priority=priority, label=name))
        ids[registered.id] = name
    starts = plane.bus.subscribe("transaction.running")
    await plane.transactions.abort(blocker.id)
    while len(order) < 4:
        event = await asyncio.wait_for(starts.get(), 3)
        order.append(ids[event.payload["transaction"]["id"]])
    assert order == ["high-a", "high-b", "mid", "low"]


async def test_remove_only_queued_and_abort_only_running(plane, add_loomo):
    await add_loomo("loomo-1")
    running = await plane.transactions.register(tx([long_drive()], priority=10))
    queued = await plane.transactions.register(tx([drive()], priority=1))
    await eventually(lambda: plane.transactions.queued_count() == 1)
    with pytest.raises(InvalidTransition, match=r"remove: transaction .* is running"):
        await plane.transactions.remove(running.id)
    with pytest.raises(InvalidTransition, match=r"abort: transaction .* is queued"):
        await plane.transactions.abort(queued.id)
    removed = await plane.transactions.remove(queued.id)
    assert removed.state is REMOVED
    with pytest.raises(InvalidTransition, match="remove"):
        await plane.transactions.remove(queued.id)
    with pytest.raises(UnknownTransaction):
        await plane.transactions.abort("nope")


async def test_abort_cancels_the_robot_task_and_frees_every_lease(plane, add_loomo):
    link = await add_loomo("loomo-1")
    results = plane.bus.subscribe("robot.loomo-1.task.result")
    running = await plane.transactions.register(tx([long_drive()], [task("LoomoTalk", text="a " * 200)]))
    await eventually(lambda: len(link.node.log) == 2)
    aborted = await plane.transactions.abort(running.id, "user changed their mind")
    assert aborted.state is ABORTED and aborted.reason == "user changed their mind"
    await plane.transactions.wait(running.id, timeout=3)
    assert await plane.resources.leases() == []
    statuses = {(await results.get()).payload["status"] for _ in range(2)}
    assert statuses == {"cancelled"}


async def test_a_failing_task_aborts_the_transaction_and_its_other_lists(plane, add_loomo):
    # This head turns less than the spec's (which the submission checks), so the robot refuses pitch 50.
    link = await add_loomo("loomo-1", limits=LoomoLimits(head_pitch_deg=(-10.0, 10.0)))
    registered = await plane.transactions.register(
        tx([long_drive()], [task("LoomoRotateHead", pitch=50, yaw=0)])  # pitch beyond this head's limit
    )
    done = await plane.transactions.wait(registered.id, timeout=3)
    assert done.state is ABORTED
    assert "LoomoRotateHead" in done.reason and "pitch" in done.reason
    assert await plane.resources.leases() == []
    assert link.node.x_cm < 10_000  # the drive was cancelled, not completed


async def test_higher_priority_takes_over_and_the_victim_is_fenced(plane, add_loomo):
    link = await add_loomo("loomo-1")
    low = await plane.transactions.register(tx([long_drive()], priority=1))
    await eventually(lambda: link.node.log)
    (old_lease,) = await plane.resources.leases(low.id)
    high = await plane.transactions.register(tx([drive("T1")], priority=9))
    victim = await plane.transactions.wait(low.id, timeout=3)
    assert victim.state is ABORTED and victim.reason == f"taken over by {high.id}"
    assert (await plane.transactions.wait(high.id, timeout=3)).state is FINISHED
    assert link.fence.newest("loomo-1-base") > old_lease.epoch
    # A late command under the displaced lease is refused by the node.
    reply = await plane.bus.request(
        "robot.loomo-1.task.start",
        {"run_id": "late", "task": drive(), "leases": [old_lease.model_dump(mode="json")]},
        timeout=1,
    )
    assert reply.payload["accepted"] is False and "stale lease" in reply.payload["reason"]


async def test_equal_priority_never_takes_over(plane, add_loomo):
    await add_loomo("loomo-1")
    first = await plane.transactions.register(tx([long_drive()], priority=5))
    second = await plane.transactions.register(tx([drive()], priority=5))
    await asyncio.sleep(0.2)
    assert (await plane.transactions.get(first.id)).state is RUNNING
    assert (await plane.transactions.get(second.id)).state is QUEUED


async def test_take_over_prefers_fewest_dangling_resources(plane, add_loomo):
    await add_loomo("loomo-1")
    await add_loomo("loomo-2")
    # loomo-1: a transaction holding base and voice; loomo-2: one holding only the base.
    both = await plane.transactions.register(
        tx([long_drive(), task("LoomoTalk", text="x")], priority=1, attributes={"prefer_robot": "loomo-1"})
    )
    await eventually(lambda: plane.transactions.queued_count() == 0)
    base_only = await plane.transactions.register(tx([long_drive()], priority=1))
    await eventually(lambda: plane.transactions.queued_count() == 0)
    assert (await plane.transactions.get(both.id)).leased[0].startswith("loomo-1")
    high = await plane.transactions.register(tx([drive()], priority=9))
    await eventually(lambda: plane.transactions.queued_count() == 0)
    assert (await plane.transactions.get(base_only.id)).state is ABORTED
    assert (await plane.transactions.get(both.id)).state is RUNNING
    assert (await plane.transactions.get(high.id)).leased == ["loomo-2-base"]


async def test_take_over_prefers_the_lowest_priority(plane, add_loomo):
    await add_loomo("loomo-1")
    await add_loomo("loomo-2")
    p5 = await plane.transactions.register(
        tx([long_drive()], priority=5, attributes={"prefer_robot": "loomo-1"})
    )
    p3 = await plane.transactions.register(tx([long_drive()], priority=3))
    await eventually(lambda: plane.transactions.queued_count() == 0)
    await plane.transactions.register(tx([drive()], priority=9))
    await eventually(lambda: plane.transactions.queued_count() == 0)
    assert (await plane.transactions.get(p3.id)).state is ABORTED
    assert (await plane.transactions.get(p5.id)).state is RUNNING


async def test_attribute_weight_chooses_between_free_robots(plane, add_loomo):
    await add_loomo("loomo-1")
    two = await add_loomo("loomo-2")
    registered = await plane.transactions.register(tx([drive()], attributes={"prefer_robot": "loomo-2"}))
    await plane.transactions.wait(registered.id, timeout=3)
    assert two.node.log == [("LoomoDrive", {"location": "kitchen"})]


async def test_a_robot_going_offline_aborts_its_transaction_and_the_other_keeps_working(plane, add_loomo):
    one = await add_loomo("loomo-1")
    two = await add_loomo("loomo-2")
    lost = await plane.transactions.register(tx([long_drive()], attributes={"prefer_robot": "loomo-1"}))
    kept = await plane.transactions.register(
        tx([drive("T1"), drive("T2")], attributes={"prefer_robot": "loomo-2"})
    )
    await eventually(lambda: one.node.log and two.node.log)
    await one.crash()  # the node dies: no heartbeats, no results
    aborted = await plane.transactions.wait(lost.id, timeout=3)
    assert aborted.state is ABORTED and "offline" in aborted.reason
    assert (await plane.transactions.wait(kept.id, timeout=3)).state is FINISHED
    assert await plane.resources.leases() == []


async def test_a_transaction_waits_while_its_resources_are_offline(plane, add_loomo):
    link = await add_loomo("loomo-1")
    await link.crash()

    async def offline():
        return (await plane.resources.get("loomo-1-base")).state.value == "offline"

    await eventually(offline)
    queued = await plane.transactions.register(tx([drive()]))
    await asyncio.sleep(0.2)
    assert (await plane.transactions.get(queued.id)).state is QUEUED
    await plane.add_robot(link.node)  # the robot comes back: registers again and beats
    assert (await plane.transactions.wait(queued.id, timeout=3)).state is FINISHED


async def test_wait_tasks_run_without_a_robot(plane):
    registered = await plane.transactions.register(tx([task("Wait", seconds=0.01)]))
    assert (await plane.transactions.wait(registered.id, timeout=2)).state is FINISHED


async def test_emergency_stop_outranks_everything_and_stops_every_base(plane, add_loomo):
    one, two = await add_loomo("loomo-1"), await add_loomo("loomo-2")
    a = await plane.transactions.register(tx([long_drive()], priority=100))
    b = await plane.transactions.register(tx([long_drive()], priority=100))
    await eventually(lambda: one.node.log and two.node.log)
    waiting = await plane.transactions.register(tx([drive()], priority=50))
    talk = await plane.transactions.register(tx([task("LoomoTalk", text="still talking")], priority=1))
    stop = await plane.transactions.emergency_stop()
    assert stop.priority == plane.transactions.config.emergency_priority
    assert (await plane.transactions.wait(stop.id, timeout=3)).state is FINISHED
    for victim in (a, b):
        assert (await plane.transactions.get(victim.id)).reason == "emergency stop"
    assert (await plane.transactions.get(waiting.id)).state is REMOVED
    assert (await plane.transactions.wait(talk.id, timeout=3)).state is FINISHED
    assert one.node.stopped == 1 and two.node.stopped == 1
    assert one.node.x_cm < 10_000 and two.node.x_cm < 10_000


async def test_emergency_stop_with_no_robot_finishes(plane):
    stop = await plane.transactions.emergency_stop()
    assert (await plane.transactions.wait(stop.id, timeout=2)).state is FINISHED


async def test_history_is_bounded(plane):
    plane.transactions.config.history = 3
    ids = [(await plane.transactions.register(tx([task("Wait", seconds=0)]))).id for _ in range(5)]
    for tx_id in ids[-1:]:
        await plane.transactions.wait(tx_id, timeout=2)
    await eventually(lambda: len(plane.transactions._history) <= 3)
    with pytest.raises(UnknownTransaction):
        await plane.transactions.get(ids[0])


async def test_stop_aborts_running_transactions_and_frees_leases(plane, add_loomo):
    await add_loomo("loomo-1")
    running = await plane.transactions.register(tx([long_drive()]))
    await eventually(lambda: plane.transactions.queued_count() == 0)
    await plane.transactions.stop()
    done = await plane.transactions.get(running.id)
    assert done.state is ABORTED and "stopped" in done.reason
    assert await plane.resources.leases() == []


async def test_distance_attribute_sends_the_closer_robot(plane, add_loomo):
    await add_loomo("loomo-1", x_cm=100.0, y_cm=100.0)
    near = await add_loomo("loomo-2", x_cm=700.0, y_cm=300.0)
    await eventually(lambda: len(plane.world.poses) == 2)
    registered = await plane.transactions.register(tx([drive("kitchen")], attributes={"distance": ""}))
    await plane.transactions.wait(registered.id, timeout=3)
    assert near.node.log == [("LoomoDrive", {"location": "kitchen"})]


async def test_distance_follows_a_moved_location(plane, add_loomo):
    far = await add_loomo("loomo-1", x_cm=100.0, y_cm=100.0)
    await add_loomo("loomo-2", x_cm=700.0, y_cm=300.0)
    locations = await plane.parameters.get("map.locations")
    locations["kitchen"] = {"x_cm": 120.0, "y_cm": 90.0}
    await plane.parameters.set("map.locations", locations)
    await eventually(lambda: plane.world.location("kitchen") == (120.0, 90.0) and len(plane.world.poses) == 2)
    registered = await plane.transactions.register(tx([drive("kitchen")], attributes={"distance": ""}))
    await plane.transactions.wait(registered.id, timeout=3)
    assert far.node.log == [("LoomoDrive", {"location": "kitchen"})]
