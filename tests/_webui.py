"""Browser-test support: the stack in process (gateway, LLM service, FakeLoomos) and the system Chromium.

Playwright drives Debian's ``chromium`` (installed by scripts/setup.sh), never a downloaded browser.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import shutil
import tempfile
from collections.abc import AsyncIterator, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from txrobot.llm.backends import Backend
from txrobot.services.gateway import Gateway, GatewayConfig
from txrobot.services.llm import LLMService
from txrobot.shared.robot import InProcessLink
from txrobot.system import ControlPlane
from txrobot.twin import FakeLoomo

from conftest import TOKEN, fast_config

playwright_api = pytest.importorskip(
    "playwright.async_api", reason="playwright is not installed (pip install -e '.[dev]')"
)

#: Where the page tests save their screenshots: a temporary folder, so a test run leaves the
#: checkout as it was; ``TXROBOT_SCREENSHOTS=docs/screenshots`` refreshes docs/webui.md's.
SCREENSHOTS = Path(
    os.environ.get("TXROBOT_SCREENSHOTS") or Path(tempfile.gettempdir()) / "txrobot-screenshots"
)

#: Where each robot starts: living room and bedroom (as in thesis figure 3.6, one Loomo per room).
START = {"loomo-1": (250.0, 150.0), "loomo-2": (250.0, 750.0)}


def chromium_path() -> str:
    """The system Chromium, or skip (scripts/setup.sh installs it with apt)."""
    for name in ("chromium", "chromium-browser"):
        found = shutil.which(name)
        if found:
            return found
    pytest.skip("no system Chromium: scripts/setup.sh installs Debian's chromium (needs apt as root or sudo)")


class KeywordBackend(Backend):
    """A scripted language model: the answer of the first keyword found in the user's request."""

    def __init__(self, answers: Iterable[tuple[str, str]], default: str) -> None:
        self.answers = list(answers)
        self.default = default

    async def complete(self, messages, *, temperature=0.0, max_tokens=512, schema=None) -> str:
        request = next(m for m in messages if m.role == "user").content.lower()  # not a correction turn
        return next((answer for word, answer in self.answers if word in request), self.default)


@dataclass
class Stack:
    """What a browser test talks to."""

    plane: ControlPlane
    gateway: Gateway
    llm: LLMService
    robots: dict[str, FakeLoomo]

    @property
    def url(self) -> str:
        return self.gateway.url + "/"


@contextlib.asynccontextmanager
async def running_stack(backend: Backend, tmp_path: Path, time_scale: float = 0.1) -> AsyncIterator[Stack]:
    """Control plane with two FakeLoomos, the LLM service on ``backend`` with the twin, and the gateway."""
    async with ControlPlane(config=fast_config()) as plane:
        robots, links = {}, []
        for robot_id, (x, y) in START.items():
            robot = FakeLoomo(
                robot_id, x_cm=x, y_cm=y, time_scale=time_scale, locations=lambda: plane.world.locations
            )
            links.append(await plane.add_robot(robot))
            robots[robot_id] = robot
        streaming = asyncio.create_task(_stream_poses(links))
        llm = plane.add_llm(backend)
        config = GatewayConfig(port=0, robot_port=0, token=TOKEN, state_dir=tmp_path)
        try:
            async with Gateway(plane, config) as gateway:
                yield Stack(plane, gateway, llm, robots)
        finally:
            streaming.cancel()
            await llm.stop()


async def _stream_poses(links: list[InProcessLink], interval: float = 0.1) -> None:
    """Publish each robot's pose while it drives, as SimLoomo nodes do (FakeLoomo: per task only)."""
    while True:
        for link in links:
            await link.publish_pose()
        await asyncio.sleep(interval)


@contextlib.asynccontextmanager
async def browser() -> AsyncIterator[Any]:
    """A headless system Chromium."""
    executable = chromium_path()
    async with playwright_api.async_playwright() as driver:
        instance = await driver.chromium.launch(executable_path=executable, args=["--no-sandbox"])
        try:
            yield instance
        finally:
            await instance.close()


async def open_chat(context: Any, stack: Stack, token: str = TOKEN) -> Any:
    """A page of ``context`` on the chat, the token entered, ready for an instruction."""
    page = await context.new_page()
    await page.goto(stack.url)
    await page.get_by_label("Token", exact=True).fill(token)
    await page.get_by_role("button", name="Connect").click()
    if token == TOKEN:
        await expect(page.locator("#chat")).to_have_attribute("data-state", "start")
        await expect(page.locator("#map .robot")).to_have_count(len(stack.robots))
    return page


async def say(page: Any, text: str) -> None:
    """Type ``text`` into the chat and press Enter."""
    box = page.get_by_label("Message", exact=True)
    await expect(box).to_be_enabled()
    await box.fill(text)
    await box.press("Enter")


async def screenshot(page: Any, name: str) -> None:
    """Save ``<name>.png`` in :data:`SCREENSHOTS` (docs/screenshots/ for docs/webui.md when asked)."""
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    await page.screenshot(path=str(SCREENSHOTS / f"{name}.png"))


expect = playwright_api.expect
