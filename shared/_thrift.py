"""Small asyncio helpers over thriftpy2: a server on any port, a reconnecting client."""

from __future__ import annotations

import asyncio
import contextlib
from typing import Any

from thriftpy2.contrib.aio.client import TAsyncClient
from thriftpy2.contrib.aio.processor import TAsyncProcessor
from thriftpy2.contrib.aio.protocol.binary import TAsyncBinaryProtocolFactory
from thriftpy2.contrib.aio.server import TAsyncServer
from thriftpy2.contrib.aio.socket import TAsyncServerSocket, TAsyncSocket
from thriftpy2.contrib.aio.transport.buffered import TAsyncBufferedTransportFactory
from thriftpy2.thrift import TApplicationException
from thriftpy2.transport import TTransportException

__all__ = ["CONNECTION_ERRORS", "ThriftClient", "ThriftServer"]

#: What a broken or refused connection raises.
CONNECTION_ERRORS = (
    TTransportException,
    TApplicationException,
    OSError,
    asyncio.IncompleteReadError,
    EOFError,
)


class ThriftServer:
    """A thriftpy2 asyncio server bound to ``host:port`` (0 picks a free port)."""

    def __init__(self, service: Any, handler: Any, host: str, port: int) -> None:
        # client_timeout=None: thriftpy2 would otherwise cut persistent connections after 3 s.
        self._socket = TAsyncServerSocket(host=host, port=port, client_timeout=None)
        self._server = TAsyncServer(TAsyncProcessor(service, handler), self._socket)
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
        try:
            await self._server.handle(client)
        finally:
            self._connections.pop(task, None)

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
    time) and bounded by ``timeout`` seconds.
    """

    def __init__(self, service: Any, host: str, port: int, *, timeout: float = 5.0) -> None:
        self._service = service
        self.host = host
        self.port = port
        self.timeout = timeout
        self._client: Any = None
        self._lock = asyncio.Lock()

    async def call(self, method: str, *args: Any) -> Any:
        """Call ``method``; connection errors close the connection and propagate."""
        async with self._lock:
            try:
                async with asyncio.timeout(self.timeout):  # unlike wait_for, never loses a cancellation
                    if self._client is None:
                        self._client = await self._connect()
                    return await getattr(self._client, method)(*args)
            except (*CONNECTION_ERRORS, TimeoutError):
                self._drop()
                raise

    def close(self) -> None:
        """Close the connection (idempotent)."""
        self._drop()

    async def _connect(self) -> TAsyncClient:
        # thriftpy2 bounds each socket read and write with asyncio.wait_for, which on
        # Python 3.11 loses a cancellation that arrives as the read completes: a
        # cancelled caller then runs on, and shutdowns waiting for it hang (a lost
        # cancel in about one of ten cancelled calls). The connect keeps its own
        # timeout (it runs in a thread); reads and writes are left to asyncio.timeout.
        sock = TAsyncSocket(self.host, self.port, socket_timeout=None, connect_timeout=self.timeout * 1000)
        transport = TAsyncBufferedTransportFactory().get_transport(sock)
        await transport.open()
        sock.connect_timeout = None
        return TAsyncClient(self._service, TAsyncBinaryProtocolFactory().get_protocol(transport))

    def _drop(self) -> None:
        if self._client is not None:
            with contextlib.suppress(Exception):
                self._client.close()
            self._client = None
