"""The event websocket (``/ws``) on the real server: fan-out, subscriptions, errors, auth, slow clients."""

from __future__ import annotations

import asyncio
import contextlib
import json
import socket
from typing import Any

import httpx
import pytest
import websockets
from websockets.client import ClientProtocol
from websockets.frames import Close, Frame, Opcode
from websockets.http11 import Response
from websockets.uri import parse_uri

from conftest import TOKEN, eventually

AUTH = {"Authorization": f"Bearer {TOKEN}"}


def without_last_id(message: dict) -> dict:
    """A ``subscribed`` answer without its ``last_id`` (where a client could resume from)."""
    return {key: value for key, value in message.items() if key != "last_id"}


def ws_url(gateway, query: str = "") -> str:
    return gateway.url.replace("http", "ws", 1) + "/ws" + (f"?{query}" if query else "")


async def recv(ws, timeout: float = 5.0) -> dict[str, Any]:
    return json.loads(await asyncio.wait_for(ws.recv(), timeout))


async def subscribe(ws, op: str, topics: list[str]) -> list[str]:
    await ws.send(json.dumps({"op": op, "topics": topics}))
    answer = await recv(ws)
    assert answer["op"] == "subscribed", answer
    return answer["topics"]


async def ping(ws) -> None:
    await ws.send(json.dumps({"op": "ping"}))
    assert await recv(ws) == {"op": "pong"}


async def no_message(ws, wait: float = 0.15) -> None:
    with pytest.raises(TimeoutError):
        message = await asyncio.wait_for(ws.recv(), wait)
        pytest.fail(f"unexpected message {message}")


# -- fan-out -------------------------------------------------------------------------------------


async def test_100_concurrent_subscribers_each_receive_every_event_in_order(plane, gateway):
    clients = 100
    count = 200
    url = ws_url(gateway, f"token={TOKEN}&topics=Topic")
    sockets = await asyncio.gather(*(websockets.connect(url) for _ in range(clients)))
    try:
        for ws in sockets:
            assert without_last_id(await recv(ws)) == {"op": "subscribed", "topics": ["Topic"]}

        async def collect(ws) -> list[dict[str, Any]]:
            events = []
            while len(events) < count:
                message = await recv(ws, timeout=15)
                assert message["op"] == "event", message
                events.append(message["event"])
            return events

        collectors = [asyncio.create_task(collect(ws)) for ws in sockets]
        published = []
        async with httpx.AsyncClient(base_url=gateway.url, timeout=10) as client:
            for n in range(count):
                response = await client.post(
                    "/events", json={"type": "Topic", "payload": {"n": n}}, headers=AUTH
                )
                assert response.status_code == 202, response.text
                published.append(response.json()["seq"])
                if n % 50 == 0:  # an event nobody subscribed to, in between
                    other = {"type": "PersonDetected", "payload": {"n": -1}}
                    assert (await client.post("/events", json=other, headers=AUTH)).status_code == 202
        results = await asyncio.wait_for(asyncio.gather(*collectors), 30)
    finally:
        await asyncio.gather(*(ws.close() for ws in sockets), return_exceptions=True)

    assert published == sorted(published)
    for events in results:
        assert [e["payload"]["n"] for e in events] == list(range(count))
        assert [e["seq"] for e in events] == published
        assert {e["type"] for e in events} == {"Topic"} and {e["source"] for e in events} == {"api"}
    for ws in sockets:
        assert ws.close_code == 1000


# -- subscriptions -------------------------------------------------------------------------------


