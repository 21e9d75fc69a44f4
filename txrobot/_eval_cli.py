"""``txrobot eval``: run a backend over the evaluation set, render a report, compare two runs.

::

    txrobot eval run --backend local --prompt default --out results.json
    txrobot eval report results.json [more.json ...] [--html] --out DIR
    txrobot eval compare A.json B.json

Exit status: 0 done; 1 the backend failed mid-run (what was done is saved;
rerun the same command to resume); 2 bad usage or input (an unknown
category, a missing or malformed result file, a file of another run); 130
interrupted (what was done is saved).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import sys
from pathlib import Path

__all__ = ["add_eval_command", "run_eval_command"]

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
_GUIDES = ("xgrammar", "llguidance", "outlines_core", "none")


def add_eval_command(commands: argparse._SubParsersAction) -> None:
    """Add ``eval`` with its actions ``run``, ``report`` and ``compare`` to the ``txrobot`` parser."""
    parser = commands.add_parser("eval", help="evaluate an LLM on the evaluation set (run, report, compare)")
    actions = parser.add_subparsers(dest="eval_action", required=True)
    _add_run(actions)
    report = actions.add_parser("report", help="render a markdown or HTML report with bar charts")
    report.add_argument("results", nargs="+", help="result files (one run per file)")
    report.add_argument("--out", required=True, help="folder for the report and its PNG charts")
    report.add_argument("--html", action="store_true", help="write report.html instead of report.md")
    report.add_argument("--title", default="Evaluation results", help="the report's heading")
    compare = actions.add_parser("compare", help="the difference per category between two runs")
    compare.add_argument("a", help="result file A (the before)")
    compare.add_argument("b", help="result file B (the after)")


def _add_run(actions: argparse._SubParsersAction) -> None:
    run = actions.add_parser("run", help="run a backend over the set (resumes an existing --out)")
    run.add_argument("--backend", choices=("local", "openai"), default="local", help="default local")
    run.add_argument(
        "--engine",
        choices=("llamacpp", "transformers"),
        default=None,
        help="local: what runs the model (default llamacpp where installed; TXROBOT_LLM_ENGINE overrides)",
    )
    run.add_argument("--model", default=None, help="local: GGUF file or HF folder; openai: model name")
    run.add_argument("--base-url", default=None, help="openai: server URL, e.g. http://127.0.0.1:8000/v1")
    run.add_argument(
        "--adapter",
        default=None,
        help="local: LoRA adapter folder, or none for the untuned model "
        "(default: the committed adapter of the embedded model, TXROBOT_ADAPTER overrides)",
    )
    run.add_argument(
        "--guide",
        choices=_GUIDES,
        default="xgrammar",
        help="guided generation library, or none (default xgrammar)",
    )
    run.add_argument("--prompt", choices=("default", "markdown"), default="default", help="system prompt")
    run.add_argument("--category", action="append", default=[], help="only this category (repeatable)")
    run.add_argument("--subcategory", action="append", default=[], help="only this subcategory (repeatable)")
    run.add_argument("--id", dest="ids", action="append", default=[], help="only this item id (repeatable)")
    run.add_argument("--limit", type=_positive, default=None, help="at most N items")
    run.add_argument("--max-tokens", type=_positive, default=192, help="tokens per answer (default 192)")
    run.add_argument("--batch", type=_positive, default=8, help="prompts per backend call (default 8)")
    run.add_argument(
        "--set", dest="evalset", default=None,
        help="a JSONL evaluation set in the packaged format (default: the packaged 133 items)",
    )  # fmt: skip
    run.add_argument("--out", required=True, help="the JSON result file (resumed if it exists)")
    run.add_argument("--quiet", action="store_true", help="no progress bar")


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def run_eval_command(args: argparse.Namespace) -> int:
    """Carry out ``txrobot eval ...``; errors are one line on stderr, never a traceback."""
    from txrobot.llm.runner import GenerationFailed, RunnerError

    action = {"run": _run, "report": _report, "compare": _compare}[args.eval_action]
    try:
        return action(args)
    except GenerationFailed as exc:
        print(f"txrobot eval: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except (RunnerError, ValueError, OSError) as exc:
        print(f"txrobot eval: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("txrobot eval: interrupted; finished batches are saved, rerun to resume", file=sys.stderr)
        return EXIT_INTERRUPTED


def _run(args: argparse.Namespace) -> int:
    from txrobot.llm.backends import default_engine
    from txrobot.llm.runner import RunConfig, make_backend, select_items, summarize

    config = RunConfig(
        output=Path(args.out),
        backend=args.backend,
        engine=args.engine or default_engine(),
        model=args.model,
        base_url=args.base_url,
        adapter=_adapter(args),
        guided=args.guide != "none",
        guide="xgrammar" if args.guide == "none" else args.guide,
        prompt=args.prompt,
        categories=tuple(args.category),
        subcategories=tuple(args.subcategory),
        ids=tuple(args.ids),
        limit=args.limit,
        max_tokens=args.max_tokens,
        batch=args.batch,
        evalset=Path(args.evalset) if args.evalset else None,
    )
    select_items(config)  # bad filters fail here, before a model loads
    backend = make_backend(config)
    progress = not args.quiet and sys.stderr.isatty()
    result_file = asyncio.run(_run_and_close(config, backend, progress))
    overall = summarize(result_file.results).overall
    print(
        f"{result_file.label}: {overall.count} item(s), parsable {overall.parsability:.1f} %, "
        f"mean score {overall.mean_score:.3f} -> {result_file.path}"
    )
    return EXIT_OK


def _adapter(args: argparse.Namespace) -> str | None:
    """``--adapter DIR``; ``none``: the untuned model; unset: the embedded default (embedded model only)."""
    from txrobot.llm.backends import default_adapter

    if args.adapter is not None:
        return None if args.adapter.strip().lower() in ("", "none") else args.adapter
    if args.backend != "local" or args.model:
        return None
    chosen = default_adapter()
    if chosen is None:
        return None
    # Relative to the working directory where possible, so result files resume on other checkouts.
    with contextlib.suppress(ValueError):
        return str(chosen.resolve().relative_to(Path.cwd().resolve()))
    return str(chosen)


async def _run_and_close(config, backend, progress: bool):
    from txrobot.llm.runner import run_evaluation

    try:
        return await run_evaluation(config, backend, progress=progress)
    finally:
        await backend.aclose()


def _report(args: argparse.Namespace) -> int:
    from txrobot.llm.runner import load_results, write_report

    runs = [load_results(path) for path in args.results]
    path = write_report(runs, Path(args.out), html=args.html, title=args.title)
    print(path)
    return EXIT_OK


def _compare(args: argparse.Namespace) -> int:
    from txrobot.llm.runner import compare_results, format_comparison, load_results

    print(format_comparison(compare_results(load_results(args.a), load_results(args.b))))
    return EXIT_OK
