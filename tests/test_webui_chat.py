"""The browser chat page end to end: headless system Chromium, the real gateway, a scripted language model."""

from __future__ import annotations

import asyncio
import re

import pytest
from _llm_fakes import BEDROOM, GARAGE, KITCHEN
from _webui import KeywordBackend, browser, expect, open_chat, running_stack, say, screenshot

from conftest import TOKEN, eventually

pytestmark = pytest.mark.timeout(60)

#: "kitchen" gets one distinct choice (like thesis figure 4.4), "garage" none valid, anything else two.
BACKEND = [("kitchen", KITCHEN), ("garage", GARAGE), ("bedroom", BEDROOM)]
SOMEWHERE = [KITCHEN, BEDROOM]


def backend() -> KeywordBackend:
    return KeywordBackend(BACKEND, default=KITCHEN)


class Alternating(KeywordBackend):
    """Kitchen, then bedroom, then kitchen...: two distinct choices per request."""

    def __init__(self) -> None:
        super().__init__([], default=KITCHEN)
        self.calls = 0

    async def complete(self, messages, **kwargs) -> str:
        self.calls += 1
        return SOMEWHERE[self.calls % 2 - 1]


@pytest.fixture
async def stack(tmp_path):
    async with running_stack(backend(), tmp_path) as running:
        yield running


@pytest.fixture
async def chromium():
    async with browser() as instance:
        yield instance


async def test_drive_to_the_kitchen_shows_choices_the_verdict_and_a_loomo_moving_on_the_map(stack, chromium):
    context = await chromium.new_context(viewport={"width": 1280, "height": 860})
    page = await open_chat(context, stack)
    await screenshot(page, "start")
    await say(page, "drive to the kitchen")
    choices = page.locator("button.choice:enabled")
    await expect(page.locator("#chat")).to_have_attribute("data-state", "choosing")
    assert 1 <= await choices.count() <= 3
    await expect(choices.first).to_contain_text("1. Loomo reaches the kitchen")
    await page.locator("details.json summary").first.click()
    await expect(page.locator("details.json pre").first).to_contain_text('"NamedLocation": "kitchen"')
    await screenshot(page, "choices")
    await choices.first.click()
    verdict = page.locator(".msg.verdict")
    await expect(verdict).to_contain_text("The twin accepted choice 1")
    await expect(verdict.locator(".progress")).to_have_attribute("data-state", "finished", timeout=15_000)
    loomo = page.locator('#map .robot[data-robot="loomo-1"]')  # the closer one (thesis §4.2.1)
    await expect(loomo).to_have_attribute("data-x", "750")
    await expect(loomo).to_have_attribute("data-y", "250")
    trail = page.locator('#map .trail[data-robot="loomo-1"]')
    await expect(trail).to_have_attribute("points", re.compile(r"^250,850 .* 750,750$"))
    await expect(page.locator("#transactions")).to_contain_text("finished")
    await expect(page.locator("#chat")).to_have_attribute("data-state", "start")
    await screenshot(page, "executed")


async def test_q_goes_back_and_a_wrong_input_stays_choosing(tmp_path, chromium):
    async with running_stack(Alternating(), tmp_path) as stack:
        page = await open_chat(await chromium.new_context(), stack)
        await say(page, "go somewhere")
        await expect(page.locator("button.choice:enabled")).to_have_count(2)
        for wrong in ("7", "hello"):
            await say(page, wrong)
            await expect(page.locator(".msg.error").last).to_contain_text(f'"{wrong}" is not a choice')
            await expect(page.locator("#chat")).to_have_attribute("data-state", "choosing")
        await expect(page.locator("button.choice:enabled")).to_have_count(2)
        await screenshot(page, "wrong-input")
        await say(page, "q")
        await expect(page.locator(".msg.bot").last).to_contain_text("Back to the start")
        await expect(page.locator("#chat")).to_have_attribute("data-state", "start")
        await expect(page.locator("button.choice:enabled")).to_have_count(0)
        await say(page, "go somewhere")
        await say(page, "2")  # typing the number picks like a click
        await expect(page.locator(".msg.verdict")).to_contain_text("accepted choice 2")
        assert [tx.label for tx in await stack.plane.transactions.list()] == ["request-2"]


