"""Ready only once warm: /llm and /health say warming, and requests get 503 + Retry-After until then."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator

import httpx
import pytest
from _llm_fakes import KITCHEN, ScriptedBackend

from txrobot._llm_setup import warm_up
from txrobot.llm.backends import Readiness, readiness_of, warm_backend
from txrobot.services.gateway import Gateway, GatewayConfig

from conftest import TOKEN, eventually

AUTH = {"Authorization": f"Bearer {TOKEN}"}


class SlowWarmingBackend(ScriptedBackend):
    """A local model stand-in: ``load`` then ``warm`` take until ``release`` is set (or fail)."""

    def __init__(self, *, error: Exception | None = None) -> None:
        super().__init__([KITCHEN], cycle=True)
        self.release = asyncio.Event()
        self.error = error
        self.loaded = False

    async def load(self) -> None:
        await self.release.wait()
        self.loaded = True

    async def warm(self, messages, schema) -> None:
        self.calls.append({"warm": messages, "schema": schema})
        await self.load()
        if self.error is not None:
            raise self.error


@pytest.fixture
def backend() -> SlowWarmingBackend:
    return SlowWarmingBackend()


@pytest.fixture
async def client(plane, backend, tmp_path) -> AsyncIterator[httpx.AsyncClient]:
    service = plane.add_llm(backend)
    config = GatewayConfig(port=0, robot_port=0, token=TOKEN, state_dir=tmp_path)
    async with (
        Gateway(plane, config) as server,
        httpx.AsyncClient(base_url=server.url, headers=AUTH, timeout=10) as http,
    ):
        yield http
    await service.stop()


async def _states(client: httpx.AsyncClient) -> tuple[str, str]:
    llm, health = await client.get("/llm"), await client.get("/health")
    return llm.json()["state"], health.json()["llm"]


async def test_requests_are_refused_with_retry_after_until_the_model_is_warm(client, plane, backend):
    warming = asyncio.create_task(warm_up(plane.llm))
    await eventually(lambda: readiness_of(backend).state is Readiness.WARMING)
    assert await _states(client) == ("warming", "warming")
    refused = await client.post("/llm/requests", json={"text": "drive to the kitchen"})
    assert refused.status_code == 503
    assert int(refused.headers["Retry-After"]) >= 1
    assert refused.json()["error"]["type"] == "Warming"
    assert "warming up" in refused.json()["error"]["message"]
    assert backend.calls[0]["schema"] is not None  # warmed with the guide's schema
    backend.release.set()
    await asyncio.wait_for(warming, 5)
    assert await _states(client) == ("ready", "ready")
    assert (await client.get("/llm")).json()["warm_seconds"] >= 0
    answered = await client.post("/llm/requests", json={"text": "drive to the kitchen"})
    assert answered.status_code == 201 and answered.json()["state"] == "ready"


@pytest.mark.parametrize(
    "backend",
    [pytest.param(SlowWarmingBackend(error=OSError("model file missing")), id="failed-warm-up")],
)
async def test_a_failed_warm_up_is_reported_and_requests_are_let_through(client, plane, backend, capsys):
    backend.release.set()
    await warm_up(plane.llm)
    assert "could not be loaded: model file missing" in capsys.readouterr().out
    status = (await client.get("/llm")).json()
    assert status["state"] == "failed" and status["warm_error"] == "model file missing"
    assert (await client.get("/health")).json()["llm"] == "failed"
    answered = await client.post("/llm/requests", json={"text": "drive to the kitchen"})
    assert answered.status_code == 201


async def test_a_cancelled_warm_up_leaves_the_backend_cold():
    backend = SlowWarmingBackend()
    warming = asyncio.create_task(warm_backend(backend, [], None))
    await eventually(lambda: readiness_of(backend).state is Readiness.WARMING)
    warming.cancel()
    with pytest.raises(asyncio.CancelledError):
        await warming
    assert readiness_of(backend).state is Readiness.COLD


@pytest.mark.parametrize(
    ("backend", "state"),
    [
        pytest.param(ScriptedBackend([KITCHEN]), Readiness.READY, id="nothing-to-load"),
        pytest.param(SlowWarmingBackend(), Readiness.COLD, id="local-not-loaded"),
    ],
)
def test_a_backend_never_warmed_is_ready_or_cold(backend, state):
    assert readiness_of(backend).state is state


async def test_health_has_no_llm_state_without_a_language_model(plane, tmp_path):
    config = GatewayConfig(port=0, robot_port=0, token=TOKEN, state_dir=tmp_path)
    async with Gateway(plane, config) as server, httpx.AsyncClient(base_url=server.url) as http:
        body = (await http.get("/health")).json()
    assert body["status"] == "ok" and body["llm"] is None


async def test_the_chat_page_says_the_model_is_warming_up_until_it_is_warm(tmp_path):
    from _webui import browser, expect, open_chat, running_stack

    backend = SlowWarmingBackend()
    async with running_stack(backend, tmp_path) as stack, browser() as chromium:
        warming = asyncio.create_task(warm_up(stack.llm))
        await eventually(lambda: readiness_of(backend).state is Readiness.WARMING)
        page = await open_chat(await chromium.new_context(), stack)
        notice = page.locator("#notice")
        await expect(notice).to_contain_text("warming up", timeout=10_000)
        backend.release.set()
        await asyncio.wait_for(warming, 5)
        await expect(notice).to_be_hidden(timeout=10_000)
