"""The async client against the real gateway (uvicorn + Thrift robot nodes on loopback)."""

from __future__ import annotations

import asyncio
import json
import socket

import httpx
import pytest
import websockets

from txrobot.client import (
    ApiError,
    AuthError,
    ConflictError,
    ConnectionFailed,
    Event,
    EventStreamClosed,
    Health,
    InvalidRequest,
    NotFoundError,
    PayloadTooLarge,
    Resource,
    ResourceState,
    Robot,
    Transaction,
    TransactionState,
    Trigger,
    TriggerMode,
    TxRobotClient,
    WaitTimeout,
)
from txrobot.services.gateway import create_app

from conftest import TOKEN, eventually

DRIVE = {"task_lists": [{"tasks": [{"kind": "LoomoDrive", "parameters": {"location": "kitchen"}}]}]}
TALK = {"task_lists": [{"tasks": [{"kind": "LoomoTalk", "parameters": {"text": "hello"}}]}]}


def waiting(seconds: float, **extra) -> dict:
    """A transaction that runs (without a robot) for ``seconds``."""
    return {"task_lists": [{"tasks": [{"kind": "Wait", "parameters": {"seconds": seconds}}]}], **extra}


@pytest.fixture
async def client(gateway):
    async with TxRobotClient(gateway.url, TOKEN, timeout=5.0) as api:
        yield api


@pytest.fixture
async def anonymous(gateway):
    async with TxRobotClient(gateway.url, timeout=5.0) as api:
        yield api


