"""Trust boundaries of the HTTP and websocket API (issue 15), on the real server over loopback.

Roles (viewer, operator, admin) from a tokens file and the environment, the one role table, admin
endpoints for tokens and robot credentials; strict JSON at the boundary (valid Unicode, bounded
depth, 415 for a body that is not JSON); validated parameters; TLS.
"""

from __future__ import annotations

import asyncio
import json
import shutil
import ssl
import subprocess
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import httpx
import pytest
import websockets

from txrobot.client import AuthError, TxRobotClient
from txrobot.services.gateway import Gateway, GatewayConfig, create_app
from txrobot.services.gateway._roles import ROUTE_ROLES
from txrobot.shared.locations import DEFAULT_LOCATIONS, MAP_DEPTH_CM, MAP_WIDTH_CM
from txrobot.system import ControlPlane

from conftest import TOKEN, eventually

VIEWER = "viewer-token-for-the-hallway-display"
OPERATOR = "operator-token-for-the-care-team"
TALK = [{"tasks": [{"kind": "LoomoTalk", "parameters": {"text": "hello"}}]}]


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def tokens_file(folder: Path) -> Path:
    path = folder / "tokens.json"
    path.write_text(
        json.dumps(
            {
                "tokens": [
                    {"id": "hallway", "role": "viewer", "token": VIEWER},
                    {"id": "care", "role": "operator", "token": OPERATOR},
                ]
            }
        )
    )
    return path


def config_for(folder: Path, **overrides: Any) -> GatewayConfig:
    settings: dict[str, Any] = {
        "port": 0,
        "robot_port": 0,
        "token": TOKEN,
        "tokens_file": tokens_file(folder),
        "state_dir": folder / "state",
    }
    return GatewayConfig(**{**settings, **overrides})


@pytest.fixture
async def server(plane: ControlPlane, tmp_path: Path) -> AsyncIterator[Gateway]:
    """The gateway with an admin token (TOKEN), a viewer and an operator token from a tokens file."""
    async with Gateway(plane, config_for(tmp_path)) as gateway:
        yield gateway


@pytest.fixture
async def http(server: Gateway) -> AsyncIterator[httpx.AsyncClient]:
    async with httpx.AsyncClient(base_url=server.url, timeout=10) as client:
        yield client


def ws_url(gateway: Gateway, query: str) -> str:
    return gateway.url.replace("http", "ws", 1) + f"/ws?{query}"


async def recv(ws: Any) -> dict[str, Any]:
    return json.loads(await asyncio.wait_for(ws.recv(), 5))


def assert_refused(response: httpx.Response, status: int, kind: str, *words: str) -> None:
    assert response.status_code == status, response.text
    error = response.json()["error"]
    assert error["type"] == kind, error
    for word in words:
        assert word in error["message"], error["message"]


# -- roles ---------------------------------------------------------------------------------------

OPERATOR_CALLS = [
    pytest.param("POST", "/transactions", {"task_lists": TALK}, id="register"),
    pytest.param("DELETE", "/transactions/tx-1", None, id="remove"),
    pytest.param("POST", "/transactions/tx-1/abort", None, id="abort"),
    pytest.param("POST", "/estop", None, id="estop"),
    pytest.param(
        "POST", "/triggers", {"event_type": "Topic", "transaction": {"task_lists": TALK}}, id="trigger"
    ),
    pytest.param("DELETE", "/triggers/trigger-1", None, id="remove-trigger"),
    pytest.param("POST", "/events", {"type": "Topic", "payload": {}}, id="publish"),
    pytest.param("POST", "/llm/requests", {"text": "drive to the kitchen"}, id="llm-request"),
    pytest.param("POST", "/llm/requests/request-1/choose", {"choice": 0}, id="choose"),
    pytest.param("POST", "/chat/sessions/chat-1/messages", {"text": "hi"}, id="chat-send"),
    pytest.param("POST", "/chat/sessions/chat-1/pick", {"choice": 1}, id="chat-pick"),
]
ADMIN_CALLS = [
    pytest.param("PUT", "/parameters/heartbeat.timeout", {"value": 2.0}, id="set-parameter"),
    pytest.param("GET", "/admin/tokens", None, id="list-tokens"),
    pytest.param("POST", "/admin/tokens", {"role": "admin"}, id="create-token"),
    pytest.param("DELETE", "/admin/tokens/care", None, id="revoke-token"),
    pytest.param("GET", "/admin/robots/credentials", None, id="list-credentials"),
    pytest.param("POST", "/admin/robots/loomo-1/credentials", None, id="issue-credential"),
    pytest.param("PUT", "/admin/robots/loomo-1/credentials", {"secret": "s" * 32}, id="set-credential"),
    pytest.param("DELETE", "/admin/robots/loomo-1/credentials", None, id="revoke-credential"),
]


