"""One ``txrobot`` subprocess whose output lines are read, and stamped, in the background.

Shared by the multi-process tests (``tests/test_serve_processes.py``) and the benchmarks that run
those processes (``benchmarks/bench_failover_processes.py``, ``bench_gateway_scaleout.py``): no
pytest here, so a script can import it too.
"""

from __future__ import annotations

import contextlib
import math
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["START_S", "Process", "until"]

ROOT = Path(__file__).resolve().parents[1]
#: Seconds any one process gets to start, print its line, or stop (2 shared cores, cold imports).
START_S = 60.0


class Process:
    """``python -m txrobot.cli ARGS`` in the repository root, stdout and stderr read line by line.

    :attr:`lines` holds the lines :meth:`expect` has read so far and :attr:`stamps` the wall-clock
    moment (``time.time()``) each of them arrived, so a caller can time what a process printed.
    """

    def __init__(self, name: str, args: list[str], env: dict[str, str], *, own_session: bool = False) -> None:
        """``own_session``: start it in a session of its own, as a separate service would be (with
        Linux's autogroup a busy CPU is shared among sessions: a benchmark's processes want this)."""
        self.name = name
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "txrobot.cli", *args],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=own_session,
        )
        self.lines: list[str] = []
        self.stamps: list[float] = []
        self._queue: queue.Queue[tuple[float, str] | None] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._queue.put((time.time(), line.rstrip("\n")))
        self._queue.put(None)

    def expect(self, pattern: str, timeout: float = START_S) -> re.Match[str]:
        """The first new output line matching ``pattern`` (fails with the output so far)."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                item = self._queue.get(timeout=left)
            except queue.Empty:
                break
            if item is None:
                self._queue.put(None)
                break
            stamp, line = item
            self.lines.append(line)
            self.stamps.append(stamp)
            if found := re.search(pattern, line):
                return found
        raise AssertionError(f"{self.name}: no line matching {pattern!r}; output: {self.lines[-40:]!r}")

    def drain(self, wait: float = 0.2) -> list[tuple[float, str]]:
        """The (stamp, line) pairs that arrive within ``wait`` seconds (kept in :attr:`lines` too)."""
        start = len(self.lines)
        with contextlib.suppress(AssertionError):
            self.expect(r"(?!)", wait)  # matches nothing: reads until ``wait`` ran out
        return list(zip(self.stamps[start:], self.lines[start:], strict=True))

    def terminate(self, timeout: float = START_S) -> int:
        """SIGTERM, and the exit status."""
        self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(timeout=timeout)

    def cpu_seconds(self) -> float:
        """User and system CPU seconds the process has used so far (Linux ``/proc``; NaN elsewhere)."""
        try:
            fields = Path(f"/proc/{self.proc.pid}/stat").read_text().rpartition(")")[2].split()
        except OSError:
            return math.nan
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def kill(self) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.proc.kill()
            self.proc.wait(timeout=10)


def until(check: Callable[[], Any], timeout: float, what: str) -> Any:
    """``check()``'s first true result, polled every 50 ms; fails after ``timeout`` s saying ``what``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if result := check():
            return result
        time.sleep(0.05)
    raise AssertionError(f"not within {timeout} s: {what}")
