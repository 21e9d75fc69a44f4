"""The embedded model on this CPU: the engines side by side (issue 17); guides and prefix reuse (issue 5).

Engines (issue 17), one run, the same merged GGUF, the same thread count:

* tokens/s single stream, short and ~2,400-token context, for llama.cpp's own
  high-level ``Llama`` (the baseline), this project's llama.cpp engine and the
  transformers engine; batched (8 answers sharing the system prompt);
* time to the first (greedy) choice and to all three choices of a few typical
  requests, guided;
* the 133-item evaluation with the default runner settings (``--eval``);
* a fresh process: load, warm-up from the prefix cache on disk, first answer,
  peak memory (``--startup``); ``txrobot up --robots 2`` to "language model
  ready" and its resident memory (``--up``);
* a stop during a cold warm-up (``--stop``): how long ``aclose`` takes while
  the ~2,400-token prefix is being computed, against the computation it used
  to wait for, and ``txrobot up`` stopped by SIGTERM in that state;
* llama_cpp builds side by side (``--builds LABEL=PYTHONPATH,...``, e.g. one
  built with ``-DGGML_OPENMP=OFF`` into a folder of its own), with
  ``--build-threads``/``--build-batch``: the greedy choice from the main and
  from a worker thread, and three choices, one fresh process
  (``_llama_probe.py``) per round and variant.

The issue-5 sections (transformers engine: each guide's speed and compile,
whitespace, prefix reuse) run with ``--guides``.

* tokens/s: the same requests decoded unconstrained and under each guide
  (the time per generated token, suffix prefill included);
* compile: building each guide's processor for the generation schema, timed
  apart from the first guided call (which can hide a lazy build);
* tokens per answer: "compact" whitespace (at most one space between JSON
  tokens) against each guide's own grammar ("free");
* choices: time to the first and to all three answers of a typical request
  (one batch: greedy + two sampled);
* prefix reuse: the same request with the system prompt's keys/values cold
  (computed) and warm (reused).

The model is the embedded one with the committed adapter under the prompt that adapter was trained
with (``--adapter DIR``, ``--prompt NAME`` choose others; ``--fewshot SPEC`` appends few-shot examples,
e.g. ``smollm2-compact`` with the compact adapter). ``--versus ADAPTER=PROMPT`` adds a second
setup (e.g. the previous adapter under the thesis' long prompt) beside it in ``--choices-only``
(through the service, interleaved per request) and ``--eval`` (the 133 items, one after the other).

    .venv/bin/python benchmarks/bench_llm.py [--threads 2] [--eval] [--startup] [--up] [--stop] [--guides]
    .venv/bin/python benchmarks/bench_llm.py --choices-only --eval --no-transformers \
        --versus llm/training/adapters/smollm2-135m-r8-5ep=default
    .venv/bin/python benchmarks/bench_llm.py --builds "OpenMP=,no OpenMP=/tmp/noomp" --build-threads 2,1
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import json
import os
import resource
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _stats import load_line, machine_line, median, print_table

from txrobot.llm import Environment, system_prompt
from txrobot.llm.backends import (
    GUIDES,
    GenerationRequest,
    LlamaCppBackend,
    LocalBackend,
    LocalModelConfig,
    Message,
)
from txrobot.llm.vocabulary import response_schema
from txrobot.services.parameters import DEFAULT_LOCATIONS

REQUESTS = ("Drive to the kitchen", "Say hello to the user", "Turn left by 90 degrees")
TYPICAL = "go to the kitchen and, if you see someone, greet them"
#: Typical chat requests for the time to choices (the first is the issue's).
TYPICALS = (
    "Go to the kitchen and say hello there.",
    "Drive to the bedroom, look around and come back.",
    "Ask the user whether they want a coffee and wait for the answer.",
)
#: An unconstrained request that makes a long answer (for tokens/s).
STORY = "Tell me a long story about a small robot that lives in an apartment."


#: The system prompt of every request (``--prompt``; main sets it).
PROMPT = "default"
#: Few-shot candidate ids of the main setup (``--fewshot``; main sets them) and their examples.
FEWSHOT: tuple[str, ...] = ()
EXAMPLES: tuple = ()


def _ask(text: str, temperature: float = 0.0, prompt: str | None = None) -> GenerationRequest:
    """``text`` under the main setup's prompt and examples, or under ``prompt`` with none."""
    examples = EXAMPLES if prompt is None else ()
    system = Message(
        "system", system_prompt(prompt or PROMPT, locations=sorted(DEFAULT_LOCATIONS), examples=examples)
    )
    return GenerationRequest((system, Message("user", text)), temperature)