@pytest.mark.parametrize(("method", "path", "body"), OPERATOR_CALLS + ADMIN_CALLS)
async def test_one_token_does_everything_no_more_a_viewer_is_403_naming_the_role(
    plane, http, method, path, body
):
    needed = "admin" if path.startswith(("/admin", "/parameters")) else "operator"
    before = await plane.transactions.list(), await plane.parameters.list()
    response = await http.request(method, path, json=body, headers=bearer(VIEWER))
    assert_refused(response, 403, "Forbidden", f"needs the {needed} role", "viewer")
    assert (await plane.transactions.list(), await plane.parameters.list()) == before


@pytest.mark.parametrize(("method", "path", "body"), ADMIN_CALLS)
async def test_one_token_does_everything_no_more_an_operator_is_403_on_admin_calls(
    plane, http, method, path, body
):
    response = await http.request(method, path, json=body, headers=bearer(OPERATOR))
    assert_refused(response, 403, "Forbidden", "needs the admin role", "operator")
    assert plane.credentials.robots() == []


async def test_an_operator_runs_transactions_triggers_events_and_the_emergency_stop(http):
    for method, path, body in (
        ("POST", "/transactions", {"task_lists": TALK}),
        ("POST", "/triggers", {"event_type": "Topic", "transaction": {"task_lists": TALK}}),
        ("POST", "/events", {"type": "Topic", "payload": {}}),
        ("POST", "/estop", None),
    ):
        response = await http.request(method, path, json=body, headers=bearer(OPERATOR))
        assert response.status_code in (201, 202), response.text


async def test_a_viewer_reads_everything_an_admin_does_everything(http):
    for path in ("/transactions", "/triggers", "/parameters", "/robots", "/resources", "/map"):
        assert (await http.get(path, headers=bearer(VIEWER))).status_code == 200, path
    response = await http.put("/parameters/heartbeat.timeout", json={"value": 2.5}, headers=bearer(TOKEN))
    assert response.status_code == 200, response.text


def test_every_route_of_the_app_has_its_role_in_the_one_table(plane):
    paths = create_app(plane, TOKEN, GatewayConfig(token=TOKEN)).openapi()["paths"]
    operations = {(method.upper(), path) for path, item in paths.items() for method in item}
    http_entries = {key for key in ROUTE_ROLES if key[0] != "WS"}
    assert operations == http_entries


async def test_reads_need_a_viewer_token_once_open_reads_is_off(plane, tmp_path):
    async with (
        Gateway(plane, config_for(tmp_path, open_reads=False)) as gateway,
        httpx.AsyncClient(base_url=gateway.url, timeout=10) as http,
    ):
        assert_refused(await http.get("/transactions"), 401, "Unauthorized")
        assert (await http.get("/transactions", headers=bearer(VIEWER))).status_code == 200
        for open_path in ("/health", "/", "/ui/main.js", "/openapi.json"):
            assert (await http.get(open_path)).status_code == 200, open_path


async def test_the_generated_first_token_is_an_admin_token(plane, tmp_path):
    config = GatewayConfig(port=0, robot_port=0, token=None, tokens_file=None, state_dir=tmp_path)
    async with Gateway(plane, config) as gateway, httpx.AsyncClient(base_url=gateway.url) as http:
        assert gateway.token_generated and gateway.token == (tmp_path / "token").read_text().strip()
        response = await http.put(
            "/parameters/heartbeat.timeout", json={"value": 2.0}, headers=bearer(gateway.token)
        )
        assert response.status_code == 200, response.text


