"""``txrobot eval``: run a backend over the evaluation set, render a report, compare two runs.

::

    txrobot eval run --backend local --prompt default --out results.json [--retries 1]
    txrobot eval report results.json [more.json ...] [--html] --out DIR
    txrobot eval compare A.json B.json
    txrobot eval fewshot --out DIR [--quick | --items N]      # thesis §5.2.3, resumable
    txrobot eval temperature --out DIR [--quick | --runs N]   # thesis §5.2.4, resumable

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
    """Add ``eval`` and its actions (run, report, compare, fewshot, temperature) to the ``txrobot`` parser."""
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
    compare.add_argument(
        "--answers", action="store_true", help="also list the answers that differ, item by item"
    )
    _add_fewshot(actions)
    _add_temperature(actions)


def _add_run(actions: argparse._SubParsersAction) -> None:
    run = actions.add_parser("run", help="run a backend over the set (resumes an existing --out)")
    _add_model_options(run)
    run.add_argument("--category", action="append", default=[], help="only this category (repeatable)")
    run.add_argument("--subcategory", action="append", default=[], help="only this subcategory (repeatable)")
    run.add_argument("--id", dest="ids", action="append", default=[], help="only this item id (repeatable)")
    run.add_argument("--limit", type=_positive, default=None, help="at most N items")
    run.add_argument(
        "--set", dest="evalset", default=None,
        help="a JSONL evaluation set in the packaged format (default: the packaged 133 items)",
    )  # fmt: skip
    run.add_argument(
        "--fewshot", default=None,
        help="few-shot examples: a named set, a best-set.json of eval fewshot, or pool ids (aom-0,tsl-1)",
    )  # fmt: skip
    run.add_argument(
        "--retries", type=int, choices=range(4), default=0, metavar="{0..3}",
        help="self-correction: ask again with the reason when an answer cannot run (default 0)",
    )  # fmt: skip
    run.add_argument("--out", required=True, help="the JSON result file (resumed if it exists)")


def _add_fewshot(actions: argparse._SubParsersAction) -> None:
    search = actions.add_parser(
        "fewshot", help="the few-shot search (thesis 5.2.3): 16 single shots, 24 sets, recency bias"
    )
    _add_model_options(search)
    _add_study_items(search)
    search.add_argument("--out", required=True, help="folder for runs/, search.json, best-set.json, report")


def _add_temperature(actions: argparse._SubParsersAction) -> None:
    study = actions.add_parser(
        "temperature", help="the temperature study (thesis 5.2.4): sample size, 0.4/0.7/1.0, tests"
    )
    _add_model_options(study)
    _add_study_items(study)
    study.add_argument(
        "--fewshot", default=None, help="few-shot examples (as for eval run), e.g. DIR/best-set.json"
    )
    study.add_argument(
        "--runs", type=_positive, default=None, help="runs per temperature (default: estimate)"
    )
    study.add_argument(
        "--sample-runs", type=_positive, default=None, help="runs at 1.0 for the sample size (default 50)"
    )
    study.add_argument("--responses", type=_positive, default=3, help="answers per request (default 3)")
    study.add_argument("--out", required=True, help="folder for temperature.json and the report (resumes)")


def _add_study_items(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--items", type=_positive, default=None, help="at most N items per evaluation")
    parser.add_argument(
        "--quick", action="store_true", help="three items and tiny studies: shows the pipeline runs"
    )


def _add_model_options(run: argparse.ArgumentParser) -> None:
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
    run.add_argument(
        "--prompt",
        default="auto",
        help="system prompt: default, markdown, compact, or auto (the default: the prompt the adapter "
        "was trained with, else default)",
    )
    run.add_argument("--max-tokens", type=_positive, default=192, help="tokens per answer (default 192)")
    run.add_argument("--batch", type=_positive, default=8, help="prompts per backend call (default 8)")
    run.add_argument("--quiet", action="store_true", help="no progress bar")


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def run_eval_command(args: argparse.Namespace) -> int:
    """Carry out ``txrobot eval ...``; errors are one line on stderr, never a traceback."""
    from txrobot.llm.runner import GenerationFailed, RunnerError

    actions = {"run": _run, "report": _report, "compare": _compare, "fewshot": _fewshot,
               "temperature": _temperature}  # fmt: skip
    action = actions[args.eval_action]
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
    from txrobot.llm.runner import make_backend, select_items, summarize

    config = _config(
        args,
        Path(args.out),
        categories=tuple(args.category),
        subcategories=tuple(args.subcategory),
        ids=tuple(args.ids),
        limit=args.limit,
        evalset=Path(args.evalset) if args.evalset else None,
        retries=args.retries,
    )
    select_items(config)  # bad filters fail here, before a model loads
    backend = make_backend(config)
    result_file = asyncio.run(_run_and_close(config, backend, _progress(args)))
    overall = summarize(result_file.results).overall
    retried = sum(1 for result in result_file.results if result.attempts > 1)
    asked = f", {retried} asked again" if config.retries else ""
    print(
        f"{result_file.label}: {overall.count} item(s), parsable {overall.parsability:.1f} %, "
        f"mean score {overall.mean_score:.3f}{asked} -> {result_file.path}"
    )
    return EXIT_OK


def _config(args: argparse.Namespace, output: Path, **fields):
    """The run configuration the model options of ``args`` name (``fields`` add the selection)."""
    from txrobot.llm.backends import default_engine
    from txrobot.llm.fewshot import resolve_fewshot
    from txrobot.llm.runner import RunConfig

    adapter = _adapter(args)
    return RunConfig(
        output=output,
        backend=args.backend,
        engine=args.engine or default_engine(),
        model=args.model,
        base_url=args.base_url,
        adapter=adapter,
        guided=args.guide != "none",
        guide="xgrammar" if args.guide == "none" else args.guide,
        prompt=_prompt(args.prompt, adapter),
        max_tokens=args.max_tokens,
        batch=args.batch,
        fewshot=resolve_fewshot(getattr(args, "fewshot", None)),
        **fields,
    )


def _study_items(args: argparse.Namespace) -> dict:
    from txrobot.llm.runner.integrate import quick_ids

    if args.quick and args.items is None:
        return {"ids": quick_ids()}
    return {"limit": args.items}


def _progress(args: argparse.Namespace) -> bool:
    return not args.quiet and sys.stderr.isatty()


def _fewshot(args: argparse.Namespace) -> int:
    from txrobot.llm.fewshot import run_fewshot_search, write_fewshot_report
    from txrobot.llm.runner import make_backend

    out = Path(args.out)
    config = _config(args, out / "unused.json", **_study_items(args))
    backend = make_backend(config)
    record = asyncio.run(
        _closing(backend, run_fewshot_search(config, out, backend, progress=_progress(args)))
    )
    markdown, _ = write_fewshot_report(record, out)
    best = record["best"]
    print(
        f"few-shot: without examples {record['zero_shot']['score']:.3f}, best set {','.join(best['ids'])} "
        f"{best['score']:.3f} ({'use it' if record['helps'] else 'no gain'}: "
        f"--fewshot {out / 'best-set.json'}) -> {markdown}"
    )
    return EXIT_OK


def _temperature(args: argparse.Namespace) -> int:
    from txrobot.llm.runner import make_backend
    from txrobot.llm.runner.temperature import TemperatureSettings, run_temperature_study
    from txrobot.llm.runner.temperature_report import write_temperature_report

    out = Path(args.out)
    config = _config(args, out / "unused.json", **_study_items(args))
    sample_runs = args.sample_runs or (2 if args.quick else 50)
    runs = args.runs or (2 if args.quick else None)
    settings = TemperatureSettings(responses=args.responses, sample_runs=sample_runs, runs=runs)
    backend = make_backend(config)
    study = run_temperature_study(config, settings, out, backend, progress=_progress(args))
    record = asyncio.run(_closing(backend, study))
    markdown, _ = write_temperature_report(record, out)
    analysis = record["analysis"]
    best = analysis["best_temperature"]
    print(
        f"temperature: sample size {record['sample_size']['runs']} run(s), greedy {analysis['greedy']:.3f}, "
        f"best for the chat {best} (greedy + {args.responses - 1} sampled: "
        f"{analysis['chat_best']['groups'][best]['mean']:.3f}) -> {markdown}"
    )
    return EXIT_OK


async def _closing(backend, coroutine):
    try:
        return await coroutine
    finally:
        await backend.aclose()


def _prompt(name: str, adapter: str | None) -> str:
    """``--prompt``; ``auto``: the prompt ``adapter`` was trained with (``default`` without one)."""
    from txrobot.llm.backends import adapter_prompt

    return adapter_prompt(Path(adapter) if adapter else None) if name == "auto" else name


def _adapter(args: argparse.Namespace) -> str | None:
    """``--adapter DIR``; ``none``: the untuned model; unset: the committed adapter of the model
    (the embedded one's, or a named model's own; a model by path or another backend: none)."""
    from txrobot.llm.backends import DEFAULT_MODEL_NAME, NAMED_MODELS, committed_adapter

    if args.adapter is not None:
        return None if args.adapter.strip().lower() in ("", "none") else args.adapter
    if args.backend != "local":
        return None
    # by name, as txrobot up gives it; a path: the model of an experiment, untuned
    named = NAMED_MODELS.get(args.model.strip() if args.model else DEFAULT_MODEL_NAME)
    chosen = committed_adapter(named.gguf_file) if named is not None else None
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
    from txrobot.llm.runner import (
        compare_answers,
        compare_results,
        format_answer_check,
        format_comparison,
        load_results,
    )

    a, b = load_results(args.a), load_results(args.b)
    print(format_comparison(compare_results(a, b)))
    if args.answers:
        print()
        print(format_answer_check(compare_answers(a, b)))
    return EXIT_OK