def _per_token(backend: LocalBackend, guide, schema, max_tokens: int, reps: int) -> tuple[float, float]:
    """Median seconds per generated token and mean tokens per answer, one request at a time."""
    times, tokens = [], []
    for _ in range(reps):
        for text in REQUESTS:
            answer = backend.generate([_ask(text)], schema=schema, guide=guide, max_tokens=max_tokens)[0]
            run = backend.last_run
            times.append(run.decode_seconds / max(1, run.new_tokens))
            tokens.append(answer.tokens)
    return median(times), sum(tokens) / len(tokens)


def _compile_times(backend: LocalBackend, schema) -> dict[str, float]:
    assert backend._guides is not None
    seconds = {}
    for guide in GUIDES:
        started = time.perf_counter()
        backend._guides.processor(guide, schema, backend.config.whitespace)
        seconds[guide] = time.perf_counter() - started
    return seconds


def _speeds(backend: LocalBackend, schema, args) -> list[list]:
    base, base_tokens = _per_token(backend, None, None, args.max_tokens, args.reps)
    rows = [["unconstrained", 1 / base, 1.0, base_tokens]]
    for guide in GUIDES:
        first = time.perf_counter()
        backend.generate([_ask(REQUESTS[0])], schema=schema, guide=guide, max_tokens=4)
        first = time.perf_counter() - first
        per_token, tokens = _per_token(backend, guide, schema, args.max_tokens, args.reps)
        rows.append([f"{guide} (first call {first:.2f} s)", 1 / per_token, base / per_token, tokens])
    return rows


def _whitespace(backend: LocalBackend, schema, args) -> list[list]:
    """Greedy answers (counts do not depend on the load): tokens, and how many were only whitespace."""
    rows = []
    for whitespace in ("compact", "free"):
        backend.config = dataclasses.replace(backend.config, whitespace=whitespace)
        for guide in ("xgrammar", "llguidance", "outlines_core"):
            answers = [
                backend.generate([_ask(t)], schema=schema, guide=guide, max_tokens=args.max_tokens)[0]
                for t in REQUESTS
            ]
            tokens = sum(a.tokens for a in answers)
            blank = sum(_blank_tokens(backend, a.text) for a in answers)
            rows.append([guide, whitespace, tokens / len(answers), 100.0 * blank / max(1, tokens)])
    backend.config = dataclasses.replace(backend.config, whitespace="compact")
    return rows


def _blank_tokens(backend: LocalBackend, text: str) -> int:
    ids = backend.tokenizer(text, add_special_tokens=False)["input_ids"]
    return sum(1 for i in ids if not backend.tokenizer.decode([i]).strip())


def _choices(backend: LocalBackend, schema, max_tokens: int) -> tuple[float, float]:
    requests = [_ask(TYPICAL), _ask(TYPICAL, 0.7), _ask(TYPICAL, 0.7)]
    finished: list[float] = []
    started = time.perf_counter()
    backend.generate(
        requests,
        schema=schema,
        max_tokens=max_tokens,
        on_finished=lambda _: finished.append(time.perf_counter()),
    )
    total = time.perf_counter() - started
    first = (min(finished) - started) if finished else total
    return first, total


def _prefix(backend: LocalBackend) -> tuple[float, float]:
    backend.prefixes.clear()
    cold = time.perf_counter()
    backend.generate([_ask(TYPICAL)], max_tokens=1, guide=None)
    cold = time.perf_counter() - cold
    warm = time.perf_counter()
    backend.generate([_ask(TYPICAL)], max_tokens=1, guide=None)
    return cold, time.perf_counter() - warm


def _per_token(run, tokens: int) -> tuple[float, int]:
    """Seconds per decoded token: (time to ``tokens``) - (time to 1), over the tokens between."""
    run(1)  # prefix cached / warm
    started = time.perf_counter()
    run(1)
    one = time.perf_counter() - started
    started = time.perf_counter()
    made = run(tokens)
    many = time.perf_counter() - started
    return (many - one) / max(1, made - 1), made


def _llama_route(backend: LlamaCppBackend, messages):
    request = GenerationRequest(tuple(messages), 0.0)

    def run(n: int) -> int:
        return backend.generate([request], max_tokens=n, guide=None)[0].tokens

    return run


def _raw_route(raw, backend: LlamaCppBackend, messages):
    prefix, rest = backend.tokenize_prompt(messages)
    prompt = prefix + rest

    def run(n: int) -> int:
        made = 0
        for _ in raw.generate(prompt, temp=0.0, top_k=1):  # reset=True keeps the common prefix
            made += 1
            if made >= n:
                break
        return made

    return run


def _transformers_route(backend: LocalBackend, messages):
    request = GenerationRequest(tuple(messages), 0.0)

    def run(n: int) -> int:
        return backend.generate([request], max_tokens=n, guide=None)[0].tokens

    return run


