"""``txrobot train data|run|study|plot``: training data, LoRA fine-tuning, the rank study (§5.2.2)."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path
from typing import Any

__all__ = ["TRAIN_COMMANDS", "add_train_commands", "run_train_command"]

#: The top-level commands this module handles.
TRAIN_COMMANDS = ("train",)
EXIT_USAGE = 2


def add_train_commands(commands: argparse._SubParsersAction) -> None:
    """Add ``train`` with its actions to the ``txrobot`` parser."""
    parser = commands.add_parser("train", help="training data, LoRA fine-tuning and the rank study")
    actions = parser.add_subparsers(dest="train_action", required=True)
    data = actions.add_parser("data", help="generate the training data from the phrase banks")
    data.add_argument("--count", type=int, default=700, help="samples (default 700, as in the thesis)")
    data.add_argument("--seed", type=int, default=2026, help="random seed (default 2026)")
    data.add_argument(
        "--edition", type=int, default=None,
        help="phrase bank edition (default: the latest; edition 1 made the committed file and epochs 1-4)",
    )  # fmt: skip
    data.add_argument(
        "--out", default=None, help="JSONL file (default: the packaged llm/training/data/train.jsonl)"
    )
    run = actions.add_parser("run", help="fine-tune one LoRA adapter")
    run.add_argument("--out", required=True, help="adapter folder to write")
    _add_training_options(run)
    study = actions.add_parser("study", help="N runs per rank, each evaluated; sample size, Levene, t-tests")
    study.add_argument("--out", required=True, help="study folder (study.json, adapters, figures); resumes")
    study.add_argument("--ranks", type=int, nargs="+", default=[8, 16, 32], help="ranks (default 8 16 32)")
    study.add_argument("--runs", type=int, required=True, help="fine-tuning runs per rank")
    study.add_argument("--reference-rank", type=int, default=16, help="rank that gives the sample size")
    study.add_argument("--difference", type=float, default=0.01, help="score difference to detect (0.01)")
    study.add_argument("--subcategory", action="append", default=[], help="evaluate only these (repeatable)")
    study.add_argument("--category", action="append", default=[], help="evaluate only these (repeatable)")
    study.add_argument("--limit", type=int, default=None, help="evaluate at most this many items per run")
    _add_training_options(study)
    plot = actions.add_parser("plot", help="loss figures of adapters' training_log.json")
    plot.add_argument("adapters", nargs="+", help="adapter folders")
    plot.add_argument("--out", required=True, help="folder for train_loss.png and eval_loss.png")


def _add_training_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", default=None, help="training data JSONL (default: the packaged file)")
    parser.add_argument(
        "--model", default=None, help="base model: a GGUF file or HF folder (default: embedded)"
    )
    parser.add_argument("--prompt", default="default", help="system prompt: default, markdown or compact")
    parser.add_argument("--rank", type=int, default=8, help="LoRA rank (default 8)")
    parser.add_argument("--alpha", type=int, default=16, help="LoRA alpha (default 16)")
    parser.add_argument(
        "--targets", nargs="+", default=["all"],
        help="modules that get LoRA (default all: every attention and MLP projection)",
    )  # fmt: skip
    parser.add_argument("--epochs", type=float, default=1.0, help="epochs (default 1)")
    parser.add_argument("--max-steps", type=int, default=None, help="stop after this many steps")
    parser.add_argument("--max-samples", type=int, default=None, help="use only this many training samples")
    parser.add_argument("--batch-size", type=int, default=4, help="examples per step (default 4)")
    parser.add_argument("--lr", type=float, default=1e-3, help="learning rate (default 1e-3)")
    parser.add_argument("--eval-fraction", type=float, default=0.05, help="held-out share (default 0.05)")
    parser.add_argument("--eval-points", type=int, default=5, help="evaluation-loss points (default 5)")
    parser.add_argument(
        "--refresh-prefix-every", type=int, default=10, help="steps between prompt-cache refreshes"
    )
    parser.add_argument("--no-prefix-reuse", action="store_true", help="train the full sequence (GPU)")
    parser.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    parser.add_argument(
        "--init-adapter", default=None, help="continue training this adapter folder instead of a new LoRA"
    )
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    parser.add_argument(
        "--device", choices=("auto", "cpu", "cuda"), default="auto",
        help="where to train (auto: a CUDA GPU when torch sees one, else the CPU)",
    )  # fmt: skip


def run_train_command(args: argparse.Namespace) -> int:
    """Carry out ``txrobot train ...``; errors are one line on stderr."""
    from txrobot.llm.exceptions import BackendError
    from txrobot.llm.training.exceptions import TrainingError

    action = {"data": _data, "run": _run, "study": _study, "plot": _plot}[args.train_action]
    try:
        return action(args)
    except (TrainingError, BackendError, ValueError, OSError) as exc:
        print(f"txrobot train: {exc}", file=sys.stderr)
        return EXIT_USAGE


def _data(args: argparse.Namespace) -> int:
    from txrobot.llm.training.dataset import (
        TRAIN_FILE,
        check_no_eval_prompts,
        generate_dataset,
        write_dataset,
    )
    from txrobot.llm.training.phrasebank import LATEST_EDITION

    edition = LATEST_EDITION if args.edition is None else args.edition
    samples = generate_dataset(args.count, args.seed, edition=edition)
    check_no_eval_prompts(samples)
    out = Path(args.out) if args.out else TRAIN_FILE
    command = f"txrobot train data --count {args.count} --seed {args.seed} --edition {edition}"
    write_dataset(samples, out, {"seed": args.seed, "edition": edition, "command": command})
    print(f"{len(samples)} samples -> {out}")
    return 0


def _config(args: argparse.Namespace, output: Path) -> Any:
    from txrobot.llm.training.config import TrainConfig

    options: dict[str, Any] = {}
    if args.data:
        options["data"] = Path(args.data)
    if args.model:
        from txrobot.llm.backends import model_location

        options.update(model_location(args.model))
    return TrainConfig(
        output=output, prompt=args.prompt, rank=args.rank, alpha=args.alpha, targets=_targets(args.targets),
        epochs=args.epochs,
        max_steps=args.max_steps, max_samples=args.max_samples, batch_size=args.batch_size,
        learning_rate=args.lr, eval_fraction=args.eval_fraction, eval_points=args.eval_points,
        refresh_prefix_every=args.refresh_prefix_every, prefix_reuse=not args.no_prefix_reuse,
        seed=args.seed, threads=args.threads, device=getattr(args, "device", "auto"),
        extra={"command": shlex.join(["txrobot", *sys.argv[1:]])},
        init_adapter=Path(args.init_adapter) if args.init_adapter else None,
        **options,
    )  # fmt: skip


def _targets(names: list[str]) -> tuple[str, ...]:
    """The LoRA target modules; 'all' means every projection of a Llama-style block."""
    from txrobot.llm.training.config import ALL_PROJECTIONS

    return ALL_PROJECTIONS if names == ["all"] else tuple(names)


def _run(args: argparse.Namespace) -> int:
    from txrobot.llm.training.plots import plot_losses
    from txrobot.llm.training.trainer import LOG_FILE, train

    result = train(_config(args, Path(args.out)))
    log = json.loads((result.output / LOG_FILE).read_text(encoding="utf-8"))
    plot_losses({f"r{args.rank}": [log]}, result.output)
    final = result.train_loss[-1][1] if result.train_loss else float("nan")
    print(f"{result.steps} steps in {result.seconds:.0f}s, last loss {final:.4f}, adapter -> {result.output}")
    return 0


def _study(args: argparse.Namespace) -> int:
    import asyncio

    from txrobot.llm.runner import RunConfig, make_backend, run_evaluation
    from txrobot.llm.training.study import StudySettings, analyse, mean_score, run_study, write_figures
    from txrobot.llm.training.trainer import train

    out = Path(args.out)
    settings = StudySettings(ranks=tuple(args.ranks), runs=args.runs, reference_rank=args.reference_rank,
                             difference=args.difference)  # fmt: skip

    def evaluate(adapter: Path) -> float:
        config = RunConfig(
            output=adapter / "eval.json",
            adapter=str(adapter),
            prompt=args.prompt,
            categories=tuple(args.category),
            subcategories=tuple(args.subcategory),
            limit=args.limit,
        )
        return mean_score(asyncio.run(run_evaluation(config, make_backend(config))).results)

    record = run_study(settings, _config(args, out), out, lambda c: train(c).to_json(), evaluate)
    analysis = analyse(record, settings)
    (out / "analysis.json").write_text(json.dumps(analysis, indent=1) + "\n", encoding="utf-8")
    write_figures(record, out, f"Scores of {args.runs} fine-tuning runs per rank")
    print(json.dumps(analysis, indent=1))
    return 0


def _plot(args: argparse.Namespace) -> int:
    from txrobot.llm.training.plots import plot_losses
    from txrobot.llm.training.trainer import LOG_FILE

    logs: dict[str, list[dict[str, Any]]] = {}
    for folder in args.adapters:
        log = json.loads((Path(folder) / LOG_FILE).read_text(encoding="utf-8"))
        logs.setdefault(f"r{log['config']['rank']}", []).append(log)
    for path in plot_losses(logs, Path(args.out)):
        print(path)
    return 0
