"""Running a command's coroutine until it ends or SIGINT / SIGTERM cancels it."""

from __future__ import annotations

import asyncio
import contextlib
import signal
import sys
from collections.abc import Coroutine
from typing import Any

__all__ = ["until_signal"]


async def until_signal(work: Coroutine[Any, Any, int], *, interrupted: int, message: str = "") -> int:
    """``work``'s exit status, or ``interrupted`` (after printing ``message`` on stderr) on a signal."""
    task = asyncio.ensure_future(work)
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, task.cancel)
    try:
        return await task
    except asyncio.CancelledError:
        if message:
            print(message, file=sys.stderr)
        return interrupted