def _batched(backend, tokens: int) -> float:
    """Aggregate tokens/s of 8 unconstrained answers sharing the system prompt (one batch)."""
    requests = [_ask(f"{STORY} Number {i}.") for i in range(8)]
    backend.generate(requests[:1], max_tokens=1, guide=None)
    started = time.perf_counter()
    backend.generate(requests, max_tokens=tokens, guide=None)
    return backend.last_run.new_tokens / (time.perf_counter() - started)


def _engines(
    args, llama: LlamaCppBackend, transformers: LocalBackend | None, others: dict[str, LlamaCppBackend]
) -> None:
    import llama_cpp

    started = time.perf_counter()
    raw = llama_cpp.Llama(
        model_path=str(llama.model_path),
        n_ctx=4096,
        n_threads=args.threads,
        n_threads_batch=args.threads,
        verbose=False,
    )
    print(f"llama_cpp.Llama load: {time.perf_counter() - started:.2f} s (the same merged GGUF)")
    short = [Message("user", STORY)]
    long = list(_ask(STORY).messages)
    rows = []
    for context, messages in (("short", short), ("system prompt", long)):
        routes = [("llama.cpp Llama (baseline)", _raw_route(raw, llama, messages))]
        routes.append((f"llamacpp engine ({llama.config.merge_type})", _llama_route(llama, messages)))
        for kind, other in others.items():
            routes.append((f"llamacpp engine ({kind})", _llama_route(other, messages)))
        if transformers is not None:
            routes.append(("transformers engine", _transformers_route(transformers, messages)))
        times: dict[str, list[float]] = {name: [] for name, _ in routes}
        for _ in range(args.reps):  # interleaved, so a change of load hits every route alike
            for name, run in routes:
                per_token, _ = _per_token(run, args.tokens)
                times[name].append(per_token)
        base = median(times[routes[0][0]])
        for name, _ in routes:
            per_token = median(times[name])
            rows.append([name, context, 1 / per_token, base / per_token])
    rows.append(["llamacpp engine, 8 answers", "system prompt", _batched(llama, args.tokens), None])
    if transformers is not None:
        rows.append(
            ["transformers engine, 8 answers", "system prompt", _batched(transformers, args.tokens), None]
        )
    print_table(
        ["route", "context", "tokens/s", "vs llama.cpp"], rows, formats=[None, None, ".1f", ".2f"],
        title=f"decoding, greedy, unconstrained, {args.threads} thread(s), median of {args.reps}",
    )  # fmt: skip
    print(load_line("after the engines"))
    del raw


def _typical(backend, schema, reps: int) -> list[list]:
    """Time to the greedy choice and to all three (guided, one batch), per typical request."""
    rows = []
    for text in TYPICALS:
        firsts, totals, tokens = [], [], 0
        for _ in range(reps):
            first, total, tokens = _one_batch(backend, schema, text)
            firsts.append(first)
            totals.append(total)
        rows.append([text, median(firsts), median(totals), tokens])
    return rows


def _one_batch(backend, schema, text: str) -> tuple[float, float, int]:
    """Greedy and two sampled in one batch: (first choice s, all three s, greedy tokens)."""
    requests = [_ask(text), _ask(text, 0.7), _ask(text, 0.7)]
    done: dict[int, float] = {}
    started = time.perf_counter()
    answers = backend.generate(
        requests, schema=schema, max_tokens=384,
        on_finished=lambda row, done=done: done.setdefault(row, time.perf_counter()),
    )  # fmt: skip
    total = time.perf_counter() - started
    return done.get(0, started + total) - started, total, answers[0].tokens


def _greedy_first(backend, schema, text: str) -> tuple[float, float, int]:
    """The greedy answer alone, then the two sampled in one batch (what the LLM service does)."""
    started = time.perf_counter()
    greedy = backend.generate([_ask(text)], schema=schema, max_tokens=384)[0]
    first = time.perf_counter() - started
    backend.generate([_ask(text, 0.7), _ask(text, 0.7)], schema=schema, max_tokens=384)
    return first, time.perf_counter() - started, greedy.tokens


def _orders(backend, schema, reps: int) -> list[list]:
    """Both orders of generation on the same requests, interleaved (a change of load hits both)."""
    orders = {"one batch of 3": _one_batch, "greedy alone, then 2": _greedy_first}
    rows = []
    for text in TYPICALS:
        runs: dict[str, list[tuple[float, float, int]]] = {name: [] for name in orders}
        for _ in range(reps):
            for name, order in orders.items():
                runs[name].append(order(backend, schema, text))
        for name, measured in runs.items():
            firsts, totals = [m[0] for m in measured], [m[1] for m in measured]
            rows.append([text, name, median(firsts), median(totals), measured[-1][2]])
    return rows


