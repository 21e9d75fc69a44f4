"""Run a backend over the (selected) evaluation set, saving every batch's results as they arrive.

Items already in the output file are skipped, so an interrupted run resumes
where it stopped; a file written under another configuration is refused
before anything is generated or written.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from tqdm import tqdm

from txrobot.shared.locations import DEFAULT_LOCATIONS

from ..backends import Backend, GenerationRequest
from ..backends.base import Message
from ..choices import ChoiceSettings, chat_for
from ..correction import FailedAnswer, corrected_chat
from ..evalset import EvalItem
from ..exceptions import InvalidResponse
from ..parsing import Environment, check_response, parse_response
from .config import LEGACY_IDENTITY, RunConfig
from .exceptions import ConfigMismatch, GenerationFailed
from .factory import schema_digest, schema_for
from .results import ResultFile, load_results
from .scoring import evaluate_answer
from .selection import evalset_digest, select_items

__all__ = ["open_result_file", "run_evaluation"]


async def run_evaluation(
    config: RunConfig,
    backend: Backend,
    *,
    progress: bool = False,
    items: Sequence[EvalItem] | None = None,
) -> ResultFile:
    """Evaluate the items ``config`` selects that ``config.output`` does not hold yet; returns the file.

    ``items`` replaces the packaged set (tests). Raises :class:`ConfigMismatch`
    for a file of another configuration and :class:`GenerationFailed` when the
    backend fails (the batches before it stay saved).
    """
    selected = select_items(config, items)
    result_file = open_result_file(config, planned=len(selected))
    result_file.available = len(select_items(replace(config, limit=None), items))
    done = result_file.done_ids
    todo = [item for item in selected if item.id not in done]
    bar = tqdm(
        total=len(selected),
        initial=len(selected) - len(todo),
        desc=config.label,
        unit="prompt",
        file=sys.stderr,
        disable=not progress,
    )
    try:
        for start in range(0, len(todo), config.batch):
            await _run_batch(config, backend, todo[start : start + config.batch], result_file)
            bar.update(min(config.batch, len(todo) - start))
    finally:
        bar.close()
    result_file.complete = {item.id for item in selected} <= result_file.done_ids
    result_file.save()
    return result_file


def open_result_file(config: RunConfig, *, planned: int) -> ResultFile:
    """The existing result file at ``config.output`` (same configuration only) or a new, unsaved one."""
    path = Path(config.output)
    digest, schema = evalset_digest(config.evalset), schema_digest(schema_for(config))
    if not path.exists():
        return ResultFile(path, config.to_json(), config.label, digest, schema, planned=planned)
    existing = load_results(path)
    _check_same_run(existing, config, digest, schema)
    existing.config, existing.label, existing.planned = config.to_json(), config.label, planned
    existing.schema_sha256 = schema
    return existing


async def _run_batch(config: RunConfig, backend: Backend, batch: list[EvalItem], out: ResultFile) -> None:
    environment = Environment.of(DEFAULT_LOCATIONS)
    from ..fewshot.pool import examples_for  # lazy: the few-shot search imports the runner

    examples = examples_for(config.fewshot)
    settings = ChoiceSettings(n=1, prompt=config.prompt, max_tokens=config.max_tokens, examples=examples)
    chats = [chat_for(item.prompt, environment, settings) for item in batch]
    started = time.perf_counter()
    answers = await _generate(config, backend, chats, batch, out)
    share = (time.perf_counter() - started) / len(batch)
    extra, attempts = await _correct(config, backend, batch, chats, answers, out)
    out.results.extend(
        replace(evaluate_answer(item, answer, share + more), attempts=tries)
        for item, answer, more, tries in zip(batch, answers, extra, attempts, strict=True)
    )
    out.generation_seconds += share * len(batch) + sum(extra)
    out.save()


async def _correct(
    config: RunConfig,
    backend: Backend,
    batch: Sequence[EvalItem],
    chats: Sequence[tuple[Message, ...]],
    answers: list[str],
    out: ResultFile,
) -> tuple[list[float], list[int]]:
    """Self-correction: ask again, with the reason, for answers that cannot run (``answers`` in place).

    Returns each item's correction seconds and its number of attempts.
    """
    environment = Environment.of(DEFAULT_LOCATIONS)
    extra, attempts = [0.0] * len(batch), [1] * len(batch)
    turns: list[list[list[FailedAnswer]]] = [[] for _ in batch]
    for _ in range(config.retries):
        failing = [(i, why) for i, answer in enumerate(answers) if (why := _failure(answer, environment))]
        if not failing:
            break
        for i, why in failing:
            turns[i].append([FailedAnswer(answers[i], why)])
        again = [corrected_chat(chats[i], batch[i].prompt, turns[i]) for i, _ in failing]
        started = time.perf_counter()
        corrected = await _generate(config, backend, again, [batch[i] for i, _ in failing], out)
        share = (time.perf_counter() - started) / len(failing)
        for (i, _), answer in zip(failing, corrected, strict=True):
            answers[i], extra[i], attempts[i] = answer, extra[i] + share, attempts[i] + 1
    return extra, attempts


def _failure(answer: str, environment: Environment) -> str | None:
    """Why ``answer`` cannot run (the parser's or an environment check's reason), or None."""
    try:
        check_response(parse_response(answer), environment)
    except InvalidResponse as exc:
        return exc.message
    return None


async def _generate(
    config: RunConfig,
    backend: Backend,
    chats: Sequence[tuple[Message, ...]],
    batch: Sequence[EvalItem],
    out: ResultFile,
) -> list[str]:
    """One greedy answer per chat, or :class:`GenerationFailed` saying what is saved."""
    requests = [GenerationRequest(chat, 0.0) for chat in chats]
    try:
        answers = await backend.complete_many(
            requests, max_tokens=config.max_tokens, schema=schema_for(config)
        )
    except Exception as exc:
        # everything before this batch is already on disk; say so, so the user knows to rerun
        raise GenerationFailed(
            f"the backend failed on items {batch[0].id}..{batch[-1].id}: {exc}; "
            f"{len(out.results)} result(s) are saved in {out.path}, rerun the same command to resume",
            done=len(out.results),
            ids=[item.id for item in batch],
        ) from exc
    if len(answers) != len(batch):
        raise GenerationFailed(
            f"the backend returned {len(answers)} answers for {len(batch)} requests", done=len(out.results)
        )
    return list(answers)


def _check_same_run(existing: ResultFile, config: RunConfig, digest: str, schema: str | None) -> None:
    now = config.identity()
    before = {name: existing.config.get(name, LEGACY_IDENTITY.get(name)) for name in now}
    differences = {name: (before[name], value) for name, value in now.items() if before[name] != value}
    if existing.evalset_sha256 != digest:
        differences["evalset_sha256"] = (existing.evalset_sha256, digest)
    # files from before the digest was recorded hold None; they are adopted rather than refused
    if existing.schema_sha256 is not None and existing.schema_sha256 != schema:
        differences["schema_sha256"] = (existing.schema_sha256, schema)
    if differences:
        details = "; ".join(
            f"{name}: file has {old!r}, now {new!r}" for name, (old, new) in differences.items()
        )
        raise ConfigMismatch(
            f"{existing.path} holds results of a different run ({details}); "
            "use another --out, or delete the file to start over",
            path=str(existing.path),
            differences=differences,
        )
