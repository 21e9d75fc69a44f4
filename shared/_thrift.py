"""Small asyncio helpers over thriftpy2: a server on any port, a reconnecting client, TLS.

thriftpy2's server has no per-connection context; :class:`ThriftServer`
gives every accepted connection a :class:`Connection` (the peer address and
a ``robot`` slot a handler may bind), readable in handler methods with
:func:`current_connection`: each connection is served by its own asyncio
task, and a :class:`contextvars.ContextVar` set in that task is what the
handler sees.

Calls whose arguments are one string (``heartbeat(robot)``) take a short
path when a whole call of the expected shape is already buffered: the bytes
are matched in one step, the string decoded as thriftpy2 decodes it (text,
or ``bytes`` where it is not UTF-8), the handler called, and a void answer
written as the bytes thriftpy2 would write. Anything else (another shape, a
partial message, a malformed one) goes through thriftpy2's processor,
reading the same buffer, so every check applies as before.
"""

from __future__ import annotations

import asyncio
import contextlib
import contextvars
import logging
import ssl
import struct
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from thriftpy2.contrib.aio.client import TAsyncClient
from thriftpy2.contrib.aio.processor import TAsyncProcessor
from thriftpy2.contrib.aio.protocol import binary as _aio_binary
from thriftpy2.contrib.aio.protocol.binary import TAsyncBinaryProtocolFactory
from thriftpy2.contrib.aio.server import TAsyncServer
from thriftpy2.contrib.aio.socket import TAsyncServerSocket, TAsyncSocket
from thriftpy2.contrib.aio.transport.buffered import TAsyncBufferedTransportFactory
from thriftpy2.protocol.exc import TProtocolException
from thriftpy2.thrift import TApplicationException, TMessageType, TType
from thriftpy2.transport import TTransportException

__all__ = [
    "CONNECTION_ERRORS",
    "Connection",
    "ThriftClient",
    "ThriftServer",
    "client_tls_context",
    "current_connection",
    "server_tls_context",
]

log = logging.getLogger(__name__)

#: What reading a malformed message raises (the connection is then closed).
MALFORMED = (TProtocolException, struct.error, UnicodeDecodeError, RecursionError, ValueError, TypeError)

#: Most elements a container on the wire may announce.
MAX_CONTAINER = 1 << 20
_WIRE_TYPES = frozenset(
    {TType.BOOL, TType.BYTE, TType.I16, TType.I32, TType.I64, TType.DOUBLE, TType.STRING, TType.STRUCT}
    | {TType.MAP, TType.SET, TType.LIST}
)


def _checked_container(*types_and_size: int) -> None:
    *types, size = types_and_size
    if any(t not in _WIRE_TYPES for t in types) or not 0 <= size <= MAX_CONTAINER:
        raise TProtocolException(TProtocolException.INVALID_DATA, f"bad container header {types_and_size}")


async def _read_list_begin(inbuf: Any) -> tuple[int, int]:
    header = await _original_list_begin(inbuf)
    _checked_container(*header)
    return header


async def _read_map_begin(inbuf: Any) -> tuple[int, int, int]:
    header = await _original_map_begin(inbuf)
    _checked_container(*header)
    return header


# Hardening of thriftpy2's asyncio binary protocol (0.7.1): a container header announcing 2**31
# elements of an unknown type made its reader loop ~2**31 times without reading a byte, never
# yielding, so one 12-byte frame froze the whole event loop. Headers are checked first now.
_original_list_begin = getattr(_aio_binary, "_txrobot_list_begin", _aio_binary.read_list_begin)
_original_map_begin = getattr(_aio_binary, "_txrobot_map_begin", _aio_binary.read_map_begin)
_aio_binary._txrobot_list_begin, _aio_binary._txrobot_map_begin = _original_list_begin, _original_map_begin
_aio_binary.read_list_begin, _aio_binary.read_map_begin = _read_list_begin, _read_map_begin