def _service_times(backend, reps: int) -> list[list]:
    """Through the LLM service: submit → the first ``llm.choice.ready`` → ``llm.choices.ready``,
    greedy first (now) and all in one call (before), interleaved on the same requests."""
    from txrobot.llm.choices import ChoiceSettings

    orders = {
        "greedy first": (backend, ChoiceSettings(greedy_first=True, prompt=PROMPT, examples=EXAMPLES)),
        "one call (before)": (backend, ChoiceSettings(greedy_first=False, prompt=PROMPT, examples=EXAMPLES)),
    }
    return _through_service(orders, reps)


def _through_service(variants: dict, reps: int) -> list[list]:
    """``variants``: label -> (backend, ChoiceSettings); each typical request through an LLM service
    of each, interleaved: [request, label, first choice s, all choices s, choices]."""
    from txrobot.services.llm import LLMService, LLMServiceConfig
    from txrobot.shared.bus import InProcessBus

    class _World:
        locations = DEFAULT_LOCATIONS

    async def one(bus, service, text: str) -> tuple[float, float, int]:
        events = bus.subscribe(["llm.choice.ready", "llm.choices.ready"])
        started = time.perf_counter()
        record = await service.submit(text)
        first = None
        async for event in events:
            if event.payload["request"] != record.id:
                continue
            if first is None:
                first = time.perf_counter() - started
            if event.type == "llm.choices.ready":
                break
        total = time.perf_counter() - started
        events.close()
        return first if first is not None else total, total, len(record.choices)

    async def run() -> list[list]:
        bus = InProcessBus()
        services = {
            name: LLMService(
                bus, backend, transactions=None, triggers=None, world=_World(),  # type: ignore[arg-type]
                config=LLMServiceConfig(choices=settings),
            )
            for name, (backend, settings) in variants.items()
        }  # fmt: skip
        rows = []
        for text in TYPICALS:
            runs: dict[str, list[tuple[float, float, int]]] = {name: [] for name in variants}
            for _ in range(reps):
                for name, service in services.items():
                    runs[name].append(await one(bus, service, text))
            for name, measured in runs.items():
                firsts, totals = [m[0] for m in measured], [m[1] for m in measured]
                rows.append([text, name, median(firsts), median(totals), measured[-1][2]])
        for service in services.values():
            await service.stop()
        await bus.close()
        return rows

    return asyncio.run(run())


def _evaluation(
    engine: str, threads: int | None, adapter: Path | None = None, prompt: str | None = None
) -> list:
    from txrobot.llm.runner import RunConfig, make_backend, run_evaluation, summarize

    with tempfile.TemporaryDirectory() as folder:
        config = RunConfig(
            output=Path(folder) / "r.json", engine=engine, adapter=str(adapter or _adapter()),
            prompt=prompt or PROMPT, fewshot=FEWSHOT if prompt is None else (),
        )  # fmt: skip
        backend = make_backend(config)
        if threads is not None:
            backend.config = dataclasses.replace(backend.config, threads=threads)
        started = time.perf_counter()
        result = asyncio.run(run_evaluation(config, backend))
        seconds = time.perf_counter() - started
    overall = summarize(result.results).overall
    return [
        f"{engine}, {Path(config.adapter or '-').name}, {config.prompt} prompt{_shots(config.fewshot)}",
        overall.count,
        seconds,
        result.generation_seconds,
        overall.parsability,
        overall.mean_score,
    ]


#: The adapter of every engine (``--adapter``; main sets it; None: the committed one).
ADAPTER: Path | None = None


def _adapter() -> Path:
    from txrobot.llm.backends import default_adapter

    adapter = ADAPTER or default_adapter()
    if adapter is None:
        raise SystemExit("bench_llm: the committed adapter is missing")
    return adapter


_PROBE = r"""
import json, sys, time
t0 = time.perf_counter()
from txrobot.llm import Environment
from txrobot.llm.backends import GenerationRequest, make_backend
from txrobot.llm.choices import ChoiceSettings, chat_for
from txrobot.llm.vocabulary import response_schema
from txrobot.shared.locations import DEFAULT_LOCATIONS
imported = time.perf_counter() - t0
backend = make_backend("local", engine=sys.argv[1])
env = Environment.of(DEFAULT_LOCATIONS)
messages = chat_for("Go to the kitchen and say hello there.", env, ChoiceSettings())
schema = response_schema(bounded=True, locations=env.locations)
t = time.perf_counter(); backend._ensure_loaded(); loaded = time.perf_counter() - t
t = time.perf_counter()
if hasattr(backend, "prepare"):
    backend.prepare(messages, schema)
else:
    backend.generate([GenerationRequest(messages, 0.0)], schema=schema, max_tokens=1)
warm = time.perf_counter() - t
t = time.perf_counter()
backend.generate([GenerationRequest(messages, x) for x in (0.0, 0.7, 0.7)], schema=schema, max_tokens=384)
first = time.perf_counter() - t
print(json.dumps({"import": imported, "load": loaded, "warm": warm, "three": first,
                  "total": time.perf_counter() - t0,
                  "peak_mb": int(open("/proc/self/status").read().split("VmHWM:")[1].split()[0]) / 1024,
                  "torch": "torch" in sys.modules}))
"""


