"""A minimal HTTP/1.1 client on asyncio streams: pre-built request bytes, ``Content-Length`` framing.

It costs far less CPU per request than the servers it loads (see the "client
check" table of ``bench_gateway_rest.py``, against ``httpx.AsyncClient``).
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass

from _gateway import HOST, TOKEN


@dataclass(frozen=True)
class Endpoint:
    """One request, sent again and again."""

    label: str
    method: str
    path: str
    body: str | None = None
    auth: bool = False

    def headers(self) -> dict[str, str]:
        headers = {"accept": "application/json"}
        if self.body is not None:
            headers["content-type"] = "application/json"
        if self.auth:
            headers["authorization"] = f"Bearer {TOKEN}"
        return headers

    def raw(self, port: int) -> bytes:
        body = (self.body or "").encode()
        lines = [f"{self.method} {self.path} HTTP/1.1", f"host: {HOST}:{port}"]
        lines += [f"{name}: {value}" for name, value in self.headers().items()]
        if self.body is not None:
            lines.append(f"content-length: {len(body)}")
        return ("\r\n".join(lines) + "\r\n\r\n").encode() + body


class RawHttp:
    """One keep-alive HTTP/1.1 connection; responses framed by Content-Length."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader, self.writer = reader, writer

    @classmethod
    async def open(cls, port: int) -> RawHttp:
        reader, writer = await asyncio.open_connection(HOST, port)
        return cls(reader, writer)

    async def request(self, raw: bytes) -> tuple[int, bytes]:
        self.writer.write(raw)
        head = await self.reader.readuntil(b"\r\n\r\n")
        status = int(head[9:12])
        lower = head.lower()
        at = lower.find(b"\r\ncontent-length:")
        if at < 0:
            raise RuntimeError(f"response without content-length: {head[:200]!r}")
        end = lower.index(b"\r\n", at + 2)
        length = int(lower[at + 17 : end])
        return status, await self.reader.readexactly(length)

    def close(self) -> None:
        self.writer.close()