async def test_a_token_created_over_the_api_has_its_role_is_listed_without_secrets_and_revoked(
    plane, server, http, tmp_path
):
    created = await http.post(
        "/admin/tokens", json={"role": "operator", "label": "night shift"}, headers=bearer(TOKEN)
    )
    assert created.status_code == 201, created.text
    secret, token_id = created.json()["token"], created.json()["id"]
    assert (await http.post("/estop", headers=bearer(secret))).status_code == 201
    listed = await http.get("/admin/tokens", headers=bearer(TOKEN))
    assert {(t["id"], t["role"], t["source"]) for t in listed.json()} == {
        ("environment", "admin", "environment"),
        ("hallway", "viewer", "file"),
        ("care", "operator", "file"),
        (token_id, "operator", "api"),
    }
    stored = (tmp_path / "state" / "tokens.json").read_text()
    for text in (listed.text, stored):
        assert secret not in text and VIEWER not in text and TOKEN not in text
    assert (await http.delete(f"/admin/tokens/{token_id}", headers=bearer(TOKEN))).status_code == 200
    assert_refused(await http.post("/estop", headers=bearer(secret)), 401, "Unauthorized")


async def test_a_created_token_survives_a_restart_as_a_hash(plane, tmp_path):
    config = config_for(tmp_path)
    async with Gateway(plane, config) as first, httpx.AsyncClient(base_url=first.url) as http:
        secret = (await http.post("/admin/tokens", json={"role": "viewer"}, headers=bearer(TOKEN))).json()[
            "token"
        ]
    async with Gateway(plane, config) as second, httpx.AsyncClient(base_url=second.url) as http:
        assert_refused(await http.post("/estop", headers=bearer(secret)), 403, "Forbidden", "operator")


async def test_a_configured_token_cannot_be_revoked_over_the_api(http):
    for token_id in ("environment", "care"):
        response = await http.delete(f"/admin/tokens/{token_id}", headers=bearer(TOKEN))
        assert_refused(response, 409, "TokenNotRevocable", "configuration")
    assert_refused(await http.delete("/admin/tokens/nope", headers=bearer(TOKEN)), 404, "UnknownToken")


async def test_a_tokens_file_may_hold_sha256_hashes_instead_of_tokens(plane, tmp_path):
    import hashlib

    path = tmp_path / "tokens.toml"
    digest = hashlib.sha256(OPERATOR.encode()).hexdigest()
    path.write_text(f'[[tokens]]\nid = "care"\nrole = "operator"\nsha256 = "{digest}"\n')
    config = GatewayConfig(port=0, robot_port=0, token=None, tokens_file=path, state_dir=tmp_path)
    async with Gateway(plane, config) as gateway, httpx.AsyncClient(base_url=gateway.url) as http:
        assert gateway.token is None and not (tmp_path / "token").exists()
        assert (await http.post("/estop", headers=bearer(OPERATOR))).status_code == 201


async def test_robot_credentials_are_issued_configured_listed_and_revoked_by_an_admin(plane, http):
    issued = await http.post("/admin/robots/loomo-1/credentials", headers=bearer(TOKEN))
    assert issued.status_code == 201, issued.text
    assert plane.credentials.verify("loomo-1", issued.json()["secret"])
    configured = await http.put(
        "/admin/robots/loomo-2/credentials", json={"secret": "x" * 40}, headers=bearer(TOKEN)
    )
    assert configured.status_code == 200 and plane.credentials.verify("loomo-2", "x" * 40)
    listed = await http.get("/admin/robots/credentials", headers=bearer(TOKEN))
    assert listed.json() == {"robots": ["loomo-1", "loomo-2"]}
    assert issued.json()["secret"] not in listed.text
    assert (await http.delete("/admin/robots/loomo-1/credentials", headers=bearer(TOKEN))).status_code == 204
    assert plane.credentials.robots() == ["loomo-2"]
    missing = await http.delete("/admin/robots/loomo-1/credentials", headers=bearer(TOKEN))
    assert missing.status_code == 404


async def test_a_robot_secret_too_short_is_422(http):
    response = await http.put(
        "/admin/robots/loomo-1/credentials", json={"secret": "short"}, headers=bearer(TOKEN)
    )
    assert_refused(response, 422, "ValidationError", "secret")


# -- the websocket's roles -----------------------------------------------------------------------


