"""A first end-to-end check: HTTP, websocket and Thrift on loopback."""

from __future__ import annotations

import json

import httpx
import websockets

from conftest import TOKEN

AUTH = {"Authorization": f"Bearer {TOKEN}"}


def without_last_id(message: dict) -> dict:
    """A ``subscribed`` answer without its ``last_id`` (where a client could resume from)."""
    return {key: value for key, value in message.items() if key != "last_id"}


async def test_a_transaction_runs_on_a_thrift_robot_and_events_reach_the_websocket(gateway, thrift_loomo):
    await thrift_loomo("loomo-1")
    ws_url = gateway.url.replace("http", "ws") + f"/ws?token={TOKEN}&topics=transaction.*"
    async with httpx.AsyncClient(base_url=gateway.url) as client, websockets.connect(ws_url) as ws:
        assert without_last_id(json.loads(await ws.recv())) == {
            "op": "subscribed",
            "topics": ["transaction.*"],
        }
        body = {"task_lists": [{"tasks": [{"kind": "LoomoDrive", "parameters": {"location": "kitchen"}}]}]}
        response = await client.post("/transactions", json=body, headers=AUTH)
        assert response.status_code == 201
        states = [json.loads(await ws.recv())["event"]["payload"]["transaction"]["state"] for _ in range(3)]
        assert states == ["queued", "running", "finished"]
        robots = (await client.get("/robots")).json()
        assert robots[0]["id"] == "loomo-1" and robots[0]["online"] is True