async def test_subscribe_unsubscribe_resubscribe_gets_exactly_the_right_events(plane, gateway):
    async with (
        websockets.connect(ws_url(gateway), additional_headers=AUTH) as ws,
        websockets.connect(ws_url(gateway, f"token={TOKEN}")) as publisher,
    ):
        await no_message(ws, 0.05)  # no topics yet: nothing arrives, not even an acknowledgement
        await plane.bus.publish("Topic", {"n": 0})
        await no_message(ws)

        assert await subscribe(ws, "subscribe", ["Topic"]) == ["Topic"]
        assert await subscribe(ws, "subscribe", ["Topic"]) == ["Topic"]  # twice is once
        await plane.bus.publish("Topic", {"n": 1})
        first = await recv(ws)
        assert first["op"] == "event" and first["event"]["payload"] == {"n": 1}

        assert await subscribe(ws, "unsubscribe", ["Topic"]) == []
        await plane.bus.publish("Topic", {"n": 2})
        await no_message(ws)

        assert await subscribe(ws, "subscribe", ["Topic", "PersonFall"]) == ["Topic", "PersonFall"]
        await plane.bus.publish("PersonDetected", {"n": 3})  # not subscribed
        await plane.bus.publish("Topic", {"n": 4})
        await plane.bus.publish("PersonFall", {"n": 5})
        got = [await recv(ws), await recv(ws)]
        assert [(m["event"]["type"], m["event"]["payload"]["n"]) for m in got] == [
            ("Topic", 4),
            ("PersonFall", 5),
        ]
        assert got[0]["event"]["seq"] < got[1]["event"]["seq"]

        # Unsubscribing one pattern keeps the others; unknown ones are ignored.
        assert await subscribe(ws, "unsubscribe", ["Topic", "never-subscribed"]) == ["PersonFall"]
        # Publishing over the websocket reaches other subscribers (and the publisher, when subscribed).
        await publisher.send(json.dumps({"op": "publish", "type": "PersonFall", "payload": {"n": 6}}))
        ack = await recv(publisher)
        assert ack["op"] == "published"
        event = (await recv(ws))["event"]
        assert event == {
            **event,
            "type": "PersonFall",
            "payload": {"n": 6},
            "source": "ws",
            "seq": ack["seq"],
        }
        await plane.bus.publish("Topic", {"n": 7})
        await no_message(ws)


async def test_patterns_and_the_topics_query_parameter(plane, gateway):
    query = f"token={TOKEN}&topics=transaction.*,trigger.**"
    async with websockets.connect(ws_url(gateway, query)) as ws:
        assert without_last_id(await recv(ws)) == {
            "op": "subscribed",
            "topics": ["transaction.*", "trigger.**"],
        }
        await plane.transactions.register(
            {"task_lists": [{"tasks": [{"kind": "Wait", "parameters": {"seconds": 0}}]}]}
        )
        types = [(await recv(ws))["event"]["type"] for _ in range(3)]
        assert types == ["transaction.queued", "transaction.running", "transaction.finished"]
        await plane.triggers.register(
            {
                "event_type": "PersonFall",
                "transaction": {"task_lists": [{"tasks": [{"kind": "Wait", "parameters": {"seconds": 0}}]}]},
            }
        )
        assert (await recv(ws))["event"]["type"] == "trigger.registered"
        await plane.bus.publish("Topic", {})
        await no_message(ws)


# -- bad messages --------------------------------------------------------------------------------


BAD_MESSAGES = [
    ("not json at all", "expecting value"),
    ("[1, 2]", "json object"),
    ("null", "json object"),
    ('{"topics": ["Topic"]}', "unknown op"),
    ('{"op": "dance"}', "unknown op 'dance'"),
    ('{"op": "subscribe"}', "list of strings"),
    ('{"op": "subscribe", "topics": "Topic"}', "list of strings"),
    ('{"op": "subscribe", "topics": [1]}', "list of strings"),
    ('{"op": "subscribe", "topics": ["a..b"]}', "a..b"),
    ('{"op": "subscribe", "topics": ["**.x"]}', "**"),
    ('{"op": "subscribe", "topics": ["' + "a" * 300 + '"]}', "longer"),
    (json.dumps({"op": "subscribe", "topics": [f"t{i}" for i in range(65)]}), "at most 64"),
    (
        '{"op": "publish", "type": "transaction.finished", "payload": {}}',
        "may not publish 'transaction.finished'",
    ),
    ('{"op": "publish", "type": "resource.offline", "payload": {}}', "may not publish"),
    ('{"op": "publish", "type": "NoSuchEvent"}', "NoSuchEvent"),
    ('{"op": "publish"}', "type"),
    ('{"op": "publish", "type": "Topic", "payload": [1]}', "payload"),
]