async def test_a_viewer_websocket_gets_events_but_may_not_publish(plane, server):
    async with websockets.connect(ws_url(server, f"token={VIEWER}&topics=Topic")) as ws:
        assert (await recv(ws))["op"] == "subscribed"
        await ws.send(json.dumps({"op": "publish", "type": "Topic", "payload": {}}))
        answer = await recv(ws)
        assert answer["op"] == "error" and "operator role" in answer["message"], answer
        await plane.bus.publish("Topic", {"n": 1})
        assert (await recv(ws))["event"]["payload"] == {"n": 1}


async def test_an_operator_websocket_may_publish(server):
    async with websockets.connect(ws_url(server, f"token={OPERATOR}")) as ws:
        await ws.send(json.dumps({"op": "publish", "type": "Topic", "payload": {}}))
        assert (await recv(ws))["op"] == "published"


async def test_a_revoked_token_closes_its_open_websocket(plane, server, http):
    secret = (await http.post("/admin/tokens", json={"role": "viewer"}, headers=bearer(TOKEN))).json()
    async with websockets.connect(ws_url(server, f"token={secret['token']}&topics=Topic")) as ws:
        assert (await recv(ws))["op"] == "subscribed"
        await http.delete(f"/admin/tokens/{secret['id']}", headers=bearer(TOKEN))
        await plane.bus.publish("Topic", {})
        with pytest.raises(websockets.ConnectionClosed) as closed:
            await recv(ws)
        assert closed.value.rcvd is not None and closed.value.rcvd.code == 1008


# -- the client and the CLI with a token of the right role -----------------------------------------


async def test_the_client_works_with_a_token_of_the_right_role(server):
    async with TxRobotClient(server.url, OPERATOR) as operator, TxRobotClient(server.url, VIEWER) as viewer:
        tx = await operator.submit_transaction({"task_lists": TALK})
        assert [t.id for t in await viewer.transactions()] == [tx.id]
        with pytest.raises(AuthError, match="needs the operator role") as refused:
            await viewer.estop()
        assert refused.value.status == 403
        with pytest.raises(AuthError, match="needs the admin role"):
            await operator.set_parameter("heartbeat.timeout", 2.0)


async def txrobot_cli(*args: str) -> tuple[int, str, str]:
    """Run ``txrobot ARGS`` without blocking the loop the gateway serves on."""
    import os
    import sys

    env = {k: v for k, v in os.environ.items() if not k.startswith("TXROBOT_")}
    process = await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "txrobot.cli",
        *args,
        env=env,
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE,
    )
    out, err = await asyncio.wait_for(process.communicate(), 30)
    return process.returncode or 0, out.decode(), err.decode()


async def test_the_cli_works_with_a_token_of_the_right_role(server):
    code, out, _ = await txrobot_cli("estop", "--url", server.url, "--token", OPERATOR)
    assert code == 0 and "emergency stop" in out
    code, _, err = await txrobot_cli("estop", "--url", server.url, "--token", VIEWER)
    assert code == 1 and "needs the operator role" in err, err
    code, out, _ = await txrobot_cli("status", "--url", server.url, "--token", VIEWER)
    assert code == 0 and "transactions" in out


# -- strict JSON at the boundary -------------------------------------------------------------------

SURROGATE_BODIES = [
    pytest.param(
        "POST", "/transactions", '{"label": "\\ud800", "task_lists": ' + json.dumps(TALK) + "}", id="label"
    ),
    pytest.param(
        "POST",
        "/transactions",
        '{"task_lists": [{"tasks": [{"kind": "LoomoTalk", "parameters": {"text": "a\\udfffb"}}]}]}',
        id="task-parameter",
    ),
    pytest.param("POST", "/events", '{"type": "Topic", "payload": {"\\ud800": 1}}', id="event-payload-key"),
    pytest.param(
        "PUT", "/parameters/map.locations", '{"value": {"\\ud800": {"x_cm": 1, "y_cm": 1}}}', id="parameter"
    ),
]