def closed_port() -> int:
    """A loopback port nothing listens on."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


# -- reads -------------------------------------------------------------------


async def test_health_resources_and_robots_are_typed(client, thrift_loomo):
    assert (await client.health()).robots == 0
    await thrift_loomo("loomo-1")
    health = await client.health()
    assert isinstance(health, Health) and health.status == "ok" and health.robots == 1
    assert health.robot_port > 0

    resources = await client.resources()
    assert resources and all(isinstance(r, Resource) for r in resources)
    assert {r.kind for r in resources} >= {"LoomoBase", "LoomoVoice"}
    assert await client.resources(robot="loomo-1") == resources
    with pytest.raises(NotFoundError):
        await client.resources(robot="nobody")
    one = await client.resource(resources[0].id)
    assert one.id == resources[0].id and one.state is ResourceState.ONLINE

    robots = await client.robots()
    assert [r.id for r in robots] == ["loomo-1"] and isinstance(robots[0], Robot)
    robot = await client.robot("loomo-1")
    assert robot.online is True and {r.id for r in robot.resources} == {r.id for r in resources}
    with pytest.raises(NotFoundError) as caught:
        await client.robot("nobody")
    assert caught.value.type == "UnknownRobot"


# -- transactions --------------------------------------------------------------


async def test_submit_wait_get_and_list_transactions(client, thrift_loomo):
    await thrift_loomo("loomo-1")
    queued = await client.submit_transaction({**DRIVE, "label": "to the kitchen", "priority": 3})
    assert isinstance(queued, Transaction) and queued.id and queued.priority == 3
    assert queued.state in (TransactionState.QUEUED, TransactionState.RUNNING)

    done = await client.wait_transaction(queued.id, timeout=5)
    assert done.state is TransactionState.FINISHED and done.label == "to the kitchen"
    assert (await client.transaction(queued.id)).state is TransactionState.FINISHED

    model = Transaction.model_validate({**TALK, "label": "as a model"})
    second = await client.submit_transaction(model)
    assert second.label == "as a model"
    await client.wait_transaction(second.id, timeout=5)

    ids = [t.id for t in await client.transactions()]
    assert ids[-2:] == [queued.id, second.id]
    assert [t.id for t in await client.transactions(TransactionState.FINISHED)][-2:] == ids[-2:]
    assert [t.id for t in await client.transactions("finished", limit=1)] == [second.id]
    assert await client.transactions(state="running") == []


async def test_a_fetched_transaction_can_be_submitted_again(client):
    """Server-set fields (state, reason, leased, times) are left out of a submitted model."""
    first = await client.submit_transaction(waiting(0.01))
    ended = await client.wait_transaction(first.id, timeout=5)
    again = await client.submit_transaction(ended.model_copy(update={"id": ""}))
    assert again.id != first.id
    assert (await client.wait_transaction(again.id, timeout=5)).state is TransactionState.FINISHED


async def test_remove_a_queued_transaction_and_abort_a_running_one(client):
    # Without robots a drive stays queued; a Wait runs at once.
    queued = await client.submit_transaction(DRIVE)
    removed = await client.remove_transaction(queued.id)
    assert removed.state is TransactionState.REMOVED
    assert (await client.wait_transaction(queued.id, timeout=2)).state is TransactionState.REMOVED

    running = await client.submit_transaction(waiting(30))
    await eventually(lambda: _state_is(client, running.id, TransactionState.RUNNING), timeout=3)
    aborted = await client.abort_transaction(running.id, reason="changed my mind")
    assert aborted.state is TransactionState.ABORTED and aborted.reason == "changed my mind"

    other = await client.submit_transaction(waiting(30))
    await eventually(lambda: _state_is(client, other.id, TransactionState.RUNNING), timeout=3)
    assert (await client.abort_transaction(other.id)).reason  # the server's default reason


async def _state_is(client: TxRobotClient, tx_id: str, state: TransactionState) -> bool:
    return (await client.transaction(tx_id)).state is state


async def test_estop_stops_the_robots(client, thrift_loomo):
    await thrift_loomo("loomo-1")
    drive = await client.submit_transaction(
        {"task_lists": [{"tasks": [{"kind": "LoomoDrive", "parameters": {"location": "bedroom"}}]}]}
    )
    stop = await client.estop()
    assert isinstance(stop, Transaction) and stop.priority > 100
    assert (await client.wait_transaction(stop.id, timeout=5)).state is TransactionState.FINISHED
    assert (await client.wait_transaction(drive.id, timeout=5)).state in (
        TransactionState.ABORTED,
        TransactionState.REMOVED,
        TransactionState.FINISHED,
    )


async def test_wait_transaction_polls_without_a_token(client, anonymous):
    tx = await client.submit_transaction(waiting(0.1))
    assert (await anonymous.wait_transaction(tx.id, timeout=5, poll_interval=0.02)).state is (
        TransactionState.FINISHED
    )


async def test_wait_transaction_times_out_with_the_last_state(client):
    tx = await client.submit_transaction(waiting(30))
    with pytest.raises(WaitTimeout) as caught:
        await client.wait_transaction(tx.id, timeout=0.3)
    assert isinstance(caught.value, TimeoutError)
    assert caught.value.transaction.id == tx.id
    assert "still" in str(caught.value) and tx.id in str(caught.value)
    await client.abort_transaction(tx.id)


# -- triggers, parameters, publishing ------------------------------------------------


async def test_triggers_register_list_get_remove(client):
    greet = await client.submit_trigger(
        {"label": "greet", "event_type": "PersonDetected", "mode": "permanent", "transaction": TALK}
    )
    assert isinstance(greet, Trigger) and greet.id and greet.mode is TriggerMode.PERMANENT
    model = Trigger.model_validate(
        {"event_type": "PersonFall", "label": "help", "transaction": Transaction.model_validate(TALK)}
    )
    helper = await client.submit_trigger(model)
    assert [t.id for t in await client.triggers()] == [greet.id, helper.id]
    assert (await client.trigger(greet.id)).label == "greet"
    assert (await client.remove_trigger(greet.id)).id == greet.id
    assert [t.id for t in await client.triggers()] == [helper.id]
    with pytest.raises(NotFoundError):
        await client.trigger(greet.id)


async def test_http_publish_fires_a_trigger(client):
    trigger = await client.submit_trigger(
        {"event_type": "PersonDetected", "filter": {"person": "visitor"}, "transaction": waiting(0.01)}
    )
    event = await client.publish("PersonDetected", {"person": "visitor"})
    assert isinstance(event, Event) and event.seq > 0 and event.source == "api"
    fired = await eventually(lambda: _fired(client, trigger.id), timeout=3)
    assert fired


async def _fired(client: TxRobotClient, trigger_id: str) -> bool:
    try:
        return (await client.trigger(trigger_id)).fired == 1
    except NotFoundError:  # a "once" trigger is removed after it fired
        return True


async def test_parameters_list_get_set(client):
    values = await client.parameters()
    assert "heartbeat.timeout" in values and "map.locations" in values
    assert await client.parameter("heartbeat.timeout") == values["heartbeat.timeout"]
    assert await client.set_parameter("heartbeat.timeout", 0.5) == 0.5
    assert await client.parameter("heartbeat.timeout") == 0.5
    with pytest.raises(InvalidRequest) as caught:
        await client.set_parameter("heartbeat.timeout", -1)
    assert caught.value.status == 422 and caught.value.type == "InvalidParameterValue"
    with pytest.raises(NotFoundError) as missing:
        await client.parameter("no.such")
    assert missing.value.type == "UnknownParameter"


# -- typed errors ---------------------------------------------------------------------


async def test_401_without_or_with_a_wrong_token(gateway, anonymous):
    with pytest.raises(AuthError) as caught:
        await anonymous.submit_transaction(TALK)
    assert caught.value.status == 401 and caught.value.type == "Unauthorized"
    assert "bearer token" in caught.value.message
    async with TxRobotClient(gateway.url, "wrong") as wrong:
        with pytest.raises(AuthError):
            await wrong.estop()
        assert (await wrong.health()).status == "ok"  # reads stay open


async def test_404_names_the_missing_object(client):
    with pytest.raises(NotFoundError) as caught:
        await client.transaction("tx-999")
    error = caught.value
    assert (error.status, error.type) == (404, "UnknownTransaction") and "tx-999" in error.message
    assert "tx-999" in str(error) and "404" in str(error)
    for call in (
        client.remove_transaction("tx-999"),
        client.abort_transaction("tx-999"),
        client.resource("nope"),
        client.remove_trigger("nope"),
    ):
        with pytest.raises(NotFoundError):
            await call


async def test_409_when_removing_a_running_transaction(client):
    tx = await client.submit_transaction(waiting(30))
    await eventually(lambda: _state_is(client, tx.id, TransactionState.RUNNING), timeout=3)
    with pytest.raises(ConflictError) as caught:
        await client.remove_transaction(tx.id)
    assert caught.value.status == 409 and caught.value.message
    await client.abort_transaction(tx.id)
    with pytest.raises(ConflictError):
        await client.abort_transaction(tx.id)  # not running any more


async def test_422_bad_priority_unknown_task_kind_and_malformed_body(client):
    with pytest.raises(InvalidRequest) as priority:
        await client.submit_transaction({**TALK, "priority": 500})
    assert (priority.value.status, priority.value.type) == (422, "InvalidPriority")
    assert "500" in priority.value.message

    with pytest.raises(InvalidRequest) as kind:
        await client.submit_transaction({"task_lists": [{"tasks": [{"kind": "Fly"}]}]})
    assert kind.value.type == "UnknownTaskKind" and "Fly" in kind.value.message

    with pytest.raises(InvalidRequest) as malformed:
        await client.submit_transaction({"priority": 1})
    assert malformed.value.type == "ValidationError" and malformed.value.field == "body.task_lists"
    assert malformed.value.details and malformed.value.details[0]["loc"] == ["body", "task_lists"]

    with pytest.raises(InvalidRequest) as trigger:
        await client.submit_trigger({"event_type": "NoSuchEvent", "transaction": TALK})
    assert trigger.value.type == "UnknownEventType"
    with pytest.raises(InvalidRequest) as system_topic:
        await client.publish("transaction.finished", {})
    assert system_topic.value.field == "type"


async def test_413_for_a_body_over_the_limit(client):
    huge = {"task_lists": [{"tasks": [{"kind": "LoomoTalk", "parameters": {"text": "x" * (2 << 20)}}]}]}
    with pytest.raises(PayloadTooLarge) as caught:
        await client.submit_transaction(huge)
    assert caught.value.status == 413 and isinstance(caught.value, InvalidRequest)
    assert "bytes" in caught.value.message


async def test_an_unreachable_server_raises_connection_failed():
    url = f"http://127.0.0.1:{closed_port()}"
    async with TxRobotClient(url, TOKEN, timeout=2) as client:
        with pytest.raises(ConnectionFailed) as caught:
            await client.health()
        assert isinstance(caught.value.__cause__, httpx.ConnectError)
        assert url in str(caught.value) and caught.value.status is None
        with pytest.raises(ConnectionFailed):
            async with client.events():
                pass
    assert issubclass(ConnectionFailed, ApiError)


async def test_a_client_on_an_asgi_transport(plane):
    transport = httpx.ASGITransport(create_app(plane, TOKEN))
    async with TxRobotClient("http://txrobot.test", TOKEN, transport=transport) as client:
        tx = await client.submit_transaction(waiting(0.01))
        assert (await client.wait_transaction(tx.id, timeout=5, poll_interval=0.02)).state is (
            TransactionState.FINISHED
        )


def test_bad_arguments_fail_locally():
    with pytest.raises(ValueError):
        TxRobotClient("127.0.0.1:8765")
    with pytest.raises(ValueError):
        TxRobotClient("http://")


async def test_empty_ids_fail_locally(client):
    with pytest.raises(ValueError):
        await client.transaction("")
    with pytest.raises(TypeError):
        await client.submit_transaction(["not", "a", "transaction"])  # type: ignore[arg-type]


# -- the event stream ---------------------------------------------------------------------


async def test_events_arrive_in_order_for_a_transaction(client, thrift_loomo):
    await thrift_loomo("loomo-1")
    async with client.events(["transaction.*"]) as stream:
        assert stream.topics == ["transaction.*"]
        tx = await client.submit_transaction(DRIVE)
        seen = []
        async for event in stream:
            assert isinstance(event, Event)
            if event.payload["transaction"]["id"] == tx.id:
                seen.append(event)
            if event.type == "transaction.finished":
                break
    assert [e.type for e in seen] == ["transaction.queued", "transaction.running", "transaction.finished"]
    assert [e.seq for e in seen] == sorted(e.seq for e in seen)
    assert seen[-1].payload["transaction"]["state"] == "finished"


async def test_subscribe_unsubscribe_ping_and_iteration_end_on_close(client):
    stream = client.events("parameter.changed")
    async with stream:
        assert await stream.subscribe(["trigger.*"]) == ["parameter.changed", "trigger.*"]
        assert await stream.unsubscribe("parameter.changed") == ["trigger.*"]
        assert stream.topics == ["trigger.*"]
        assert await stream.ping() >= 0
        await client.set_parameter("heartbeat.timeout", 0.6)  # not subscribed any more
        trigger = await client.submit_trigger({"event_type": "PersonFall", "transaction": TALK})
        event = await stream.get(timeout=3)
        assert event.type == "trigger.registered" and event.payload["trigger"]["id"] == trigger.id
        with pytest.raises(InvalidRequest):
            await stream.subscribe(["bad pattern with spaces"])
    assert stream.closed
    assert [event async for event in stream] == []


async def test_websocket_publish_reaches_a_trigger(client, thrift_loomo):
    await thrift_loomo("loomo-1")
    await client.submit_trigger(
        {
            "event_type": "PersonDetected",
            "transaction": {
                "task_lists": [{"tasks": [{"kind": "LoomoTalk", "parameters": {"text": "$event.person"}}]}]
            },
        }
    )
    async with client.events(["trigger.fired", "PersonDetected"]) as stream:
        seq = await stream.publish("PersonDetected", {"person": "visitor"})
        published = await stream.get(timeout=3)
        assert (published.type, published.seq, published.source) == ("PersonDetected", seq, "ws")
        fired = await stream.get(timeout=3)
        assert fired.type == "trigger.fired" and fired.payload["event"] == seq
        tx_id = fired.payload["transaction"]
        with pytest.raises(InvalidRequest) as refused:
            await stream.publish("transaction.finished", {})
        assert "may not publish" in refused.value.message
    done = await client.wait_transaction(tx_id, timeout=5)
    assert done.state is TransactionState.FINISHED
    assert done.task_lists[0].tasks[0].parameters["text"] == "visitor"


async def test_a_bad_token_is_refused_at_the_handshake(gateway, anonymous):
    with pytest.raises(AuthError) as caught:
        async with anonymous.events():
            pass
    assert "token" in caught.value.message
    async with TxRobotClient(gateway.url, "wrong") as wrong:
        with pytest.raises(AuthError):
            await wrong.events("**").open()


async def test_a_client_too_slow_is_closed_with_1013(client, plane):
    async with client.events(["Topic"], max_queue=10) as stream:
        await stream.ping()
        for index in range(1100):  # publish does not yield: the server queue overflows
            await plane.bus.publish("Topic", {"i": index})
        received = []
        with pytest.raises(EventStreamClosed) as caught:
            async for event in stream:
                received.append(event.payload["i"])
    assert caught.value.code == 1013 and "too slow" in str(caught.value)
    assert received == list(range(1000))  # every queued event still arrives, in order


async def test_the_stream_reports_a_server_shutdown(client, gateway):
    async with client.events(["Topic"]) as stream:
        await gateway.stop()
        with pytest.raises(EventStreamClosed) as caught:
            await stream.get(timeout=5)
    assert caught.value.code in (1001, 1006, 1012), caught.value


async def test_aclose_closes_open_streams(gateway):
    client = TxRobotClient(gateway.url, TOKEN)
    stream = await client.events(["Topic"]).open()
    await client.aclose()
    assert stream.closed
    await asyncio.sleep(0)


# -- regressions for server bugs found while writing the client ------------------------------------


async def test_an_invalid_topics_query_is_answered_with_an_error(gateway):
    """Regression: a bad ?topics= raised inside events_socket and dropped the socket (1006)."""
    url = gateway.url.replace("http", "ws") + f"/ws?token={TOKEN}&topics=bad%20pattern"
    async with websockets.connect(url) as ws:
        try:
            reply = json.loads(await asyncio.wait_for(ws.recv(), 3))
        except websockets.ConnectionClosed as exc:
            assert exc.rcvd is not None, "dropped without a close frame"
            return
    assert reply["op"] == "error" and "bad pattern" in reply["message"]


async def test_an_invalid_id_names_the_field_id(client):
    """Regression: check_id() reported field='transaction id' (its prose label), not 'id'."""
    with pytest.raises(InvalidRequest) as caught:
        await client.submit_transaction({**TALK, "id": "a/b"})
    assert caught.value.field == "id"


# -- resuming the stream (issue 16) ---------------------------------------------------------------


async def test_events_after_an_id_replays_the_missed_ones_then_goes_on_live(client, plane):
    published = [await plane.bus.publish("PersonDetected", {"i": i}) for i in range(4)]
    async with client.events(["PersonDetected"], after=published[1].seq) as stream:
        replayed = [await stream.get(timeout=3) for _ in range(2)]
        live = await plane.bus.publish("PersonDetected", {"i": 4})
        assert (await stream.get(timeout=3)).seq == live.seq
    assert [e.payload["i"] for e in replayed] == [2, 3]
    assert [e.seq for e in replayed] == [p.seq for p in published[2:]]
    assert stream.last_id == live.seq and stream.replayed == 2


async def test_a_stream_resumes_after_a_gateway_restart_with_nothing_missed_or_twice(client, plane, gateway):
    notices: list[str] = []
    async with client.events(["PersonDetected"], reconnect=20, on_notice=notices.append) as stream:
        first = await plane.bus.publish("PersonDetected", {"i": 0})
        assert (await stream.get(timeout=3)).seq == first.seq
        await gateway.stop()
        await eventually(lambda: any("reconnecting" in n for n in notices))
        missed = [await plane.bus.publish("PersonDetected", {"i": i}) for i in (1, 2, 3)]
        gateway.config.port = gateway.port  # the same address again
        await gateway.start()
        got = [await stream.get(timeout=15) for _ in missed]
        live = await plane.bus.publish("PersonDetected", {"i": 4})
        got.append(await stream.get(timeout=3))
        assert stream.pending() == 0
    assert [e.payload["i"] for e in got] == [1, 2, 3, 4]
    assert [e.seq for e in got] == [m.seq for m in missed] + [live.seq]
    assert stream.reconnects == 1
    assert any("3 missed events replayed" in n for n in notices), notices


async def test_a_stream_without_reconnect_still_ends_on_a_drop(client, gateway):
    async with client.events(["PersonDetected"], after=0) as stream:
        await gateway.stop()
        with pytest.raises(EventStreamClosed):
            await stream.get(timeout=5)