#: What a broken or refused connection raises.
CONNECTION_ERRORS = (
    TTransportException,
    TApplicationException,
    OSError,
    asyncio.IncompleteReadError,
    EOFError,
)


@dataclass
class Connection:
    """One accepted connection, as its handler calls see it."""

    peer: Any = None
    """The peer's address (``(host, port)`` for TCP)."""
    robot: str | None = None
    """The robot this connection authenticated as (set by the handler; ``None``: not yet)."""


class _Buffered:
    """The read side of a connection: a buffer the short path can look into, a transport for thriftpy2."""

    def __init__(self, stream: asyncio.StreamReader) -> None:
        self.buffer = bytearray()
        self._stream = stream

    async def more(self) -> bool:
        """Whether a message follows: buffered bytes, or new ones (``False`` at the end of the stream)."""
        if self.buffer:
            return True
        chunk = await self._stream.read(_CHUNK)
        self.buffer += chunk
        return bool(chunk)

    async def read(self, size: int) -> bytes:
        """Exactly ``size`` bytes (``b""`` for ``size <= 0``, as thriftpy2's transports answer)."""
        buffer = self.buffer
        while len(buffer) < size:
            chunk = await self._stream.read(max(_CHUNK, size - len(buffer)))
            if not chunk:
                raise TTransportException(TTransportException.END_OF_FILE, "the peer closed the connection")
            buffer += chunk
        if size <= 0:
            return b""
        data = bytes(buffer[:size])
        del buffer[:size]
        return data


_CHUNK = 64 << 10
_CALL = struct.Struct("!Ii")  # strict binary protocol: version | CALL, name length
_ARG = struct.Struct("!ibhi")  # seqid, field type, field id, string length
_SEQID = struct.Struct("!i")
_STRICT_CALL = 0x80010000 | TMessageType.CALL
_STOP = 0


@dataclass(frozen=True)
class _TextCall:
    """A method whose arguments are one string (field 1), answered on the short path."""

    api: str
    result: type
    errors: tuple[str, ...]
    """The result struct's fields (its declared exceptions): all unset on a plain answer."""
    reply: bytes | None
    """The answer's bytes up to the seqid for a void method (its STOP follows); ``None``: not void."""

    @classmethod
    def of(cls, service: Any) -> dict[bytes, _TextCall]:
        calls = {}
        for api in service.thrift_services:
            spec = getattr(service, f"{api}_args").thrift_spec
            if list(spec) != [1] or len(spec[1]) != 3 or spec[1][0] != TType.STRING:
                continue
            result = getattr(service, f"{api}_result")
            name = api.encode()
            void = 0 not in result.thrift_spec
            head = struct.pack("!Ii", 0x80010000 | TMessageType.REPLY, len(name)) + name
            fields = tuple(f[1] for f in result.thrift_spec.values())
            if not result.oneway:  # a oneway method's call is left to thriftpy2 (it answers nothing)
                calls[name] = cls(api, result, fields, head if void else None)
        return calls


def _text_call(calls: dict[bytes, _TextCall], buffer: bytearray) -> tuple[_TextCall, int, str | bytes] | None:
    """The buffered call at the front of ``buffer`` (consumed) if it is a whole call of ``calls``."""
    if len(buffer) < 8:
        return None
    version, size = _CALL.unpack_from(buffer)
    if version != _STRICT_CALL or not 0 < size <= 64:
        return None
    call = calls.get(bytes(buffer[8 : 8 + size]))
    at = 8 + size
    if call is None or len(buffer) < at + _ARG.size + 1:
        return None
    seqid, ftype, fid, length = _ARG.unpack_from(buffer, at)
    begin = at + _ARG.size
    end = begin + length
    if ftype != TType.STRING or fid != 1 or length < 0 or len(buffer) <= end or buffer[end] != _STOP:
        return None
    raw = bytes(buffer[begin:end])
    del buffer[: end + 1]
    try:
        return call, seqid, raw.decode("utf-8")
    except UnicodeDecodeError:
        return call, seqid, raw  # what thriftpy2 hands the handler: the check is the handler's