@pytest.mark.parametrize(("method", "path", "body"), SURROGATE_BODIES)
async def test_a_lone_surrogate_in_a_text_field_is_422_and_nothing_is_stored(plane, http, method, path, body):
    events = plane.bus.subscribe("**")
    response = await http.request(
        method, path, content=body.encode(), headers={**bearer(TOKEN), "content-type": "application/json"}
    )
    assert_refused(response, 422, "ValidationError", "surrogate")
    assert response.json()["error"]["field"] == "body"
    listed = await http.get("/transactions")
    assert listed.status_code == 200 and listed.json() == []
    assert (await plane.parameters.list())["map.locations"] == DEFAULT_LOCATIONS
    assert events.qsize() == 0


async def test_a_surrogate_pair_is_a_character_and_accepted(http):
    body = '{"label": "\\ud83d\\ude00", "task_lists": ' + json.dumps(TALK) + "}"
    response = await http.post(
        "/transactions", content=body.encode(), headers={**bearer(TOKEN), "content-type": "application/json"}
    )
    assert response.status_code == 201 and response.json()["label"] == "\N{GRINNING FACE}"


async def test_a_body_nested_10000_deep_is_422(http):
    body = '{"task_lists": ' + "[" * 10_000 + "]" * 10_000 + "}"
    response = await http.post(
        "/transactions", content=body.encode(), headers={**bearer(TOKEN), "content-type": "application/json"}
    )
    assert_refused(response, 422, "ValidationError", "nested deeper than 64")


async def test_a_text_plain_body_on_a_json_endpoint_is_415(http):
    response = await http.post(
        "/transactions",
        content=b"drive to the kitchen",
        headers={**bearer(TOKEN), "content-type": "text/plain"},
    )
    assert_refused(response, 415, "UnsupportedMediaType", "application/json", "text/plain")


async def test_a_websocket_message_nested_10000_deep_gets_an_error_and_the_connection_stays_open(server):
    async with websockets.connect(ws_url(server, f"token={TOKEN}"), max_size=None) as ws:
        await ws.send('{"op": "publish", "type": "Topic", "payload": ' + "[" * 10_000 + "]" * 10_000 + "}")
        answer = await recv(ws)
        assert answer["op"] == "error" and "nested deeper than 64" in answer["message"], answer
        await ws.send(json.dumps({"op": "ping"}))
        assert await recv(ws) == {"op": "pong"}


async def test_a_lone_surrogate_in_a_websocket_message_is_refused_and_not_published(plane, server):
    events = plane.bus.subscribe("Topic")
    async with websockets.connect(ws_url(server, f"token={TOKEN}")) as ws:
        await ws.send('{"op": "publish", "type": "Topic", "payload": {"text": "\\ud800"}}')
        answer = await recv(ws)
        assert answer["op"] == "error" and "surrogate" in answer["message"], answer
    assert events.qsize() == 0


# -- parameters validate their content -------------------------------------------------------------

BAD_LOCATIONS = [
    pytest.param({}, "at least 1", id="empty"),
    pytest.param({"kitchen": {"x_cm": MAP_WIDTH_CM + 1, "y_cm": 10}}, "less than or equal", id="outside-x"),
    pytest.param({"kitchen": {"x_cm": 10, "y_cm": -1}}, "greater than or equal", id="outside-y"),
    pytest.param({" kitchen": {"x_cm": 10, "y_cm": 10}}, "printable", id="padded-name"),
    pytest.param({"kit\nchen": {"x_cm": 10, "y_cm": 10}}, "printable", id="control-character"),
]


@pytest.mark.parametrize(("value", "words"), BAD_LOCATIONS)
async def test_map_locations_must_be_named_points_inside_the_map_and_a_bad_value_keeps_the_old(
    plane, http, value, words
):
    response = await http.put("/parameters/map.locations", json={"value": value}, headers=bearer(TOKEN))
    assert_refused(response, 422, "InvalidParameterValue", words)
    assert (await http.get("/parameters/map.locations")).json()["value"] == DEFAULT_LOCATIONS
    assert plane.world.locations == DEFAULT_LOCATIONS


async def test_a_location_on_the_map_edge_is_accepted_and_the_world_view_follows(plane, http):
    value = {"corner": {"x_cm": MAP_WIDTH_CM, "y_cm": MAP_DEPTH_CM}}
    response = await http.put("/parameters/map.locations", json={"value": value}, headers=bearer(TOKEN))
    assert response.status_code == 200, response.text
    await eventually(lambda: plane.world.locations == value)


