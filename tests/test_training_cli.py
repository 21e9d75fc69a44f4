"""``txrobot train``: the data action and bad input (the training itself: test_training_lora.py)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from txrobot.cli import main
from txrobot.llm.training.dataset import read_dataset
from txrobot.llm.training.phrasebank import LATEST_EDITION


def test_train_data_writes_samples_and_their_seed(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    out = tmp_path / "train.jsonl"
    assert main(["train", "data", "--count", "12", "--seed", "4", "--out", str(out)]) == 0
    assert len(read_dataset(out)) == 12
    meta = json.loads((tmp_path / "train.meta.json").read_text())
    assert meta == {
        "seed": 4, "edition": LATEST_EDITION, "count": 12,
        "command": f"txrobot train data --count 12 --seed 4 --edition {LATEST_EDITION}",
    }  # fmt: skip
    assert "12 samples" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, message",
    [
        pytest.param(["train", "data", "--count", "0"], "count must be at least 1", id="zero-count"),
        pytest.param(["train", "data", "--edition", "9"], "unknown phrase bank edition", id="bad-edition"),
        pytest.param(
            ["train", "run", "--out", "x", "--rank", "0"], "rank must be at least 1", id="zero-rank"
        ),
        pytest.param(
            ["train", "run", "--out", "x", "--data", "/nonexistent.jsonl"], "cannot read", id="no-data"
        ),
        pytest.param(["train", "plot", "/nonexistent", "--out", "x"], "No such file", id="no-adapter"),
    ],
)
def test_bad_train_input_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv, message
):
    before = set(tmp_path.iterdir())
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("txrobot train: ") and message in err and err.count("\n") == 1
    assert set(tmp_path.iterdir()) == before
