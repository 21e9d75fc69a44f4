"""``txrobot integrate``: the thesis' whole integration process (chapter 5) for one model, resumable.

::

    txrobot integrate --backend local --out runs/smollm [--model FILE] [--runs N] [--quick]
    txrobot integrate --backend openai --base-url http://127.0.0.1:8000/v1 --model NAME --out DIR

Exit status: 0 done; 1 the backend failed mid-step (what was done is saved;
rerun the same command to resume); 2 bad usage or input; 130 interrupted.
"""

from __future__ import annotations

import argparse
import asyncio
import shlex
import sys
from pathlib import Path

__all__ = ["INTEGRATE_COMMANDS", "add_integrate_command", "run_integrate_command"]

#: The top-level commands this module handles.
INTEGRATE_COMMANDS = ("integrate",)
_STEPS = ("baseline", "fewshot", "lora", "temperature", "self_correction")  # llm.runner.integrate.STEPS


def add_integrate_command(commands: argparse._SubParsersAction) -> None:
    """Add ``integrate`` to the ``txrobot`` parser."""
    parser = commands.add_parser(
        "integrate", help="run the whole integration process (thesis chapter 5) for one model"
    )
    parser.add_argument("--backend", choices=("local", "openai"), default="local", help="default local")
    parser.add_argument("--model", default=None, help="local: GGUF file or HF folder; openai: model name")
    parser.add_argument("--base-url", default=None, help="openai: server URL, e.g. http://127.0.0.1:8000/v1")
    parser.add_argument(
        "--engine", choices=("llamacpp", "transformers"), default=None, help="local: what runs the model"
    )
    parser.add_argument(
        "--runs", type=_positive, default=None,
        help="runs per LoRA rank and per temperature (default 7 per rank; the sample-size estimate)",
    )  # fmt: skip
    parser.add_argument(
        "--items", type=_positive, default=None,
        help="at most N items per evaluation, spread over the subcategories (default all 133)",
    )  # fmt: skip
    parser.add_argument(
        "--adapter", default=None,
        help="local: a LoRA adapter folder trained before; the lora step evaluates it (no rank study)",
    )  # fmt: skip
    parser.add_argument(
        "--sample-runs", type=_positive, default=None,
        help="runs of the temperature study's sample-size estimate (default 50, as the thesis)",
    )  # fmt: skip
    parser.add_argument("--quick", action="store_true", help="every step on three items, tiny studies (CI)")
    parser.add_argument("--skip", action="append", default=[], choices=_STEPS, help="leave out a step")
    parser.add_argument("--batch", type=_positive, default=8, help="prompts per backend call (default 8)")
    parser.add_argument("--max-tokens", type=_positive, default=192, help="tokens per answer (default 192)")
    parser.add_argument("--out", required=True, help="folder of every step and the report (resumes)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _self_correction() -> bool:
    """Whether the LLM service offers re-prompting with the reasons (its config has a retries option)."""
    from dataclasses import fields

    from txrobot.services.llm.config import LLMServiceConfig

    return bool({f.name for f in fields(LLMServiceConfig)} & {"retries", "self_correction"})


def run_integrate_command(args: argparse.Namespace) -> int:
    """Carry out ``txrobot integrate``; errors are one line on stderr, never a traceback."""
    from txrobot.llm.runner import GenerationFailed, RunnerError
    from txrobot.llm.runner.integrate import IntegrateSettings, run_integration

    if args.backend == "openai" and not (args.model and args.base_url):
        print("txrobot integrate: --backend openai needs --model and --base-url", file=sys.stderr)
        return 2
    try:
        settings = IntegrateSettings(
            out=Path(args.out), backend=args.backend, model=args.model, base_url=args.base_url,
            engine=args.engine, runs=args.runs, items=args.items, quick=args.quick,
            adapter=None if args.adapter is None else Path(args.adapter), sample_runs=args.sample_runs,
            skip=tuple(args.skip),
            batch=args.batch, max_tokens=args.max_tokens,
            extra={"command": shlex.join(["txrobot", *sys.argv[1:]])},
        )  # fmt: skip
        progress = not args.quiet and sys.stderr.isatty()
        asyncio.run(run_integration(settings, progress=progress, self_correction=_self_correction))
    except GenerationFailed as exc:
        print(f"txrobot integrate: {exc}", file=sys.stderr)
        return 1
    except (RunnerError, ValueError, OSError) as exc:
        print(f"txrobot integrate: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("txrobot integrate: interrupted; finished work is saved, rerun to resume", file=sys.stderr)
        return 130
    return 0