_CONNECTION: contextvars.ContextVar[Connection | None] = contextvars.ContextVar("connection", default=None)


def current_connection() -> Connection:
    """The connection the running handler call came in on (a fresh one outside a server)."""
    connection = _CONNECTION.get()
    if connection is None:  # called outside a ThriftServer connection (e.g. directly in a test)
        connection = Connection()
        _CONNECTION.set(connection)
    return connection


def server_tls_context(certfile: str | Path, keyfile: str | Path | None = None) -> ssl.SSLContext:
    """A TLS server context (TLS 1.2 or newer) with the PEM certificate chain and key."""
    context = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    context.minimum_version = ssl.TLSVersion.TLSv1_2
    context.load_cert_chain(str(certfile), str(keyfile) if keyfile else None)
    return context


def client_tls_context(cafile: str | Path | None = None) -> ssl.SSLContext:
    """A TLS client context that checks the server's certificate and host name.

    ``cafile``: the PEM CA (or self-signed certificate) to trust; ``None`` trusts the system's CAs.
    """
    context = ssl.create_default_context(ssl.Purpose.SERVER_AUTH, cafile=str(cafile) if cafile else None)
    context.minimum_version = ssl.TLSVersion.TLSv1_2
    return context


class ThriftServer:
    """A thriftpy2 asyncio server bound to ``host:port`` (0 picks a free port), TLS with ``tls``.

    ``text_calls=False`` sends every call through thriftpy2's processor (no
    short path: a plain thriftpy2 server, the benchmarks' baseline).
    """

    def __init__(
        self,
        service: Any,
        handler: Any,
        host: str,
        port: int,
        *,
        tls: ssl.SSLContext | None = None,
        text_calls: bool = True,
    ) -> None:
        # client_timeout=None: thriftpy2 would otherwise cut persistent connections after 3 s.
        self._socket = TAsyncServerSocket(host=host, port=port, client_timeout=None, ssl_context=tls)
        self._server = TAsyncServer(TAsyncProcessor(service, handler), self._socket)
        self._handler = handler
        self._text_calls = _TextCall.of(service) if text_calls else {}
        self.host = host
        self.port = port
        self._connections: dict[asyncio.Task[Any], Any] = {}

    async def start(self) -> int:
        """Listen and serve; returns the bound port."""
        self._socket.listen()
        self.port = self._socket.raw_sock.getsockname()[1]
        self._server.loop = asyncio.get_running_loop()
        self._server.server = await self._socket.accept(self._handle)
        return self.port

    async def _handle(self, client: Any) -> None:
        task = asyncio.current_task()
        assert task is not None
        self._connections[task] = client.writer
        connection = Connection(peer=client.writer.get_extra_info("peername"))
        _CONNECTION.set(connection)
        try:
            await self._serve(client, connection)
        finally:
            self._connections.pop(task, None)

    async def _serve(self, client: Any, connection: Connection) -> None:
        """Answer calls until the peer closes; a malformed message closes the connection, quietly."""
        server, calls = self._server, self._text_calls
        reader = _Buffered(client.reader)
        iprot = server.iprot_factory.get_protocol(reader)
        oprot = server.oprot_factory.get_protocol(server.otrans_factory.get_transport(client))
        try:
            while await reader.more():
                call = _text_call(calls, reader.buffer) if calls else None
                if call is None:
                    await server.processor.process(iprot, oprot)
                else:
                    await self._answer(*call, client.writer, oprot)
        except (TTransportException, ConnectionError):
            pass
        except MALFORMED as exc:
            log.info("closing the connection from %s: malformed message: %r", connection.peer, exc)
        except Exception:
            log.exception("closing the connection from %s", connection.peer)
        finally:
            client.close()

    async def _answer(
        self, call: _TextCall, seqid: int, value: str | bytes, writer: asyncio.StreamWriter, oprot: Any
    ) -> None:
        """What thriftpy2's processor does for the call, with the plain void answer written directly."""
        processor, result = self._server.processor, call.result()
        try:
            result.success = await getattr(self._handler, call.api)(value)
        except Exception as exc:
            if not processor.handle_exception(exc, result):
                raise
        if call.reply is not None and all(getattr(result, name) is None for name in call.errors):
            writer.write(call.reply + _SEQID.pack(seqid) + b"\x00")
            await writer.drain()
        else:
            await processor.send_result(oprot, call.api, result, seqid)

    async def stop(self) -> None:
        """Stop accepting and close (idempotent)."""
        server = self._server.server
        if server is None:
            return
        self._server.server = None
        server.close()
        # Close open connections too, so their handlers end before the loop does.
        for writer in list(self._connections.values()):
            writer.close()
        if self._connections:
            await asyncio.wait(list(self._connections), timeout=2)
        with contextlib.suppress(Exception):
            await asyncio.wait_for(server.wait_closed(), 2)
        self._socket.close()


