"""The thesis' figure 3.6 on a simulated Loomo in MuJoCo: its camera sees the visitor, its base drives."""

from __future__ import annotations

import math

import pytest

from txrobot.examples import figure_3_6_triggers, patrol_transaction
from txrobot.shared.models import TransactionState
from txrobot.shared.robot.thrift_link import ThriftLink
from txrobot.twin import SimConfig, SimLoomo, SimWorld

from conftest import eventually

FALL_AT = {"x_cm": 700.0, "y_cm": 300.0}
FALL_DRIVE = {**FALL_AT, "frame": "global"}


@pytest.fixture
async def sim_loomo(plane):
    """One SimLoomo in the hallway, 50 times faster than real time, with a visitor not yet in the flat."""
    world = SimWorld(
        {"loomo-1": (500.0, 500.0, 0.0)}, persons={"visitor": None}, config=SimConfig(real_time_factor=50)
    )
    node = SimLoomo("loomo-1", world, locations=lambda: plane.world.locations)
    async with world:
        link = await plane.add_robot(node)
        node.bind(link.publish)
        yield node


def drives(loomo) -> list[dict]:
    return [params for kind, params in loomo.log if kind == "LoomoDrive"]


async def test_figure_3_6_on_the_simulated_loomo(plane, sim_loomo):
    events = plane.bus.subscribe("**", maxsize=100_000)
    for trigger in figure_3_6_triggers():
        await plane.triggers.register(trigger)
    await plane.transactions.register(patrol_transaction())

    # The patrol drives T1 -> T2 -> T3 and repeats, really moving through the doorways.
    await eventually(lambda: drives(sim_loomo)[:4] == [{"location": p} for p in ("T1", "T2", "T3", "T1")], 20)
    assert sim_loomo.body.touching is None

    # A visitor stands in the hallway: the head camera sees them on the way, the robot greets.
    sim_loomo.world.move_person("visitor", (500, 700))
    await eventually(lambda: "Hello! Nice to see you." in sim_loomo.said, 20)

    async def greeted():
        return any(
            tx.label == "greet" and tx.state is TransactionState.FINISHED
            for tx in await plane.transactions.list()
        )

    await eventually(greeted)

    # A fall preempts the patrol: drive there, ask, nobody answers -> call for help.
    await plane.bus.publish("PersonFall", FALL_AT, source="fall-camera")
    await eventually(lambda: "Calling for help now." in sim_loomo.said, 20)

    async def helped():
        return any(
            tx.label == "help" and tx.state is TransactionState.FINISHED
            for tx in await plane.transactions.list()
        )

    await eventually(helped)  # it spoke; its transaction ends just after
    assert FALL_DRIVE in drives(sim_loomo)
    assert "I saw you fall. Are you okay?" in sim_loomo.said
    x, y = plane.world.position("loomo-1")
    assert math.dist((x, y), (700, 300)) < 10  # the pose the robot published after the fall's drive

    # Then the patrol resumes from T1.
    fall_drive = drives(sim_loomo).index(FALL_DRIVE)
    await eventually(lambda: len(drives(sim_loomo)) > fall_drive + 1, 10)
    assert drives(sim_loomo)[fall_drive + 1] == {"location": "T1"}

    seen = []
    while (event := events.get_nowait()) is not None:
        seen.append(event)
    detected = [e for e in seen if e.type == "PersonDetected"]
    assert (
        detected and detected[0].payload["person"] == "visitor" and detected[0].payload["robot"] == "loomo-1"
    )
    by_label: dict[str, list] = {}
    for event in seen:
        if event.type.startswith("transaction."):
            tx = event.payload["transaction"]
            by_label.setdefault(tx["label"], []).append((tx["state"], tx["reason"]))
    assert ("finished", "") in by_label["greet"]
    assert any(state == "aborted" and "taken over by" in reason for state, reason in by_label["patrol"])
    assert [state for state, _ in by_label["fall"]] == ["queued", "running", "aborted"]
    assert [state for state, _ in by_label["help"]] == ["queued", "running", "finished"]
    assert any(e.type == "LoomoBadUserResponseReceived" for e in seen)
    failed = [e.payload for e in seen if e.type == "task.failed"]
    assert all("collision" not in str(p) and "hit" not in str(p) for p in failed), failed


async def test_the_fall_with_a_yes_does_not_call_for_help(plane, sim_loomo):
    sim_loomo.responses.append("yes")
    for trigger in figure_3_6_triggers():
        await plane.triggers.register(trigger)
    await plane.bus.publish("PersonFall", {"x_cm": 150.0, "y_cm": 150.0})

    async def fall_transactions():
        return [tx for tx in await plane.transactions.list() if tx.label == "fall"]

    fall = await eventually(fall_transactions)
    done = await plane.transactions.wait(fall[0].id, timeout=10)
    assert done.state is TransactionState.FINISHED
    assert "Calling for help now." not in sim_loomo.said


@pytest.fixture
async def thrift_sim_loomos(plane, gateway):
    """Two SimLoomos in one world, robot nodes over the Thrift robot-node protocol (as ``txrobot up``)."""
    starts = {"loomo-1": (500.0, 500.0, 0.0), "loomo-2": (850.0, 420.0, 180.0)}  # hallway, kitchen corner
    world = SimWorld(starts, persons={"visitor": None}, config=SimConfig(real_time_factor=50))
    links = []
    async with world:
        for robot in starts:
            node = SimLoomo(robot, world, locations=lambda: plane.world.locations)
            secret = plane.credentials.issue(robot)
            link = ThriftLink(node, "127.0.0.1", plane.bridge.port, heartbeat_interval=0.05, secret=secret)
            await link.start()
            node.bind(link.publish)
            links.append(link)
        await eventually(lambda: len(plane.world.poses) == 2)
        try:
            yield {link.robot: link.node for link in links}
        finally:
            for link in links:
                await link.stop()


async def test_figure_3_6_on_two_simulated_loomos_over_thrift(plane, thrift_sim_loomos):
    patrol, idle = thrift_sim_loomos["loomo-1"], thrift_sim_loomos["loomo-2"]
    for trigger in figure_3_6_triggers():
        await plane.triggers.register(trigger)
    await plane.transactions.register({**patrol_transaction(), "attributes": {"prefer_robot": "loomo-1"}})
    await eventually(lambda: drives(patrol)[:2] == [{"location": "T1"}, {"location": "T2"}], 20)

    # The fall goes to the idle Loomo in the kitchen; nobody answers, so a free voice calls for help.
    await plane.bus.publish("PersonFall", FALL_AT, source="fall-camera")
    await eventually(lambda: any("Calling for help now." in node.said for node in (patrol, idle)), 20)
    assert drives(idle) == [FALL_DRIVE] and "I saw you fall. Are you okay?" in idle.said
    patrols = [tx for tx in await plane.transactions.list() if tx.label == "patrol"]
    assert all(tx.state is not TransactionState.ABORTED for tx in patrols)  # nothing preempted the patrol
    assert math.dist(plane.world.position("loomo-2"), (700, 300)) < 10
    robots = {robot: ids for robot, ids in (await plane.resources.robots()).items()}
    assert set(robots) == {"loomo-1", "loomo-2"}
    assert all(r.state.value == "online" for r in await plane.resources.list_resources())
    assert patrol.body.touching is None and idle.body.touching is None
