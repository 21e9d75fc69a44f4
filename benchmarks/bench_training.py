"""Fine-tuning the embedded model on this CPU: time per step and per epoch, peak memory; adapter decode speed.

* fine-tuning: ``--steps`` LoRA steps on the committed training data with the
  default system prompt (its cache reused, refreshed every 4 steps as by
  default), the time per step and the projected time of one epoch
  (693 training samples / batch); peak resident memory of the process;
* decoding: greedy tokens/s of the same short request with the adapter kept
  as a separate peft module (unmerged) and merged into the weights.

    .venv/bin/python benchmarks/bench_training.py [--steps 4] [--batch 4] [--tokens 48] [--adapter DIR]
"""

from __future__ import annotations

import argparse
import math
import statistics
import tempfile
import time
from pathlib import Path

import torch
from _stats import machine_line, print_table

from txrobot.llm.backends._loading import load_model
from txrobot.llm.backends.local_config import LocalModelConfig
from txrobot.llm.training.config import TrainConfig
from txrobot.llm.training.dataset import read_dataset
from txrobot.llm.training.trainer import train


def bench_training(steps: int, batch: int) -> tuple[list[list[object]], Path]:
    out = Path(tempfile.mkdtemp(prefix="bench-train-"))
    config = TrainConfig(
        output=out, max_steps=steps, batch_size=batch, eval_points=2, eval_fraction=0.01, log_every=0
    )
    result = train(config)
    per_step = result.seconds / steps  # includes the two held-out evaluations (7 samples each)
    epoch_steps = math.ceil(result.train_examples / batch)
    rows = [[f"LoRA r8, batch {batch}", steps, f"{per_step:.1f}", f"{epoch_steps * per_step / 60:.0f}",
             f"{result.peak_rss_mb:.0f}"]]  # fmt: skip
    return rows, out


def tokens_per_second(model: object, tokenizer: object, tokens: int) -> float:
    ids = tokenizer("Loomo, please drive to the kitchen and say hello.", return_tensors="pt").input_ids
    rates = []
    with torch.no_grad():
        # a full-length warm-up: a short one left the first model measured paying the lazy setup
        for _ in range(4):
            started = time.perf_counter()
            model.generate(ids, max_new_tokens=tokens, min_new_tokens=tokens, do_sample=False)
            rates.append(tokens / (time.perf_counter() - started))
    return statistics.median(rates[1:])


def bench_decoding(adapter: Path, tokens: int) -> list[list[object]]:
    from peft import PeftModel

    base, tokenizer = load_model(LocalModelConfig(guide=None, adapter=None))
    plain = tokens_per_second(base, tokenizer, tokens)
    unmerged = PeftModel.from_pretrained(base, str(adapter)).eval()
    slow = tokens_per_second(unmerged, tokenizer, tokens)
    merged = unmerged.merge_and_unload().eval()
    fast = tokens_per_second(merged, tokenizer, tokens)
    return [
        ["base model", f"{plain:.1f}"],
        ["adapter unmerged", f"{slow:.1f}"],
        ["adapter merged", f"{fast:.1f}"],
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=4)
    parser.add_argument("--batch", type=int, default=4)
    parser.add_argument("--tokens", type=int, default=48)
    parser.add_argument("--adapter", type=Path, default=None, help="use this adapter, skip training")
    args = parser.parse_args()
    print(f"bench_training: {machine_line()}")
    print(f"training data: {len(read_dataset())} samples, default system prompt")
    adapter = args.adapter
    if adapter is None:
        rows, adapter = bench_training(args.steps, args.batch)
        print_table(["run", "steps", "s/step", "min/epoch", "peak RSS MB"], rows)
    print_table(["decoding", "tokens/s"], bench_decoding(adapter, args.tokens))


if __name__ == "__main__":
    main()
