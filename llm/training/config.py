"""The settings of one LoRA fine-tuning run."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from ..backends.local_config import EMBEDDED_GGUF, EMBEDDED_MODEL_DIR
from ..prompts import PROMPTS
from .dataset import TRAIN_FILE

__all__ = ["ALL_PROJECTIONS", "TrainConfig"]


#: Every linear projection of a Llama-style block (SmolLM2's included).
ALL_PROJECTIONS = ("q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj")


#: Where ``TrainConfig.device`` may place the training.
DEVICES = ("auto", "cpu", "cuda")


@dataclass(frozen=True)
class TrainConfig:
    """One fine-tuning run: which model and data, the LoRA shape and the optimiser."""

    output: Path
    """The adapter folder to write (adapter_model.safetensors, adapter_config.json, training_log.json)."""
    data: Path = TRAIN_FILE
    """The training data (JSONL of prompt / label / human)."""
    model_dir: Path = EMBEDDED_MODEL_DIR
    """The base model's folder (GGUF file or Hugging Face model)."""
    gguf_file: str | None = EMBEDDED_GGUF
    """The GGUF file in ``model_dir``; None loads ``model_dir`` as a Hugging Face folder."""
    prompt: str = "default"
    """The system prompt every example carries (the one inference uses)."""
    system: str | None = None
    """A system prompt text replacing ``prompt`` (tests train on a short one)."""
    rank: int = 8
    """LoRA rank r (the thesis found 8 best)."""
    alpha: int = 16
    """LoRA alpha; the update is scaled by alpha / r."""
    dropout: float = 0.05
    """Dropout on the LoRA input."""
    targets: tuple[str, ...] = ALL_PROJECTIONS
    """The linear layers that get adapters. Every projection: on the 135 M model, q/v alone (peft's
    default) reached a held-out loss of 0.28 where all seven reached 0.09 (docs/training.md)."""
    epochs: float = 1.0
    """Passes over the training split (one, as in the thesis)."""
    max_steps: int | None = None
    """Stop after this many optimiser steps (bounded CPU runs); None: the epochs decide."""
    max_samples: int | None = None
    """Use only this many training samples (after the shuffle); None: all."""
    batch_size: int = 4
    """Examples per optimiser step."""
    learning_rate: float = 1e-3
    """AdamW learning rate, decayed linearly to 0 after a 5% warm-up."""
    eval_fraction: float = 0.05
    """Share of the data held out for the evaluation loss."""
    eval_points: int = 5
    """How many times the evaluation loss is measured across training (start and end included)."""
    prefix_reuse: bool = True
    """Compute the shared system prompt once (no gradient through it) instead of in every example."""
    refresh_prefix_every: int = 10
    """With ``prefix_reuse``: recompute the system prompt's cache under the current adapter every n steps."""
    seed: int = 0
    """Seed of the shuffle, the LoRA initialisation and dropout."""
    init_adapter: Path | None = None
    """Continue training this adapter folder (its own rank and targets win over ``rank`` and
    ``targets``), e.g. a further epoch with another seed's order; None: a fresh LoRA."""
    threads: int | None = None
    """torch CPU threads; None keeps torch's default."""
    device: str = "auto"
    """Where to train: ``auto`` (a CUDA GPU when torch sees one, else the CPU), ``cpu`` or ``cuda``
    (refused when torch sees no GPU)."""
    log_every: int = 1
    """Print the training loss every n steps (0: quiet)."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Free-form notes recorded in the log (e.g. the command line)."""

    def __post_init__(self) -> None:
        checks = [
            (self.prompt in PROMPTS, "prompt", f"one of {', '.join(PROMPTS)}"),
            (self.rank >= 1, "rank", "at least 1"),
            (self.alpha >= 1, "alpha", "at least 1"),
            (0.0 <= self.dropout < 1.0, "dropout", "within [0, 1)"),
            (bool(self.targets), "targets", "at least one module name"),
            (self.epochs > 0, "epochs", "positive"),
            (self.max_steps is None or self.max_steps >= 1, "max_steps", "at least 1"),
            (self.max_samples is None or self.max_samples >= 1, "max_samples", "at least 1"),
            (self.batch_size >= 1, "batch_size", "at least 1"),
            (self.learning_rate > 0, "learning_rate", "positive"),
            (0.0 < self.eval_fraction < 1.0, "eval_fraction", "within (0, 1)"),
            (self.eval_points >= 2, "eval_points", "at least 2"),
            (self.refresh_prefix_every >= 1, "refresh_prefix_every", "at least 1"),
            (self.device in DEVICES, "device", f"one of {', '.join(DEVICES)}"),
            (
                self.init_adapter is None or (Path(self.init_adapter) / "adapter_config.json").is_file(),
                "init_adapter",
                "a LoRA adapter folder (with adapter_config.json)",
            ),
        ]
        for ok, name, expected in checks:
            if not ok:
                raise ValueError(f"{name} must be {expected}, got {getattr(self, name)!r}")

    def to_json(self) -> dict[str, Any]:
        """Every field as JSON data."""
        data = asdict(self)
        return {
            k: (str(v) if isinstance(v, Path) else list(v) if isinstance(v, tuple) else v)
            for k, v in data.items()
        }
