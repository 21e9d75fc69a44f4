"""LoRA fine-tuning with peft (thesis §5.2.2): one epoch, loss on the answer tokens only.

The system prompt (~2,400 tokens) is shared by every example and dwarfs the
request and answer (~100 tokens). With ``prefix_reuse`` its key/value cache
is computed without gradient under the current adapter and refreshed every
``refresh_prefix_every`` steps, so a step costs the request and answer
alone; the gradient then skips the adapter's effect on the prompt's own
keys and values (an approximation; ``prefix_reuse=False`` trains the full
sequence, which a GPU affords). The adapter is saved as safetensors with
``training_log.json`` (losses) beside it.
"""

from __future__ import annotations

import copy
import json
import math
import random
import resource
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from ..backends._decoding import _cache_kwarg
from ..backends._loading import load_model
from ..backends.local_config import LocalModelConfig
from .batches import make_batch
from .config import TrainConfig
from .dataset import read_dataset
from .encoding import Encoded, encode_samples
from .exceptions import TrainingError

__all__ = ["LOG_FILE", "TrainResult", "train"]

#: The losses and settings written beside the adapter.
LOG_FILE = "training_log.json"


@dataclass
class TrainResult:
    """What a run did."""

    output: Path
    """The adapter folder."""
    steps: int = 0
    """Optimiser steps run."""
    train_loss: list[tuple[int, float]] = field(default_factory=list)
    """(step, loss) per step."""
    eval_loss: list[tuple[float, float]] = field(default_factory=list)
    """(fraction of training done, held-out loss)."""
    seconds: float = 0.0
    """Wall time of the training loop (loading excluded)."""
    peak_rss_mb: float = 0.0
    """Peak resident memory of the process."""
    train_examples: int = 0
    """Training examples used."""
    device: str = "cpu"
    """Where it trained (``cpu`` or ``cuda``)."""

    def to_json(self) -> dict[str, Any]:
        """The result as JSON data."""
        return {
            "device": self.device,
            "steps": self.steps,
            "train_loss": self.train_loss,
            "eval_loss": self.eval_loss,
            "seconds": round(self.seconds, 2),
            "peak_rss_mb": round(self.peak_rss_mb, 1),
            "train_examples": self.train_examples,
        }


def train(config: TrainConfig) -> TrainResult:
    """Fine-tune a LoRA adapter as ``config`` says and save it to ``config.output``."""
    train_set, eval_set = _split(config)
    device = training_device(config.device)
    model, tokenizer = _peft_model(config)
    model = model.to(device)
    train_ids = encode_samples(tokenizer, train_set, prompt=config.prompt, system=config.system)
    eval_ids = encode_samples(tokenizer, eval_set, prompt=config.prompt, system=config.system)
    result = TrainResult(Path(config.output), train_examples=len(train_ids), device=device.type)
    _loop(model, config, train_ids, eval_ids, result)
    _save(model, config, result)
    return result


def training_device(choice: str) -> torch.device:
    """The device ``TrainConfig.device`` names: ``auto`` takes a CUDA GPU when torch sees one."""
    available = torch.cuda.is_available()
    if choice == "cuda" and not available:
        raise TrainingError("device cuda: torch sees no CUDA GPU (use auto or cpu)", device=choice)
    return torch.device("cuda" if choice != "cpu" and available else "cpu")


def _device_of(model: Any) -> torch.device:
    return next(model.parameters()).device


def _split(config: TrainConfig) -> tuple[list[Any], list[Any]]:
    samples = read_dataset(Path(config.data))
    random.Random(config.seed).shuffle(samples)
    held = max(1, round(len(samples) * config.eval_fraction))
    if len(samples) <= held:
        raise TrainingError(
            f"{config.data} has too few samples ({len(samples)}) to hold out {held}", count=len(samples)
        )
    train_set = samples[held:]
    return (train_set[: config.max_samples] if config.max_samples else train_set), samples[:held]


def base_model_config(config: TrainConfig) -> LocalModelConfig:
    """The untuned model to train on: never the embedded default adapter (it would be trained twice)."""
    return LocalModelConfig(
        model_dir=Path(config.model_dir), gguf_file=config.gguf_file, guide=None, threads=config.threads,
        adapter=None,
    )  # fmt: skip


def _peft_model(config: TrainConfig) -> tuple[Any, Any]:
    from peft import LoraConfig, get_peft_model

    model, tokenizer = load_model(base_model_config(config))
    torch.manual_seed(config.seed)
    if config.init_adapter is not None:
        return _continued(model, Path(config.init_adapter)), tokenizer
    lora = LoraConfig(
        r=config.rank,
        lora_alpha=config.alpha,
        lora_dropout=config.dropout,
        target_modules=list(config.targets),
        task_type="CAUSAL_LM",
    )
    try:
        return get_peft_model(model, lora), tokenizer
    except ValueError as exc:
        raise TrainingError(
            f"cannot add LoRA to {list(config.targets)}: {exc}", targets=config.targets
        ) from exc


def _continued(model: Any, adapter: Path) -> Any:
    from peft import PeftModel

    return PeftModel.from_pretrained(model, str(adapter), is_trainable=True)


