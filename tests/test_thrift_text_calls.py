"""The short path of ``ThriftServer`` for one-string calls (``heartbeat(robot)``) answers as thriftpy2 does.

Each case sends the same raw bytes to two servers over loopback, one with the short path
(``text_calls=True``, the default) and one with thriftpy2's processor for every call, then closes
its side: both must write the same bytes back, hand the handler the same arguments, and end the
connection the same way.
"""

from __future__ import annotations

import asyncio
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from txrobot.idl import txrobot_thrift as _t
from txrobot.shared._thrift import ThriftServer, current_connection


class _Gateway:
    """Records every call; ``heartbeat("refuse")`` is refused as the robot port refuses."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, object, str | None]] = []

    async def heartbeat(self, robot: object) -> None:
        self.calls.append(("heartbeat", robot, current_connection().robot))
        if robot == "bind":
            current_connection().robot = "bound"
        if robot == "refuse":
            raise _t.ProtocolError(kind="Forbidden", message="not this robot")

    async def authenticate(self, robot: object, secret: object) -> None:
        self.calls.append(("authenticate", robot, secret))

    async def unregisterRobot(self, robot: object) -> None:
        raise RuntimeError("a bug: not a declared exception")


def _string(tag: int, fid: int, payload: bytes) -> bytes:
    return struct.pack("!bhI", tag, fid, len(payload)) + payload


def call(method: str, *fields: bytes, seqid: int = 0, kind: int = 1) -> bytes:
    """A strict binary-protocol message ``kind`` (1: CALL) of ``method`` with ``fields``, then STOP."""
    name = method.encode()
    return (
        struct.pack("!II", 0x80010000 | kind, len(name)) + name + struct.pack("!i", seqid) + b"".join(fields)
    )


def beat(robot: bytes, seqid: int = 0) -> bytes:
    return call("heartbeat", _string(11, 1, robot), b"\x00", seqid=seqid)


async def _exchange(server: ThriftServer, chunks: list[bytes]) -> bytes:
    reader, writer = await asyncio.open_connection("127.0.0.1", server.port)
    try:
        for chunk in chunks:
            writer.write(chunk)
            await writer.drain()
            await asyncio.sleep(0)
        writer.write_eof()
        async with asyncio.timeout(10):
            return await reader.read()  # until the server closes the connection
    finally:
        writer.close()


async def _both(chunks: list[bytes]) -> list[tuple[bytes, list]]:
    answers = []
    for short in (True, False):
        handler = _Gateway()
        server = ThriftServer(_t.RobotGateway, handler, "127.0.0.1", 0, text_calls=short)
        await server.start()
        try:
            answers.append((await _exchange(server, chunks), handler.calls))
        finally:
            await server.stop()
    return answers


REPLY_OK = struct.pack("!II", 0x80010002, 9) + b"heartbeat" + struct.pack("!i", 7) + b"\x00"


async def test_a_heartbeat_on_the_short_path_is_answered_as_thriftpy2_answers_it():
    (short, calls), (plain, plain_calls) = await _both([beat(b"r-1", seqid=7)])
    assert short == plain == REPLY_OK
    assert calls == plain_calls == [("heartbeat", "r-1", None)]


@pytest.mark.parametrize(
    "chunks",
    [
        pytest.param([beat(b"r-1", 1) + beat(b"r-2", 2) + beat(b"r-3", -5)], id="pipelined"),
        pytest.param([bytes([b]) for b in beat(b"robot-split", 3)], id="split-byte-by-byte"),
        pytest.param([beat(b"\xed\xa0\x80")], id="invalid-utf8-handed-over-as-bytes"),
        pytest.param([beat(b"")], id="empty-name"),
        pytest.param([beat(b"refuse", 4), beat(b"after", 5)], id="refused-then-another"),
        pytest.param([beat(b"bind"), beat(b"bind")], id="binding-is-per-connection"),
        pytest.param([call("heartbeat", _string(18, 1, b"r"), b"\x00")], id="binary-field-type"),
        pytest.param([call("heartbeat", _string(11, 2, b"r"), b"\x00")], id="unknown-field-id"),
        pytest.param(
            [call("heartbeat", _string(11, 1, b"r"), _string(11, 9, b"x"), b"\x00")], id="extra-field"
        ),
        pytest.param([call("heartbeat", b"\x00")], id="no-argument"),
        pytest.param([call("heartbeat", _string(11, 1, b"r"), b"\x00", kind=4)], id="oneway-kind"),
        pytest.param(
            [call("authenticate", _string(11, 1, b"r"), _string(11, 2, b"s"), b"\x00")], id="two-args"
        ),
        pytest.param(
            [call("unregisterRobot", _string(11, 1, b"r"), b"\x00"), beat(b"r")], id="undeclared-error"
        ),
        pytest.param([call("noSuchMethod", _string(11, 1, b"r"), b"\x00")], id="unknown-method"),
        pytest.param([beat(b"r-1")[:-3]], id="truncated"),
        pytest.param([beat(b"r-1")[:-1] + b"\x01"], id="no-stop"),
        pytest.param([struct.pack("!I", 9) + b"heartbeat" + b"\x01\x00\x00\x00\x00"], id="not-strict"),
        pytest.param([beat(b"r")[:17] + b"\xff\xff\xff\xff" + b"r\x00"], id="negative-length"),
    ],
)
async def test_the_short_path_answers_every_shape_as_thriftpy2(chunks):
    (short, calls), (plain, plain_calls) = await _both(chunks)
    assert short == plain
    assert calls == plain_calls


@settings(
    deadline=None, database=None, derandomize=True, max_examples=60, suppress_health_check=list(HealthCheck)
)
@given(
    robot=st.binary(max_size=40),
    tail=st.binary(max_size=12),
    cut=st.integers(min_value=1, max_value=60),
)
def test_random_heartbeat_bytes_are_answered_as_thriftpy2_answers_them(robot, tail, cut):
    frame = beat(robot) + tail
    (short, calls), (plain, plain_calls) = asyncio.run(_both([frame[:cut], frame[cut:]]))
    assert short == plain
    assert calls == plain_calls


async def test_a_refusal_on_the_short_path_is_the_declared_exception():
    (short, calls), _ = await _both([beat(b"refuse", 9)])
    assert short.startswith(struct.pack("!II", 0x80010002, 9) + b"heartbeat" + struct.pack("!i", 9))
    assert b"Forbidden" in short
    assert calls == [("heartbeat", "refuse", None)]


def test_the_short_path_is_taken_only_for_one_string_argument_methods():
    assert sorted(ThriftServer(_t.RobotGateway, _Gateway(), "127.0.0.1", 0)._text_calls) == [
        b"heartbeat",
        b"unregisterRobot",
    ]
    assert not ThriftServer(_t.RobotGateway, _Gateway(), "127.0.0.1", 0, text_calls=False)._text_calls