async def test_bad_messages_get_an_error_and_the_connection_stays_usable(plane, gateway):
    system = plane.bus.subscribe("transaction.**", maxsize=100, owner=None)
    try:
        async with websockets.connect(ws_url(gateway, f"token={TOKEN}&topics=Topic")) as ws:
            assert without_last_id(await recv(ws)) == {"op": "subscribed", "topics": ["Topic"]}
            for text, words in BAD_MESSAGES:
                await ws.send(text)
                answer = await recv(ws)
                assert answer["op"] == "error", (text, answer)
                assert words.lower() in answer["message"].lower(), (text, answer)
                await ping(ws)
            # Still subscribed to exactly what it had, and still receiving.
            assert await subscribe(ws, "subscribe", []) == ["Topic"]
            await plane.bus.publish("Topic", {"still": "here"})
            assert (await recv(ws))["event"]["payload"] == {"still": "here"}
        assert system.get_nowait() is None  # the refused system publishes reached nobody
    finally:
        system.close()


async def test_invalid_initial_topics_are_answered_with_an_error(gateway):
    async with websockets.connect(ws_url(gateway, f"token={TOKEN}&topics=a..b")) as ws:
        answer = await recv(ws)
        assert answer["op"] == "error" and "a..b" in answer["message"]
        await ping(ws)
        assert await subscribe(ws, "subscribe", ["Topic"]) == ["Topic"]


async def test_a_binary_message_gets_an_error_and_the_connection_stays_usable(gateway):
    async with websockets.connect(ws_url(gateway, f"token={TOKEN}")) as ws:
        await ws.send(b'{"op": "ping"}')
        answer = await recv(ws, timeout=2)
        assert answer["op"] == "error" and "text" in answer["message"], answer
        await ping(ws)


async def test_a_message_over_the_size_limit_closes_with_1009(gateway):
    async with websockets.connect(ws_url(gateway, f"token={TOKEN}")) as ws:
        await ws.send("x" * ((64 << 10) + 1))
        with pytest.raises(websockets.ConnectionClosed) as closed:
            await recv(ws)
    assert closed.value.rcvd is not None and closed.value.rcvd.code == 1009


async def test_nan_and_infinity_never_reach_a_subscriber(plane, gateway):
    """They are not JSON (RFC 8259): a JavaScript subscriber could not parse the event."""
    async with (
        httpx.AsyncClient(base_url=gateway.url) as client,
        websockets.connect(ws_url(gateway, f"token={TOKEN}&topics=Topic")) as ws,
    ):
        await recv(ws)
        for constant in ("NaN", "Infinity", "-Infinity"):
            body = f'{{"type": "Topic", "payload": {{"v": {constant}}}}}'.encode()
            response = await client.post(
                "/events", content=body, headers={**AUTH, "content-type": "application/json"}
            )
            assert response.status_code == 422, response.text
            error = response.json()["error"]
            assert error["type"] == "InvalidArgument" and error["field"] == "payload", error
            await ws.send(f'{{"op": "publish", "type": "Topic", "payload": {{"v": {constant}}}}}')
            answer = await recv(ws)
            assert answer["op"] == "error" and "json" in answer["message"].lower(), answer
        await no_message(ws)
        await plane.bus.publish("Topic", {"v": 1.5})
        text = await asyncio.wait_for(ws.recv(), 5)

        def strict(constant: str) -> Any:
            raise ValueError(f"not JSON: {constant}")

        assert json.loads(text, parse_constant=strict)["event"]["payload"] == {"v": 1.5}


