"""LoRA fine-tuning of the embedded model on a tiny subset (a short system prompt keeps it fast)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from txrobot.llm.backends._loading import load_model
from txrobot.llm.backends.local_config import EMBEDDED_GGUF, EMBEDDED_MODEL_DIR, LocalModelConfig
from txrobot.llm.training.config import TrainConfig
from txrobot.llm.training.dataset import generate_dataset, write_dataset
from txrobot.llm.training.encoding import encode_samples
from txrobot.llm.training.trainer import (
    LOG_FILE,
    _loss,
    _peft_model,
    _prefix_cache,
    base_model_config,
    train,
)

pytestmark = pytest.mark.skipif(
    not (EMBEDDED_MODEL_DIR / EMBEDDED_GGUF).is_file(), reason="the embedded model is not fetched"
)

SHORT_SYSTEM = (
    "You are the robot Loomo. Answer only with a JSON list of Direct and EventBased instruction lists."
)


def _data(tmp_path: Path, count: int) -> Path:
    path = tmp_path / "train.jsonl"
    write_dataset(generate_dataset(count, 3, edition=2), path, {"seed": 3})  # short labels: a quick test
    return path


@pytest.mark.timeout(600)
def test_prefix_reuse_gives_the_full_sequence_loss(tmp_path: Path):
    config = TrainConfig(output=tmp_path / "unused", system=SHORT_SYSTEM, threads=2)
    model, tokenizer = _peft_model(config)
    rows = encode_samples(tokenizer, generate_dataset(3, 5, edition=2), system=SHORT_SYSTEM)
    with torch.no_grad():
        reused = _loss(model, rows, _prefix_cache(model, rows[0].prefix), train=False)
        full = _loss(model, rows, None, train=False)
    assert float(reused) == pytest.approx(float(full), rel=1e-4)


@pytest.mark.timeout(600)
def test_a_few_steps_lower_the_loss_and_the_adapter_changes_the_output(tmp_path: Path):
    config = TrainConfig(
        output=tmp_path / "adapter", data=_data(tmp_path, 14), system=SHORT_SYSTEM, max_steps=5, batch_size=2,
        learning_rate=3e-3, eval_fraction=0.15, eval_points=2, refresh_prefix_every=2, log_every=0, threads=2,
    )  # fmt: skip
    result = train(config)
    assert result.eval_loss[-1][1] < result.eval_loss[0][1]
    losses = [loss for _, loss in result.train_loss]
    assert sum(losses[-2:]) < sum(losses[:2])
    assert (config.output / "adapter_model.safetensors").is_file()
    saved = json.loads((config.output / "adapter_config.json").read_text())
    assert saved["base_model_name_or_path"] == EMBEDDED_GGUF  # not this machine's absolute path
    assert result.steps == 5 and json.loads((config.output / LOG_FILE).read_text())["steps"] == 5
    expected = "cuda" if torch.cuda.is_available() else "cpu"  # the default device is auto
    assert json.loads((config.output / LOG_FILE).read_text())["device"] == expected

    base, tokenizer = load_model(LocalModelConfig(guide=None, threads=2, adapter=None))
    tuned, _ = load_model(LocalModelConfig(guide=None, threads=2, adapter=config.output))
    ids = tokenizer("Loomo, drive to the kitchen.", return_tensors="pt").input_ids
    with torch.no_grad():
        assert not torch.allclose(base(ids).logits, tuned(ids).logits, atol=1e-3)

    # --init-adapter: a further run starts where this one ended, not from a fresh LoRA
    more = replace(config, output=tmp_path / "more", init_adapter=config.output, max_steps=1, eval_points=2)
    assert train(more).eval_loss[0][1] == pytest.approx(result.eval_loss[-1][1], rel=1e-3)


def test_training_starts_from_the_untuned_model_not_the_embedded_adapter(tmp_path: Path, monkeypatch):
    # regression: the trainer loaded LocalModelConfig's default, i.e. the committed adapter merged in,
    # so a new run fine-tuned the fine-tuned model (its first loss was already the old run's last)
    monkeypatch.delenv("TXROBOT_ADAPTER", raising=False)
    assert base_model_config(TrainConfig(output=tmp_path)).adapter is None


def test_bad_settings_are_refused(tmp_path: Path):
    with pytest.raises(ValueError, match="rank must be at least 1"):
        TrainConfig(output=tmp_path, rank=0)
    with pytest.raises(ValueError, match="eval_fraction must be within"):
        TrainConfig(output=tmp_path, eval_fraction=1.0)
    with pytest.raises(ValueError, match="init_adapter must be a LoRA adapter folder"):
        TrainConfig(output=tmp_path, init_adapter=tmp_path / "missing")


@pytest.mark.parametrize(
    ("choice", "gpu", "expected"),
    [
        pytest.param("auto", False, "cpu", id="auto-without-gpu"),
        pytest.param("auto", True, "cuda", id="auto-with-gpu"),
        pytest.param("cpu", True, "cpu", id="cpu-even-with-gpu"),
        pytest.param("cuda", True, "cuda", id="cuda"),
    ],
)
def test_the_training_device_follows_the_choice_and_the_gpu(monkeypatch, choice, gpu, expected):
    from txrobot.llm.training.trainer import training_device

    monkeypatch.setattr(torch.cuda, "is_available", lambda: gpu)
    assert training_device(choice).type == expected


def test_cuda_without_a_gpu_is_refused(monkeypatch, tmp_path: Path):
    from txrobot.llm.training.exceptions import TrainingError
    from txrobot.llm.training.trainer import training_device

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(TrainingError, match="torch sees no CUDA GPU"):
        training_device("cuda")
    with pytest.raises(ValueError, match="device must be one of auto, cpu, cuda"):
        TrainConfig(output=tmp_path, device="tpu")
