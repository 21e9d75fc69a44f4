"""``txrobot node``: one simulated Loomo as a separate robot-node process (Thrift)."""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import ssl
from pathlib import Path

import httpx

from txrobot.services.parameters import DEFAULT_LOCATIONS
from txrobot.shared._thrift import client_tls_context
from txrobot.shared.robot.thrift_link import ThriftLink
from txrobot.twin import FakeLoomo

__all__ = ["run_node"]

log = logging.getLogger(__name__)


async def run_node(args: argparse.Namespace) -> int:
    """Serve until cancelled; reconnects while the gateway is away."""
    locations = await _locations(args.api, args.connect_timeout) if args.api else DEFAULT_LOCATIONS
    node = FakeLoomo(
        args.robot, x_cm=args.x, y_cm=args.y, locations=lambda: locations, time_scale=args.time_scale
    )
    (gateway_host, gateway_port), *fallbacks = _addresses(args.gateway)
    listen_host, listen_port = _address(args.listen)
    link = ThriftLink(
        node,
        gateway_host,
        gateway_port,
        fallbacks=fallbacks,
        listen_host=listen_host,
        listen_port=listen_port,
        advertise_host=args.advertise,
        heartbeat_interval=args.heartbeat,
        secret=_secret(args),
        tls=_tls(args),
    )
    await _start_with_retry(link, args.connect_timeout)
    print(
        f"txrobot node: {args.robot} registered at {args.gateway}, serving commands on port {link.port}",
        flush=True,
    )
    try:
        await asyncio.Event().wait()
    except asyncio.CancelledError:
        print(f"txrobot node: {args.robot} stopping", flush=True)
    finally:
        await link.stop()
    return 0


async def _start_with_retry(link: ThriftLink, timeout: float) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while True:
        try:
            await link.start()
            return
        except Exception as exc:  # the gateway may still be starting
            if loop.time() > deadline:
                raise SystemExit(f"txrobot node: cannot register with the gateway: {exc}") from exc
            log.info("gateway not ready (%s); retrying", exc)
            await asyncio.sleep(0.5)


async def _locations(api: str, timeout: float) -> dict:
    """The map's named locations from the API, retried while it starts."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    async with httpx.AsyncClient(base_url=api, timeout=5) as client:
        while True:
            try:
                response = await client.get("/parameters/map.locations")
                response.raise_for_status()
                return response.json()["value"]
            except (httpx.HTTPError, KeyError, ValueError) as exc:
                if loop.time() > deadline:
                    raise SystemExit(
                        f"txrobot node: cannot read the named locations from {api}: {exc}"
                    ) from exc
                await asyncio.sleep(0.5)


def _address(text: str) -> tuple[str, int]:
    host, _, port = text.strip().rpartition(":")
    if not host or not port.isdigit() or not 0 <= int(port) < 65536:
        raise SystemExit(f"txrobot node: expected HOST:PORT, got {text!r}")
    return host, int(port)


def _addresses(text: str) -> list[tuple[str, int]]:
    """``HOST:PORT[,HOST:PORT...]``: the gateways' robot ports, the first tried first."""
    return [_address(part) for part in text.split(",")]


def _secret(args: argparse.Namespace) -> str:
    """The robot's secret: ``--secret``, else ``--secret-file`` (the secret, or JSON ``{robot: secret}``)."""
    if args.secret:
        return args.secret
    if not args.secret_file:
        return ""
    try:
        text = Path(args.secret_file).read_text().strip()
    except OSError as exc:
        raise SystemExit(f"txrobot node: cannot read the secret file: {exc}") from exc
    if not text.startswith("{"):
        return text
    try:
        return str(json.loads(text)[args.robot])
    except (ValueError, KeyError) as exc:
        raise SystemExit(f"txrobot node: {args.secret_file} has no secret for {args.robot!r}") from exc


def _tls(args: argparse.Namespace) -> ssl.SSLContext | None:
    if not (args.tls or args.tls_ca):
        return None
    try:
        return client_tls_context(args.tls_ca)
    except (OSError, ssl.SSLError) as exc:
        raise SystemExit(f"txrobot node: cannot load the TLS CA {args.tls_ca}: {exc}") from exc