async def test_no_valid_choice_says_so_and_returns_to_the_start(stack, chromium):
    page = await open_chat(await chromium.new_context(), stack)
    await say(page, "drive to the garage")
    await expect(page.locator(".msg.error")).to_contain_text("No valid choice was generated")
    await expect(page.locator("#chat")).to_have_attribute("data-state", "start")
    await screenshot(page, "no-choices")


async def test_two_users_chat_at_once_without_their_states_crossing(stack, chromium):
    alice = await open_chat(await chromium.new_context(), stack)
    bob = await open_chat(await chromium.new_context(), stack)
    await say(alice, "drive to the bedroom")
    await expect(alice.locator("#chat")).to_have_attribute("data-state", "choosing")
    await expect(bob.locator("#chat")).to_have_attribute("data-state", "start")
    await say(bob, "drive to the kitchen")
    await expect(bob.locator("#chat")).to_have_attribute("data-state", "choosing")
    await say(alice, "q")
    await expect(alice.locator("#chat")).to_have_attribute("data-state", "start")
    await expect(bob.locator("#chat")).to_have_attribute("data-state", "choosing")
    await bob.locator("button.choice:enabled").first.click()
    await expect(bob.locator(".msg.verdict")).to_contain_text("accepted choice 1")
    await expect(alice.locator(".msg.user")).to_have_text(["drive to the bedroom", "q"])
    await expect(bob.locator(".msg.user")).to_have_text(["drive to the kitchen", "1"])
    await expect(alice.locator(".msg.verdict")).to_have_count(0)
    for page in (alice, bob):  # everyone sees the same robots
        await expect(page.locator('#map .robot[data-robot="loomo-1"]')).to_have_attribute("data-x", "750")


async def test_the_emergency_stop_halts_a_moving_robot(tmp_path, chromium):
    async with running_stack(backend(), tmp_path, time_scale=1.0) as stack:
        page = await open_chat(await chromium.new_context(), stack)
        await say(page, "drive to the kitchen")
        await page.locator("button.choice:enabled").first.click()
        loomo = page.locator('#map .robot[data-robot="loomo-1"]')
        await expect(loomo).not_to_have_attribute("data-x", "250", timeout=10_000)  # it moves
        await page.get_by_role("button", name="Emergency stop").click()
        await expect(page.locator("#notice")).to_contain_text("Emergency stop sent")
        await expect(page.locator(".msg.verdict .progress")).to_have_attribute("data-state", "aborted")
        robot = stack.robots["loomo-1"]
        await eventually(lambda: robot.stopped > 0)
        halted = robot.x_cm
        await asyncio.sleep(1.0)
        assert robot.x_cm == halted < 750
        await screenshot(page, "emergency-stop")


async def test_a_wrong_token_is_refused_and_the_page_asks_again(stack, chromium):
    page = await open_chat(await chromium.new_context(), stack, token="wrong")
    await expect(page.locator("#notice")).to_contain_text("token was refused")
    await expect(page.get_by_label("Token", exact=True)).to_be_visible()
    await page.get_by_label("Token", exact=True).fill(TOKEN)
    await page.get_by_label("Token", exact=True).press("Enter")
    await expect(page.locator("#chat")).to_have_attribute("data-state", "start")


async def test_on_a_phone_the_page_fits_and_the_stop_button_stays_in_view(stack, chromium):
    context = await chromium.new_context(viewport={"width": 390, "height": 844}, device_scale_factor=2)
    page = await open_chat(context, stack)
    await say(page, "drive to the kitchen")
    await expect(page.locator("button.choice:enabled")).to_have_count(1)
    assert await page.evaluate("document.documentElement.scrollWidth") <= 390
    await page.locator("#map").scroll_into_view_if_needed()
    await expect(page.get_by_role("button", name="Emergency stop")).to_be_in_viewport()
    await page.evaluate("window.scrollTo(0, 0)")
    await screenshot(page, "phone")