def test_the_map_bounds_in_shared_are_the_twins_apartment():
    from txrobot.twin import APARTMENT

    assert (APARTMENT.width_cm, APARTMENT.depth_cm) == (MAP_WIDTH_CM, MAP_DEPTH_CM)


# -- TLS -------------------------------------------------------------------------------------------


def self_signed(folder: Path) -> tuple[Path, Path]:
    """A certificate for 127.0.0.1 and its key, made by the openssl CLI (no ``cryptography`` here)."""
    if shutil.which("openssl") is None:
        pytest.skip("no openssl CLI to make a test certificate")
    cert, key = folder / "cert.pem", folder / "key.pem"
    subprocess.run(
        [
            "openssl",
            "req",
            "-x509",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-days",
            "1",
            "-subj",
            "/CN=127.0.0.1",
            "-addext",
            "subjectAltName=IP:127.0.0.1",
            "-keyout",
            str(key),
            "-out",
            str(cert),
        ],
        check=True,
        capture_output=True,
    )
    return cert, key


async def test_tls_serves_https_and_wss_with_the_configured_certificate(plane, tmp_path):
    cert, key = self_signed(tmp_path)
    config = config_for(tmp_path, tls_certfile=cert, tls_keyfile=key)
    trusted = ssl.create_default_context(cafile=str(cert))
    async with Gateway(plane, config) as gateway:
        assert gateway.url.startswith("https://127.0.0.1:")
        async with httpx.AsyncClient(base_url=gateway.url, verify=trusted) as https:
            assert (await https.get("/health")).json()["status"] == "ok"
        async with websockets.connect(ws_url(gateway, f"token={VIEWER}"), ssl=trusted) as ws:
            await ws.send(json.dumps({"op": "ping"}))
            assert await recv(ws) == {"op": "pong"}
        with pytest.raises(httpx.ConnectError):
            async with httpx.AsyncClient(base_url=gateway.url) as unverified:
                await unverified.get("/health")


def test_tls_needs_both_the_certificate_and_the_key(plane, tmp_path):
    gateway = Gateway(plane, config_for(tmp_path, tls_certfile=tmp_path / "cert.pem"))
    with pytest.raises(ValueError, match="both a certificate and its key"):
        gateway._tls_options()


# -- wall-clock timestamps -------------------------------------------------------------------------


async def test_created_at_is_an_rfc3339_wall_clock_moment_in_rest_and_on_the_websocket(server, http):
    from datetime import UTC, datetime

    async with websockets.connect(ws_url(server, f"token={VIEWER}&topics=transaction.*")) as ws:
        assert (await recv(ws))["op"] == "subscribed"
        before = datetime.now(UTC)
        created = (
            await http.post("/transactions", json={"task_lists": TALK}, headers=bearer(OPERATOR))
        ).json()
        event = (await recv(ws))["event"]["payload"]["transaction"]
    moment = datetime.fromisoformat(created["created_at"])
    assert created["created_at"].endswith("Z") and abs((moment - before).total_seconds()) < 5
    assert created["ended_at"] is None  # queued: no robot, it has not ended
    assert event["created_at"] == created["created_at"]
    listed = (await http.get(f"/transactions/{created['id']}")).json()
    assert listed["created_at"] == created["created_at"]


# -- the login link --------------------------------------------------------------------------------


async def test_txrobot_up_prints_a_login_link_with_the_token_in_the_fragment(plane, tmp_path):
    from txrobot._up import login_lines

    config = GatewayConfig(port=0, robot_port=0, token=None, tokens_file=None, state_dir=tmp_path)
    async with Gateway(plane, config) as gateway:
        generated, link = login_lines(gateway, interactive=False)
        assert generated == f"generated API token (shown once): {gateway.token}"
        assert link == f"open {gateway.url}/#token={gateway.token} to log in (admin)"
    async with Gateway(plane, config) as again:  # the kept token: a link only at a terminal
        assert login_lines(again, interactive=True) == [
            f"open {again.url}/#token={again.token} to log in (admin)"
        ]
        [hidden] = login_lines(again, interactive=False)
        assert again.token not in hidden and "token" in hidden