class ThriftClient:
    """One connection to a Thrift service, opened lazily and reopened after a failure.

    Calls are serialised (a thriftpy2 connection carries one request at a
    time) and bounded by ``timeout`` seconds. ``tls`` makes it a TLS
    connection; ``on_connect(client)`` runs on every new connection before
    the call that opened it (e.g. to authenticate it).
    """

    def __init__(
        self,
        service: Any,
        host: str,
        port: int,
        *,
        timeout: float = 5.0,
        tls: ssl.SSLContext | None = None,
        on_connect: Callable[[TAsyncClient], Awaitable[None]] | None = None,
    ) -> None:
        self._service = service
        self.host = host
        self.port = port
        self.timeout = timeout
        self.tls = tls
        self.on_connect = on_connect
        self._client: Any = None
        self._lock = asyncio.Lock()

    async def call(self, method: str, *args: Any) -> Any:
        """Call ``method``; connection errors close the connection and propagate."""
        async with self._lock:
            try:
                async with asyncio.timeout(self.timeout):  # unlike wait_for, never loses a cancellation
                    if self._client is None:
                        self._client = await self._open()
                    return await getattr(self._client, method)(*args)
            except (*CONNECTION_ERRORS, TimeoutError, asyncio.CancelledError):
                self._drop()  # a call cut short leaves its answer on the connection: never reuse it
                raise

    def close(self) -> None:
        """Close the connection (idempotent)."""
        self._drop()

    async def _open(self) -> TAsyncClient:
        client = await self._connect()
        if self.on_connect is not None:
            try:
                await self.on_connect(client)
            except BaseException:
                client.close()
                raise
        return client

    async def _connect(self) -> TAsyncClient:
        # thriftpy2 bounds each socket read and write with asyncio.wait_for, which on
        # Python 3.11 loses a cancellation that arrives as the read completes: a
        # cancelled caller then runs on, and shutdowns waiting for it hang (a lost
        # cancel in about one of ten cancelled calls). The connect keeps its own
        # timeout (it runs in a thread); reads and writes are left to asyncio.timeout.
        timeout_ms = self.timeout * 1000
        sock = TAsyncSocket(
            self.host, self.port, socket_timeout=None, connect_timeout=timeout_ms, ssl_context=self.tls
        )
        transport = TAsyncBufferedTransportFactory().get_transport(sock)
        await transport.open()
        sock.connect_timeout = None
        return TAsyncClient(self._service, TAsyncBinaryProtocolFactory().get_protocol(transport))

    def _drop(self) -> None:
        if self._client is not None:
            with contextlib.suppress(Exception):
                self._client.close()
            self._client = None