def _loop(
    model: Any, config: TrainConfig, train_ids: list[Encoded], eval_ids: list[Encoded], result: TrainResult
) -> None:
    per_epoch = math.ceil(len(train_ids) / config.batch_size)
    total = math.ceil(per_epoch * config.epochs)
    total = min(total, config.max_steps) if config.max_steps else total
    optimizer = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=config.learning_rate)
    scheduler = _schedule(optimizer, total)
    order = _order(len(train_ids), total * config.batch_size, config.seed)
    checkpoints = {round(i * total / (config.eval_points - 1)) for i in range(config.eval_points)}
    prefix, started = None, time.perf_counter()
    for step in range(total + 1):
        if step in checkpoints:
            result.eval_loss.append((round(step / total, 4), _eval_loss(model, config, eval_ids)))
        if step == total:
            break
        if config.prefix_reuse and step % config.refresh_prefix_every == 0:
            prefix = _prefix_cache(model, train_ids[0].prefix)
        rows = [train_ids[i] for i in order[step * config.batch_size : (step + 1) * config.batch_size]]
        loss = _loss(model, rows, prefix, train=True)
        loss.backward()
        optimizer.step(), scheduler.step(), optimizer.zero_grad()
        result.train_loss.append((step + 1, round(loss.item(), 5)))
        if config.log_every and (step + 1) % config.log_every == 0:
            print(
                f"step {step + 1}/{total} loss {loss.item():.4f} {time.perf_counter() - started:.0f}s",
                file=sys.stderr,
                flush=True,
            )
    result.steps, result.seconds = total, time.perf_counter() - started
    result.peak_rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _schedule(optimizer: Any, total: int) -> Any:
    warmup = max(1, round(total * 0.05))

    def factor(step: int) -> float:
        return (step + 1) / warmup if step < warmup else max(0.0, (total - step) / max(1, total - warmup))

    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)


def _order(count: int, needed: int, seed: int) -> list[int]:
    """Shuffled indices, reshuffled each epoch, at least ``needed`` long."""
    rng, order = random.Random(seed + 1), []
    while len(order) < needed:
        epoch = list(range(count))
        rng.shuffle(epoch)
        order.extend(epoch)
    return order


def _prefix_cache(model: Any, prefix: Sequence[int]) -> Any:
    """The system prompt's cache under the current adapter (no gradient, dropout off)."""
    from transformers import DynamicCache

    if not prefix:
        return None
    was_training = model.training
    model.eval()
    cache = DynamicCache()
    with torch.no_grad():
        model(
            input_ids=torch.tensor([list(prefix)], device=_device_of(model)),
            use_cache=True,
            **{_cache_kwarg(model.get_base_model()): cache},
        )
    model.train(was_training)
    return cache


def _loss(model: Any, rows: Sequence[Encoded], prefix: Any, *, train: bool) -> torch.Tensor:
    prefix_len = len(rows[0].prefix) if prefix is not None else 0
    batch = make_batch(rows, prefix_len=prefix_len)
    options: dict[str, Any] = {}
    if prefix is not None:
        cache = copy.deepcopy(prefix)  # the forward appends to it
        if len(rows) > 1:
            cache.batch_repeat_interleave(len(rows))
        options[_cache_kwarg(model.get_base_model())] = cache
    model.train(train)
    device = _device_of(model)
    output = model(
        input_ids=batch.input_ids.to(device),
        attention_mask=batch.attention_mask.to(device),
        position_ids=batch.position_ids.to(device),
        labels=batch.labels.to(device),
        use_cache=prefix is not None,
        **options,
    )
    return output.loss


def _eval_loss(model: Any, config: TrainConfig, eval_ids: list[Encoded]) -> float:
    prefix = _prefix_cache(model, eval_ids[0].prefix) if config.prefix_reuse else None
    losses, weights = [], []
    with torch.no_grad():
        for start in range(0, len(eval_ids), config.batch_size):
            rows = eval_ids[start : start + config.batch_size]
            losses.append(float(_loss(model, rows, prefix, train=False)))
            weights.append(sum(len(r.answer) for r in rows))
    model.train()
    return round(sum(loss * w for loss, w in zip(losses, weights, strict=True)) / sum(weights), 5)


def _save(model: Any, config: TrainConfig, result: TrainResult) -> None:
    output = Path(config.output)
    output.mkdir(parents=True, exist_ok=True)
    model.save_pretrained(str(output), safe_serialization=True)
    _name_base_portably(output / "adapter_config.json", config)
    log = {"config": config.to_json(), **result.to_json()}
    (output / LOG_FILE).write_text(json.dumps(log, indent=1) + "\n", encoding="utf-8")


def _name_base_portably(path: Path, config: TrainConfig) -> None:
    # peft records the absolute folder the base came from, which only exists on the training machine
    adapter_config = json.loads(path.read_text(encoding="utf-8"))
    adapter_config["base_model_name_or_path"] = config.gguf_file or Path(config.model_dir).name
    path.write_text(json.dumps(adapter_config, indent=2, sort_keys=True) + "\n", encoding="utf-8")