# -- authentication ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("query", "headers"),
    [
        pytest.param("", {}, id="missing"),
        pytest.param("token=wrong", {}, id="wrong-query-token"),
        pytest.param("token=", {}, id="empty-query-token"),
        pytest.param("", {"Authorization": "Bearer wrong"}, id="wrong-bearer"),
        pytest.param("", {"Authorization": f"Basic {TOKEN}"}, id="wrong-scheme"),
        pytest.param("topics=Topic", {}, id="topics-but-no-token"),
    ],
)
async def test_a_wrong_or_missing_token_refuses_the_handshake(plane, gateway, query, headers):
    before = plane.bus.subscription_count
    with pytest.raises(websockets.InvalidStatus) as refused:
        async with websockets.connect(ws_url(gateway, query), additional_headers=headers):
            pass
    assert refused.value.response.status_code == 403
    assert plane.bus.subscription_count == before


@pytest.mark.parametrize(
    ("query", "headers"),
    [
        pytest.param(f"token={TOKEN}", {}, id="query"),
        pytest.param("", AUTH, id="bearer-header"),
        pytest.param("", {"Authorization": TOKEN}, id="bare-header"),
    ],
)
async def test_the_token_is_accepted_in_the_query_or_the_header(gateway, query, headers):
    async with websockets.connect(ws_url(gateway, query), additional_headers=headers) as ws:
        await ping(ws)


# -- slow clients --------------------------------------------------------------------------------


class StalledClient:
    """A websocket client that reads nothing after the handshake until told to.

    A raw socket with a tiny receive buffer and a 1 KiB stream limit, parsed by the websockets sans-I/O
    protocol: while it does not read, the kernel's buffers fill up and the server's sends block.
    """

    def __init__(self, protocol: ClientProtocol, reader: asyncio.StreamReader, writer) -> None:
        self.protocol = protocol
        self.reader = reader
        self.writer = writer
        self.frames: list[Frame] = []

    @classmethod
    async def connect(cls, url: str, port: int) -> StalledClient:
        sock = socket.socket()
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        sock.connect(("127.0.0.1", port))
        sock.setblocking(False)
        reader, writer = await asyncio.open_connection(sock=sock, limit=1024)
        protocol = ClientProtocol(parse_uri(url), max_size=None)
        protocol.send_request(protocol.connect())
        writer.write(b"".join(protocol.data_to_send()))
        client = cls(protocol, reader, writer)
        while True:
            data = await asyncio.wait_for(reader.read(1024), 5)
            assert data, "the server closed during the handshake"
            protocol.receive_data(data)
            received = protocol.events_received()
            if received and isinstance(received[0], Response):
                assert received[0].status_code == 101, received[0]
                client.frames.extend(received[1:])
                return client

    async def read_until_closed(self, timeout: float) -> Close | None:
        async with asyncio.timeout(timeout):
            while True:
                data = await self.reader.read(1 << 16)
                if data:
                    self.protocol.receive_data(data)
                else:
                    self.protocol.receive_eof()
                for frame in self.protocol.events_received():
                    self.frames.append(frame)
                    if frame.opcode is Opcode.CLOSE:
                        return Close.parse(frame.data)
                if not data:
                    return None

    def events(self) -> list[dict[str, Any]]:
        messages = [json.loads(f.data) for f in self.frames if f.opcode is Opcode.TEXT]
        return [m["event"] for m in messages if m.get("op") == "event"]

    def close(self) -> None:
        self.writer.close()