def _startup(engines: list[str]) -> list[list]:
    """A fresh process per engine: import, load, warm (the prefix restored or computed), 3 choices."""
    rows = []
    for engine in engines:
        out = subprocess.run(
            [sys.executable, "-c", _PROBE, engine], capture_output=True, text=True, check=True, timeout=900
        )
        data = json.loads(out.stdout.strip().splitlines()[-1])
        rows.append([
            engine, data["import"], data["load"], data["warm"], data["three"], data["total"],
            data["peak_mb"], "yes" if data["torch"] else "no",
        ])  # fmt: skip
    return rows


def _up(engine: str) -> list:
    """``txrobot up --robots 2``: seconds to "language model ready" and resident memory then."""
    with tempfile.TemporaryDirectory() as state:
        env = {**os.environ, "TXROBOT_STATE_DIR": state, "TXROBOT_LLM_ENGINE": engine}
        txrobot = str(Path(sys.executable).with_name("txrobot"))
        command = [txrobot, "up", "--robots", "2", "--port", "0", "--robot-port", "0"]
        started = time.perf_counter()
        process = subprocess.Popen(
            command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        ready = None
        try:
            assert process.stdout is not None
            for line in process.stdout:
                if "language model ready" in line or "could not be loaded" in line:
                    ready = time.perf_counter() - started
                    break
            time.sleep(3)  # the robots settle
            status = Path(f"/proc/{process.pid}/status").read_text()
            memory = {k: int(v.split()[0]) / 1024 for k, v in (x.split(":", 1) for x in status.splitlines())
                      if k in ("VmRSS", "VmHWM")}  # fmt: skip
        finally:
            process.send_signal(signal.SIGINT)
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                process.kill()
    return [engine, ready, memory.get("VmRSS"), memory.get("VmHWM")]


def _cold_prefix(threads: int, stop_after: float | None) -> float:
    """Seconds from the stop (``stop_after`` s into a cold warm-up) until ``aclose`` returns; with
    ``stop_after`` None, the whole cold computation (what a stop waited for before the abort)."""
    with tempfile.TemporaryDirectory() as cache:
        config = LocalModelConfig(adapter=None, cache_dir=Path(cache), max_batch=2, threads=threads)
        backend = LlamaCppBackend(config)
        backend._ensure_loaded()
        messages = list(_ask("hello").messages)

        async def stop() -> float:
            warming = asyncio.create_task(backend.warm(messages, None))
            if stop_after is None:
                started = time.perf_counter()
                await warming
                return time.perf_counter() - started
            await asyncio.sleep(stop_after)
            started = time.perf_counter()
            await backend.aclose()
            seconds = time.perf_counter() - started
            with contextlib.suppress(Exception):
                await warming
            return seconds

        seconds = asyncio.run(stop())
        asyncio.run(backend.aclose())
        return seconds


def _stop_up(after: float) -> list:
    """``txrobot up`` with an empty prefix cache (the merged model linked in), SIGTERM ``after`` s past
    "API at": seconds to exit, and the exit status."""
    with tempfile.TemporaryDirectory() as state, tempfile.TemporaryDirectory() as cache:
        llama = LlamaCppBackend(LocalModelConfig())
        model = llama._model_file()  # merged (or found merged) in the default cache
        (Path(cache) / model.name).symlink_to(model.resolve())
        env = {**os.environ, "TXROBOT_STATE_DIR": state, "TXROBOT_LLM_CACHE": cache}
        env.pop("TXROBOT_LLM_ENGINE", None)  # the default engine
        txrobot = str(Path(sys.executable).with_name("txrobot"))
        command = [txrobot, "up", "--robots", "0", "--port", "0", "--robot-port", "0"]
        process = subprocess.Popen(
            command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        try:
            assert process.stdout is not None
            for line in process.stdout:
                if "API at" in line:
                    break
            time.sleep(after)
            started = time.perf_counter()
            process.send_signal(signal.SIGTERM)
            status = process.wait(timeout=60)
            seconds = time.perf_counter() - started
        finally:
            if process.poll() is None:
                process.kill()
    return [f"txrobot up, SIGTERM {after:.0f} s into a cold warm-up", seconds, status]


def _stops(args) -> None:
    full = _cold_prefix(args.threads, None)
    stops = [_cold_prefix(args.threads, 0.5 + i) for i in range(args.reps)]
    rows = [
        ["cold prefix computed to the end (what a stop waited for)", full, None],
        [f"aclose during it (median of {args.reps})", median(stops), None],
        _stop_up(2.0),
    ]
    sooner = full / median(stops)
    print_table(
        ["stop", "seconds", "exit status"], rows, formats=[None, ".2f", None],
        title=f"a stop during the cold warm-up ({args.threads} thread(s)): {sooner:.0f}x sooner than waiting",
    )  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--threads", type=int, default=2, help="threads of every engine (default 2)")
    parser.add_argument("--tokens", type=int, default=64, help="tokens per answer in the speed runs")
    parser.add_argument("--reps", type=int, default=3, help="repetitions (interleaved)")
    parser.add_argument("--no-transformers", action="store_true", help="leave the transformers engine out")
    parser.add_argument(
        "--merge-types",
        default="Q8_0",
        help="more adapter merges to time beside the default F16 (e.g. Q8_0,F32; '' none)",
    )
    parser.add_argument("--eval", action="store_true", help="time the 133-item evaluation (llamacpp engine)")
    parser.add_argument("--eval-transformers", action="store_true", help="and on the transformers engine")
    parser.add_argument("--startup", action="store_true", help="a fresh process per engine: load, warm, RSS")
    parser.add_argument("--up", action="store_true", help="txrobot up --robots 2: time to ready, memory")
    parser.add_argument("--stop", action="store_true", help="a stop during a cold warm-up: how long it takes")
    parser.add_argument("--guides", action="store_true", help="the issue-5 sections (transformers guides)")
    parser.add_argument("--max-tokens", type=int, default=96, help="--guides: tokens per answer")
    parser.add_argument("--skip-whitespace", action="store_true", help="--guides: skip compact/free")
    parser.add_argument(
        "--builds",
        help="only compare llama_cpp builds, each in its own processes (LABEL=PYTHONPATH,...; an empty "
        "path: the venv's own): greedy choice from the main and a worker thread, three choices",
    )
    parser.add_argument(
        "--build-threads", default="2", help="--builds: thread counts to try ('default': the engine's tuner)"
    )
    parser.add_argument("--build-batch", default="", help="--builds: n_batch values to try beside 512")
    parser.add_argument(
        "--choices-only",
        action="store_true",
        help="only the time to the first and to all three choices: both orders, and through the service",
    )
    parser.add_argument("--adapter", help="the adapter folder (default: the committed one)")
    parser.add_argument(
        "--prompt", default="auto", help="system prompt (auto: the one the adapter was trained with)"
    )
    parser.add_argument(
        "--fewshot", default="", help="few-shot examples of the main setup: a named set or pool ids"
    )
    parser.add_argument(
        "--versus", help="ADAPTER=PROMPT: a second setup beside it in --choices-only and --eval"
    )
    args = parser.parse_args()
    _setup(args)
    print(machine_line())
    print(load_line("start"))
    versus = f"; versus {args.versus}" if args.versus else ""
    print(
        f"adapter {_adapter()}, prompt {PROMPT}{_shots()}"
        + (f" ({', '.join(FEWSHOT)})" if FEWSHOT else "")
        + versus
    )
    if args.builds is not None:
        _builds(args)
        return
    schema = response_schema(bounded=True, locations=Environment.of(DEFAULT_LOCATIONS).locations)
    started = time.perf_counter()
    llama = LlamaCppBackend(LocalModelConfig(threads=args.threads, adapter=_adapter()))
    llama.prepare(list(_ask("hello").messages), schema)
    parts = ", ".join(f"{k} {v:.2f} s" for k, v in llama.load_seconds.items())
    print(
        f"llamacpp engine: load + warm {time.perf_counter() - started:.2f} s ({parts}; "
        f"prefix {llama.prefix_stats}); model {llama.model_path.name if llama.model_path else '-'}"
    )
    if args.choices_only:
        _choices_only(args, llama, schema)
        if not args.eval:
            return
        rows = [_evaluation("llamacpp", None)]
        if args.versus:
            rows.append(_evaluation("llamacpp", None, *_versus(args)))
        print_table(
            ["engine", "items", "wall s", "generation s", "parsable %", "mean score"], rows,
            formats=[None, None, ".1f", ".1f", ".1f", ".3f"], title="evaluation, default runner settings",
        )  # fmt: skip
        print(load_line("after the evaluation"))
        return
    transformers = None
    if not args.no_transformers:
        started = time.perf_counter()
        transformers = LocalBackend(LocalModelConfig(threads=args.threads))
        transformers._ensure_loaded()
        print(f"transformers engine: load {time.perf_counter() - started:.1f} s")
    others = {}
    for kind in filter(None, args.merge_types.split(",")):
        if kind != llama.config.merge_type:
            kv = "f32" if kind == "F32" else "f16"
            other = LlamaCppBackend(LocalModelConfig(threads=args.threads, merge_type=kind, kv_type=kv))
            other.prepare(list(_ask("hello").messages), schema)
            others[f"{kind}, KV {kv}"] = other
    _engines(args, llama, transformers, others)
    rows = [["llamacpp", *row] for row in _typical(llama, schema, args.reps)]
    if transformers is not None:
        rows += [["transformers", *row] for row in _typical(transformers, schema, 1)]
    print_table(
        ["engine", "request", "first choice s", "three choices s", "greedy tokens"], rows,
        formats=[None, None, ".2f", ".2f", None], title="typical requests, guided, 3 choices in one batch",
    )  # fmt: skip
    print(load_line("after the typical requests"))
    if args.eval or args.eval_transformers:
        engines = (["llamacpp"] if args.eval else []) + (["transformers"] if args.eval_transformers else [])
        rows = [_evaluation(engine, None) for engine in engines]  # the engines' default threads
        if args.versus:
            adapter, prompt = _versus(args)
            rows.append(_evaluation("llamacpp", None, adapter, prompt))
        print_table(
            ["engine", "items", "wall s", "generation s", "parsable %", "mean score"], rows,
            formats=[None, None, ".1f", ".1f", ".1f", ".3f"], title="evaluation, default runner settings",
        )  # fmt: skip
        print(load_line("after the evaluation"))
    if args.startup:
        engines = ["llamacpp"] + ([] if args.no_transformers else ["transformers"])
        print_table(
            ["engine", "import s", "load s", "warm s", "3 choices s", "total s", "peak MB", "torch"],
            _startup(engines), formats=[None, ".2f", ".2f", ".2f", ".2f", ".2f", ".0f", None],
            title="a fresh process (threads: the engine's default)",
        )  # fmt: skip
    if args.up:
        engines = ["llamacpp"] + ([] if args.no_transformers else ["transformers"])
        print_table(
            ["engine", "to ready s", "RSS MB", "peak RSS MB"], [_up(e) for e in engines],
            formats=[None, ".1f", ".0f", ".0f"], title="txrobot up --robots 2 (simulated Loomos)",
        )  # fmt: skip
    if args.stop:
        _stops(args)
    print(f"this process: peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")
    if args.guides:
        _issue5(args)
    print(load_line("end"))


def _builds(args) -> None:
    """Issue 17, fifth run: llama_cpp builds (and thread counts, batch sizes) side by side, one fresh
    process per round and variant, the variants interleaved (every other round in reverse order)."""
    builds = [item.rpartition("=")[::2] for item in args.builds.split(",")]  # LABEL may hold "="
    threads = [None if t == "default" else int(t) for t in args.build_threads.split(",")]
    batches = [512, *(int(b) for b in filter(None, args.build_batch.split(",")))]
    variants = [(label, path, t, b) for label, path in builds for t in threads for b in batches]
    runs: dict[tuple, list[dict]] = {v: [] for v in variants}
    probe = str(Path(__file__).with_name("_llama_probe.py"))
    for round_ in range(args.reps):
        for variant in variants if round_ % 2 == 0 else variants[::-1]:
            label, path, t, b = variant
            env = dict(os.environ)
            env["PYTHONPATH"] = os.pathsep.join(filter(None, [path, env.get("PYTHONPATH", "")]))
            options = json.dumps({"threads": t, "n_batch": b if b != 512 else None, "reps": 1})
            out = subprocess.run(
                [sys.executable, probe, options], env=env, capture_output=True, text=True, check=True,
                timeout=900,
            )  # fmt: skip
            runs[variant].append(json.loads(out.stdout.strip().splitlines()[-1]))
        print(load_line(f"after round {round_ + 1}"))
    base = variants[0]

    def med(variant, key: str) -> float:
        return median(x for run in runs[variant] for x in run[key])

    rows = []
    for variant in variants:
        label, _, t, b = variant
        openmp = {run["openmp"] for run in runs[variant]}
        main_s, worker, three = med(variant, "main"), med(variant, "worker"), med(variant, "three")
        rows.append([
            label, "on" if openmp == {True} else "off" if openmp == {False} else "?",
            "tuner" if t is None else t, b, main_s, worker, worker / main_s, three,
            worker / med(base, "worker"), three / med(base, "three"),
        ])  # fmt: skip
    tokens = sorted({n for v in variants for run in runs[v] for n in run["tokens"].values()})
    print_table(
        ["build", "OpenMP", "threads", "n_batch", "greedy main s", "greedy worker s", "worker/main",
         "three s", "worker vs base", "three vs base"], rows,
        formats=[None, None, None, None, ".2f", ".2f", ".2f", ".2f", ".2f", ".2f"],
        title=f"llama_cpp builds, guided, medians of {args.reps} rounds x 2 requests "
        f"(greedy tokens {tokens}); base = the first row",
    )  # fmt: skip
    print(load_line("end"))


def _setup(args) -> None:
    """``--adapter``, ``--prompt`` (auto: the adapter's own) and ``--fewshot`` into :data:`ADAPTER`,
    :data:`PROMPT`, :data:`FEWSHOT` and :data:`EXAMPLES`."""
    from txrobot.llm.backends import adapter_prompt
    from txrobot.llm.fewshot import examples_for, resolve_fewshot

    global ADAPTER, PROMPT, FEWSHOT, EXAMPLES
    ADAPTER = Path(args.adapter) if args.adapter else None
    PROMPT = adapter_prompt(_adapter()) if args.prompt == "auto" else args.prompt
    FEWSHOT = resolve_fewshot(args.fewshot)
    EXAMPLES = examples_for(FEWSHOT)


def _shots(ids: tuple[str, ...] | None = None) -> str:
    """`` +N-shot`` when ``ids`` (default: the main setup's) name few-shot examples."""
    ids = FEWSHOT if ids is None else ids
    return f" +{len(ids)}-shot" if ids else ""


def _versus(args) -> tuple[Path, str]:
    adapter, _, prompt = args.versus.rpartition("=")
    if not adapter or not prompt:
        raise SystemExit(f"bench_llm: --versus takes ADAPTER=PROMPT, got {args.versus!r}")
    return Path(adapter), prompt


def _choices_only(args, llama: LlamaCppBackend, schema) -> None:
    """Issue 17, greedy first: both orders of generation on the engine, then the LLM service's times
    (with ``--versus``: this setup and the other, greedy first, interleaved)."""
    if args.versus:
        from txrobot.llm.choices import ChoiceSettings

        adapter, prompt = _versus(args)
        other = LlamaCppBackend(LocalModelConfig(threads=args.threads, adapter=adapter))
        other.prepare(list(_ask("hello", prompt=prompt).messages), schema)
        variants = {
            f"{_adapter().name}, {PROMPT}{_shots()}": (
                llama,
                ChoiceSettings(prompt=PROMPT, examples=EXAMPLES),
            ),
            f"{adapter.name}, {prompt}": (other, ChoiceSettings(prompt=prompt)),
        }
        print_table(
            ["request", "setup", "first choice s", "all choices s", "choices"],
            _through_service(variants, args.reps),
            formats=[None, None, ".2f", ".2f", None],
            title=f"LLM service, greedy first, {args.threads} thread(s), median of {args.reps} (interleaved)",
        )  # fmt: skip
        print(load_line("after the setups"))
        return
    rows = _orders(llama, schema, args.reps)
    print_table(
        ["request", "order", "first choice s", "three choices s", "greedy tokens"], rows,
        formats=[None, None, ".2f", ".2f", None],
        title=f"llamacpp engine, guided, {args.threads} thread(s), median of {args.reps} (interleaved)",
    )  # fmt: skip
    print(load_line("after the orders"))
    print_table(
        ["request", "order", "first choice s", "all choices s", "choices"], _service_times(llama, args.reps),
        formats=[None, None, ".2f", ".2f", None],
        title="LLM service: submit to the first llm.choice.ready and to llm.choices.ready (no twin)",
    )  # fmt: skip
    print(load_line("end"))


def _issue5(args) -> None:
    """The issue-5 sections on the transformers engine: guides, compiles, whitespace, prefix reuse."""
    started = time.perf_counter()
    backend = LocalBackend(LocalModelConfig(threads=args.threads))
    backend._ensure_loaded()
    import torch

    print(f"model load: {time.perf_counter() - started:.1f} s, torch threads {torch.get_num_threads()}")
    schema = response_schema(bounded=True, locations=Environment.of(DEFAULT_LOCATIONS).locations)
    cold, warm = _prefix(backend)
    prefix_rows = [["cold (computed)", cold], ["warm (reused)", warm]]
    print_table(["prefix", "seconds"], prefix_rows, formats=[None, ".3f"])
    print(f"prefix reuse saves {cold - warm:.2f} s per request ({cold / max(warm, 1e-9):.0f}x)")
    compile_rows = [[g, s] for g, s in _compile_times(backend, schema).items()]
    print_table(["guide", "compile s"], compile_rows, formats=[None, ".3f"])
    headers = ["decoding", "tokens/s", "vs unconstrained", "tokens/answer"]
    print_table(headers, _speeds(backend, schema, args), formats=[None, ".1f", ".2f", ".1f"])
    first, total = _choices(backend, schema, 384)
    print(f"typical request ({TYPICAL!r}), 3 choices in one batch: first {first:.1f} s, all {total:.1f} s")
    if not args.skip_whitespace:
        rows = _whitespace(backend, schema, args)
        headers = ["guide", "whitespace", "tokens/answer", "whitespace-only tokens %"]
        print_table(headers, rows, formats=[None, None, ".1f", ".1f"])


if __name__ == "__main__":
    main()