async def test_a_dropped_connection_says_reconnecting_and_replays_what_the_page_missed(stack, chromium):
    page = await open_chat(await chromium.new_context(), stack)
    await expect(page.locator("#connection")).to_have_text("online")
    await stack.gateway.stop()
    await expect(page.locator("#connection")).to_have_text("reconnecting…")
    await expect(page.locator("#notice")).to_contain_text("reconnecting")
    talk = {"task_lists": [{"tasks": [{"kind": "Wait", "parameters": {"seconds": 60}}]}], "priority": 1}
    missed = await stack.plane.transactions.register(talk)  # announced while the page is away
    stack.gateway.config.port = stack.gateway.port
    await stack.gateway.start()
    await expect(page.locator("#connection")).to_have_text("online", timeout=10_000)
    await expect(page.locator(f'#transactions [data-transaction="{missed.id}"]')).to_be_visible()
    resumed = re.compile(r"Resumed: [1-9]\d* missed events? replayed")
    await expect(page.locator("#notice")).to_contain_text(resumed)
    await stack.plane.transactions.abort(missed.id)


class HeldBack(KeywordBackend):
    """Kitchen greedily at once; the sampled answers (bedroom) wait for ``gate``."""

    def __init__(self) -> None:
        super().__init__([], default=KITCHEN)
        self.gate = asyncio.Event()

    async def complete(self, messages, *, temperature=0.0, **kwargs) -> str:
        if temperature > 0:
            await self.gate.wait()
            return BEDROOM
        return KITCHEN


async def test_the_greedy_choice_shows_first_and_the_sampled_one_joins_it(tmp_path, chromium):
    backend = HeldBack()
    async with running_stack(backend, tmp_path) as stack:
        page = await open_chat(await chromium.new_context(), stack)
        await say(page, "drive somewhere")
        choices = page.locator("button.choice:enabled")
        await expect(page.locator("#chat")).to_have_attribute("data-state", "choosing")
        await expect(choices).to_have_count(1)
        await expect(page.locator("li.choices .text").last).to_contain_text("More are on the way")
        backend.gate.set()  # the sampled answers arrive: the same list grows
        await expect(choices).to_have_count(2)
        await expect(choices.nth(1)).to_contain_text("2. Loomo reaches the bedroom")
        await expect(page.locator("li.choices .text").last).not_to_contain_text("More are on the way")
        await choices.nth(1).click()
        await expect(page.locator("li.verdict").last).to_contain_text("choice 2")


class GemmaKeywordBackend(KeywordBackend):
    """A scripted backend that says it runs Gemma's file, as the llama.cpp backend's config does."""

    def __init__(self) -> None:
        from types import SimpleNamespace

        from txrobot.llm.backends import NAMED_MODELS

        super().__init__(BACKEND, default=KITCHEN)
        self.config = SimpleNamespace(gguf_file=NAMED_MODELS["gemma3-270m"].gguf_file)


async def test_a_model_with_terms_shows_them_under_the_chat_and_one_without_does_not(
    tmp_path, stack, chromium
):
    # the Gemma Terms of Use §3.1: the users served are told that Gemma is subject to them
    page = await open_chat(await chromium.new_context(), stack)
    await expect(page.locator("#chat")).to_have_attribute("data-state", "start")
    await expect(page.locator("#model-terms")).to_be_hidden()
    (tmp_path / "gemma").mkdir()
    async with running_stack(GemmaKeywordBackend(), tmp_path / "gemma") as gemma:
        page = await open_chat(await chromium.new_context(), gemma)
        terms = page.locator("#model-terms")
        await expect(terms).to_be_visible()
        await expect(terms).to_contain_text("Gemma is provided under and subject to the Gemma Terms of Use")
        await expect(terms).to_contain_text("ai.google.dev/gemma/prohibited_use_policy")
        await say(page, "drive to the kitchen")
        await expect(page.locator("button.choice:enabled").first).to_contain_text("Loomo reaches the kitchen")