async def test_a_slow_client_is_closed_with_1013_while_a_fast_one_gets_everything(plane, gateway):
    count = 3000
    pad = "p" * 4000  # 12 MB in all: more than the socket buffers on both sides hold
    url = ws_url(gateway, f"token={TOKEN}&topics=Topic")
    baseline = plane.bus.subscription_count
    slow = await StalledClient.connect(url, gateway.port)
    fast = await websockets.connect(url, max_size=None)
    try:
        assert without_last_id(await recv(fast)) == {"op": "subscribed", "topics": ["Topic"]}
        assert plane.bus.subscription_count == baseline + 2
        received: list[int] = []

        async def read_fast() -> None:
            while len(received) < count:
                message = await recv(fast, timeout=15)
                received.append(message["event"]["payload"]["n"])

        reader = asyncio.create_task(read_fast())
        overflowed_at = None
        for n in range(count):
            while n - len(received) > 500:  # pace the publisher to the fast client, never to the slow one
                await asyncio.sleep(0.001)
            await plane.bus.publish("Topic", {"n": n, "pad": pad})
            if n % 50 == 0:
                await asyncio.sleep(0)
            if overflowed_at is None and plane.bus.subscription_count == baseline + 1:
                overflowed_at = n  # the server dropped the slow client's subscription
        await asyncio.wait_for(reader, 30)
        assert received == list(range(count))
        assert overflowed_at is not None, "the slow client never overflowed: the buffers held everything"
        assert overflowed_at >= 1000  # its queue holds 1000 events (plus what the sockets hold)

        # When it finally reads, it gets an unbroken prefix of the events, then the 1013 close.
        close = await slow.read_until_closed(timeout=15)
        assert close is not None and close.code == 1013, close
        assert "too slow" in close.reason
        numbers = [e["payload"]["n"] for e in slow.events()]
        assert numbers == list(range(len(numbers))), "events skipped on an open connection"
        assert 1000 <= len(numbers) < count
        assert fast.state is websockets.State.OPEN
        await ping(fast)
    finally:
        slow.close()
        await fast.close()
    await eventually(lambda: plane.bus.subscription_count == baseline)


# -- cleanup -------------------------------------------------------------------------------------


async def test_every_kind_of_disconnect_removes_the_bus_subscription(plane, gateway):
    baseline = plane.bus.subscription_count
    url = ws_url(gateway, f"token={TOKEN}&topics=Topic,transaction.*")
    clients = [await websockets.connect(url) for _ in range(6)]
    for ws in clients:
        await recv(ws)
    idle = await websockets.connect(ws_url(gateway, f"token={TOKEN}"))  # no topics: still one subscription
    await ping(idle)
    assert plane.bus.subscription_count == baseline + 7

    await clients[0].close()  # a clean close
    await clients[1].close(code=4000, reason="bye")
    clients[2].transport.abort()  # the TCP connection just drops
    clients[3].transport.close()  # FIN without a close frame
    await plane.bus.publish("Topic", {"n": 1})  # a send to a gone client must not leave anything behind
    await eventually(lambda: plane.bus.subscription_count == baseline + 3, timeout=5)

    # The survivors still work.
    for ws in clients[4:]:
        assert (await recv(ws))["event"]["payload"] == {"n": 1}
    await ping(idle)
    for ws in [*clients[4:], idle]:
        await ws.close()
    await eventually(lambda: plane.bus.subscription_count == baseline, timeout=5)


async def test_many_short_connections_leak_no_subscriptions(plane, gateway):
    baseline = plane.bus.subscription_count
    url = ws_url(gateway, f"token={TOKEN}&topics=Topic")
    for round_ in range(3):
        sockets = await asyncio.gather(*(websockets.connect(url) for _ in range(30)))
        await plane.bus.publish("Topic", {"round": round_})
        for ws in sockets:
            with contextlib.suppress(TimeoutError):
                await recv(ws, timeout=2)
        for index, ws in enumerate(sockets):
            if index % 2:
                ws.transport.abort()
            else:
                await ws.close()
    await eventually(lambda: plane.bus.subscription_count == baseline, timeout=5)
