"""A light websocket client for the fan-out benchmark: an ``asyncio.Protocol`` per connection.

No task per connection and no compression offered; it does the handshake,
reads the server's (unmasked) frames, answers pings and closes. Every text
frame that carries an event ``{"t": time_ns, "i": index}`` is reported to a
shared :class:`Collector` with its latency (receive ``time_ns`` - ``t``).
"""

from __future__ import annotations

import asyncio
import base64
import json
import os
import struct
import time

from _gateway import HOST, TOKEN

EVENT_TYPE = "Topic"
"""The event type published and subscribed to."""


class Collector:
    """Receive times of the message in flight, over every subscriber."""

    def __init__(self) -> None:
        self.current = -1
        self.expected = 0
        self.latencies: list[int] = []
        self.done: asyncio.Future[None] | None = None
        self.stray = 0

    def expect(self, index: int, subscribers: int) -> asyncio.Future[None]:
        self.current, self.expected, self.latencies = index, subscribers, []
        self.done = asyncio.get_running_loop().create_future()
        return self.done

    def received(self, index: int, latency_ns: int) -> None:
        if index != self.current:
            self.stray += 1
            return
        self.latencies.append(latency_ns)
        if len(self.latencies) == self.expected and self.done is not None and not self.done.done():
            self.done.set_result(None)


class WsClient(asyncio.Protocol):
    """A minimal websocket client: handshake, unmasked server frames, pong, close."""

    def __init__(self, request: bytes, collector: Collector) -> None:
        self.request = request
        self.collector = collector
        self.buffer = bytearray()
        self.upgraded = False
        self.subscribed: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self.transport: asyncio.Transport | None = None
        self.closed_by_server = False

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self.transport = transport
        transport.write(self.request)

    def connection_lost(self, exc: Exception | None) -> None:
        if not self.subscribed.done():
            self.subscribed.set_exception(ConnectionError(f"connection lost before subscribing: {exc!r}"))

    def data_received(self, data: bytes) -> None:
        now = time.time_ns()
        self.buffer += data
        if self.upgraded or self._upgrade():
            self._frames(now)

    def _upgrade(self) -> bool:
        """Consume the handshake answer once it is in; whether the connection is a websocket now."""
        buffer = self.buffer
        end = buffer.find(b"\r\n\r\n")
        if end < 0:
            return False
        head = bytes(buffer[:end])
        del buffer[: end + 4]
        if not head.startswith(b"HTTP/1.1 101"):
            self.subscribed.set_exception(ConnectionError(f"handshake refused: {head[:200]!r}"))
            return False
        self.upgraded = True
        return True

    def _frames(self, now: int) -> None:
        buffer = self.buffer
        while len(buffer) >= 2:
            opcode, length, start = buffer[0] & 0x0F, buffer[1] & 0x7F, 2
            if length == 126:
                if len(buffer) < 4:
                    return
                length, start = int.from_bytes(buffer[2:4], "big"), 4
            elif length == 127:
                if len(buffer) < 10:
                    return
                length, start = int.from_bytes(buffer[2:10], "big"), 10
            if len(buffer) < start + length:
                return
            payload = bytes(buffer[start : start + length])
            del buffer[: start + length]
            if opcode == 0x1:
                self._text(payload, now)
            elif opcode == 0x9:
                self._send(0xA, payload)
            elif opcode == 0x8:
                self.closed_by_server = True
                if self.transport is not None:
                    self.transport.close()

    def _text(self, payload: bytes, now: int) -> None:
        message = json.loads(payload)
        if message.get("op") == "event":
            body = message["event"]["payload"]
            self.collector.received(body["i"], now - body["t"])
        elif message.get("op") == "subscribed" and not self.subscribed.done():
            self.subscribed.set_result(None)

    def _send(self, opcode: int, payload: bytes) -> None:
        if self.transport is None or self.transport.is_closing():
            return
        mask = os.urandom(4)
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        self.transport.write(bytes([0x80 | opcode, 0x80 | len(payload)]) + mask + masked)

    def close(self) -> None:
        self._send(0x8, struct.pack("!H", 1000))
        if self.transport is not None:
            self.transport.close()


async def connect_subscribers(port: int, count: int, collector: Collector) -> list[WsClient]:
    """``count`` clients subscribed to ``EVENT_TYPE`` (50 handshakes at a time)."""
    loop = asyncio.get_running_loop()
    gate = asyncio.Semaphore(50)

    async def one() -> WsClient:
        key = base64.b64encode(os.urandom(16)).decode()
        request = (
            f"GET /ws?token={TOKEN}&topics={EVENT_TYPE} HTTP/1.1\r\nhost: {HOST}:{port}\r\n"
            f"upgrade: websocket\r\nconnection: Upgrade\r\nsec-websocket-key: {key}\r\n"
            "sec-websocket-version: 13\r\n\r\n"
        ).encode()
        async with gate:
            _, client = await loop.create_connection(lambda: WsClient(request, collector), HOST, port)
            await asyncio.wait_for(client.subscribed, 30)
        return client

    return list(await asyncio.gather(*(one() for _ in range(count))))
