"""``txrobot integrate --quick --backend openai`` against llama-cpp-python's real server (the embedded GGUF).

The server (tests/_llama_server.py) answers one request at a time on one thread, ~14 s an answer
on a busy 2-core machine (load ~8); ``--quick`` evaluates three items per run (~200 answers, over
40 minutes there), so the test asks for one item (``--items 1``, ~66 answers) of at most
``MAX_TOKENS``: 15 minutes at that load.
"""

from __future__ import annotations

import json

import pytest
from _llama_server import MODEL, serve_llama  # noqa: F401

from txrobot import cli
from txrobot.llm.runner.integrate import STATE_FILE, STEPS

#: ~66 answers of at most MAX_TOKENS, one at a time on one thread (907 s at load ~8 on 2 cores).
pytestmark = pytest.mark.timeout(1800)

#: Tokens per answer: the first item's answer is ~40; the untuned model often runs on to the limit.
MAX_TOKENS = "96"


def test_integrate_quick_runs_every_step_against_the_real_server(llama_server, tmp_path, capsys):
    command = [
        "integrate", "--quick", "--quiet", "--backend", "openai", "--base-url", llama_server,
        "--model", MODEL, "--items", "1", "--max-tokens", MAX_TOKENS, "--out", str(tmp_path),
    ]  # fmt: skip
    assert cli.main(command) == 0, capsys.readouterr().err
    state = json.loads((tmp_path / STATE_FILE).read_text(encoding="utf-8"))
    statuses = {step: state["steps"][step]["status"] for step in STEPS}
    assert statuses == {step: "skipped" if step == "lora" else "done" for step in STEPS}
    assert "needs a local model" in state["steps"]["lora"]["message"]
    baseline = state["steps"]["baseline"]["summary"]["runs"]
    assert sorted(baseline) == sorted(
        f"{p}-{g}" for p in ("default", "markdown") for g in ("guided", "unguided")
    )
    assert all(run["items"] == 1 for run in baseline.values())
    assert state["steps"]["self_correction"]["summary"]["with"]["items"] == 1
    assert state["steps"]["fewshot"]["summary"]["best"]  # a set was chosen, whether or not it helps
    report = (tmp_path / "report.md").read_text(encoding="utf-8")
    for heading in (
        "## Steps",
        "## Baseline",
        "## Few-shot examples",
        "## Temperature",
        "## Self-correction",
    ):
        assert heading in report, heading
    assert (tmp_path / "report.html").read_text(encoding="utf-8").count("<figure>") >= 5
    assert "integrate: report -> " in capsys.readouterr().out
