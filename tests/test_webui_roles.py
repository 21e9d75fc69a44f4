"""The chat page by role, and the login link, in headless system Chromium against the real gateway.

A viewer watches (map, events, transactions, the chat) with the controls disabled and explained,
and the server refuses its sends with 403 anyway; an operator chats and picks. ``txrobot up``'s
login link carries the token in the URL fragment, which the page keeps and removes.
"""

from __future__ import annotations

from typing import Any

import httpx
import pytest
from _llm_fakes import KITCHEN
from _webui import KeywordBackend, Stack, browser, expect, running_stack, say

from conftest import TOKEN

pytestmark = pytest.mark.timeout(60)

TALK = [{"tasks": [{"kind": "LoomoTalk", "parameters": {"text": "hello"}}]}]


@pytest.fixture
async def stack(tmp_path):
    async with running_stack(KeywordBackend([("kitchen", KITCHEN)], default=KITCHEN), tmp_path) as running:
        yield running


@pytest.fixture
async def chromium():
    async with browser() as instance:
        yield instance


async def new_token(stack: Stack, role: str) -> str:
    """A token with ``role``, created over the admin API."""
    async with httpx.AsyncClient(base_url=stack.gateway.url) as http:
        response = await http.post(
            "/admin/tokens", json={"role": role}, headers={"Authorization": f"Bearer {TOKEN}"}
        )
    assert response.status_code == 201, response.text
    return response.json()["token"]


async def log_in(context: Any, stack: Stack, token: str) -> Any:
    """A page of ``context`` opened through the login link, the chat started."""
    page = await context.new_page()
    await page.goto(f"{stack.url}#token={token}")
    await expect(page.locator("#chat")).to_have_attribute("data-state", "start")
    await expect(page.locator("#map .robot")).to_have_count(len(stack.robots))
    return page


async def test_a_viewer_watches_the_map_transactions_and_chat_but_cannot_send_pick_or_stop(stack, chromium):
    page = await log_in(await chromium.new_context(), stack, await new_token(stack, "viewer"))
    await expect(page.locator("#role")).to_have_text("viewer")
    await expect(page.locator("#watch-only")).to_be_visible()
    await expect(page.locator("#watch-only")).to_contain_text("operator")
    for control in ("#message", "#send", "#estop"):
        await expect(page.locator(control)).to_be_disabled()
        await expect(page.locator(control)).to_have_attribute("title", "Watch only: " + WATCH_ONLY_TAIL)
    await expect(page.locator(".msg.bot").first).to_be_visible()  # the chat's greeting
    tx = await stack.plane.transactions.register({"label": "greet", "task_lists": TALK})
    await expect(page.locator(f'#transactions [data-transaction="{tx.id}"]')).to_contain_text("finished")
    refused = await page.evaluate(SEND_FROM_THE_PAGE)
    assert refused["status"] == 403 and "operator role" in refused["message"], refused


WATCH_ONLY_TAIL = "this token is a viewer; sending, picking and the emergency stop need an operator token"

#: The page's own REST call with its stored (viewer) token, as if the disabled control were forced.
SEND_FROM_THE_PAGE = """async () => {
  const token = sessionStorage.getItem("txrobot.token"), session = sessionStorage.getItem("txrobot.chat");
  const response = await fetch(`/chat/sessions/${session}/messages`, {method: "POST",
    headers: {"Authorization": `Bearer ${token}`, "Content-Type": "application/json"},
    body: JSON.stringify({text: "drive to the kitchen"})});
  return {status: response.status, message: (await response.json()).error.message};
}"""


async def test_an_operator_sends_and_picks_a_choice(stack, chromium):
    page = await log_in(await chromium.new_context(), stack, await new_token(stack, "operator"))
    await expect(page.locator("#role")).to_have_text("operator")
    await expect(page.locator("#watch-only")).to_be_hidden()
    await expect(page.locator("#estop")).to_be_enabled()
    await say(page, "drive to the kitchen")
    await page.locator("button.choice:enabled").first.click()
    await expect(page.locator(".msg.verdict")).to_contain_text("The twin accepted choice 1")


async def test_the_login_link_logs_in_and_the_token_leaves_the_address_bar_and_never_reaches_the_server(
    stack, chromium
):
    page = await (await chromium.new_context()).new_page()
    requested: list[str] = []
    page.on("request", lambda request: requested.append(request.url))
    await page.goto(f"{stack.url}#token={TOKEN}")
    await expect(page.locator("#chat")).to_have_attribute("data-state", "start")
    await expect(page.locator("#token-form")).to_be_hidden()
    assert page.url == stack.url
    assert "#token" not in await page.evaluate("location.href")
    assert await page.evaluate("sessionStorage.getItem('txrobot.token')") == TOKEN
    http_urls = [url for url in requested if url.startswith("http")]
    assert http_urls and not any(TOKEN in url for url in http_urls), http_urls
    await page.reload()  # kept like a typed token: the tab stays logged in
    await expect(page.locator("#chat")).to_have_attribute("data-state", "start")


async def test_a_login_link_with_a_wrong_token_asks_for_one(stack, chromium):
    page = await (await chromium.new_context()).new_page()
    await page.goto(f"{stack.url}#token=not-the-token")
    await expect(page.locator("#notice")).to_contain_text("token was refused")
    await expect(page.locator("#token-form")).to_be_visible()
    assert "#token" not in page.url
