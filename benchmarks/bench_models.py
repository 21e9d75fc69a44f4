"""The embedded models side by side on the llama.cpp engine (issue 19: a second candidate).

For each named model (``llm/backends/_named_models.py``) in a fresh process, the same
thread count and the same requests: SmolLM2-135M untuned, with its committed default adapter and
with its compact-prompt adapter (merged on load), Gemma 3 270M untuned and with its committed adapter
(optional extra ``gemma``; skipped when missing). An adapted model is asked under the prompt its
adapter was trained with (``adapter_prompt``: default or compact), an untuned one under the default:

* load and warm-up (the ~2,100-2,400-token system prompt's prefix computed, or restored
  from the prefix cache on disk);
* decoding tokens/s, greedy, unconstrained, after the system prompt (time to N tokens
  minus time to 1, over the tokens between);
* one typical guided request: the greedy answer under the generation schema (median);
* resident memory: the peak (VmHWM) and the resident set at the end (VmRSS).

The processes run one after the other, ``--rounds`` times interleaved, so a change of
load hits every model alike; each figure is the median over the rounds.

    .venv/bin/python benchmarks/bench_models.py [--threads 2] [--rounds 2] [--tokens 48] [--reps 3]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from _stats import load_line, machine_line, median, print_table

#: The compact-prompt adapter of SmolLM2 (a choice beside the default).
_COMPACT = str(
    Path(__file__).resolve().parents[1] / "llm" / "training" / "adapters" / "smollm2-135m-r8-compact"
)

#: (label, --model, adapter): adapter "default" is the committed one, None the untuned model.
VARIANTS = (
    ("SmolLM2-135M untuned", "smollm2-135m", None),
    ("SmolLM2-135M + adapter r8-5ep", "smollm2-135m", "default"),
    ("SmolLM2-135M + adapter r8-compact", "smollm2-135m", _COMPACT),
    ("Gemma 3 270M untuned", "gemma3-270m", None),
    ("Gemma 3 270M + adapter r8-5ep", "gemma3-270m", "default"),
)

_PROBE = r"""
import json, sys, time
model, adapter = sys.argv[1], sys.argv[2]
threads, tokens, reps = (int(value) for value in sys.argv[3:6])
from txrobot.llm import Environment
from txrobot.llm.backends import DEFAULT_ADAPTER_CHOICE, GenerationRequest, adapter_prompt, make_backend
from txrobot.llm.choices import ChoiceSettings, chat_for
from txrobot.llm.vocabulary import response_schema
from txrobot.shared.locations import DEFAULT_LOCATIONS

def status(key):
    return int(open("/proc/self/status").read().split(key + ":")[1].split()[0]) / 1024

try:
    chosen = {"none": None, "default": DEFAULT_ADAPTER_CHOICE}.get(adapter, adapter)
    backend = make_backend("local", model=model, adapter=chosen, engine="llamacpp", threads=threads)
except ValueError as exc:
    print(json.dumps({"skipped": str(exc)})); sys.exit(0)
env = Environment.of(DEFAULT_LOCATIONS)
schema = response_schema(bounded=True, locations=env.locations)
settings = ChoiceSettings(prompt=adapter_prompt(backend.config.adapter))
typical = chat_for("Go to the kitchen and say hello there.", env, settings)
story = chat_for("Tell me a long story about a small robot in an apartment.", env, settings)
started = time.perf_counter()
backend.prepare(typical, schema)
warm = time.perf_counter() - started
prefix, rest = backend.tokenize_prompt(typical)

def run(messages, n, schema=None):
    started = time.perf_counter()
    made = backend.generate([GenerationRequest(messages, 0.0)], max_tokens=n, schema=schema,
                            guide=schema is not None)[0]
    return time.perf_counter() - started, made

run(story, 1)
per_token, guided, answer = [], [], None
for _ in range(reps):
    one, _ = run(story, 1)
    many, made = run(story, tokens)
    per_token.append((many - one) / max(1, made.tokens - 1))
    seconds, answer = run(typical, 192, schema)
    guided.append(seconds)
per_token.sort(); guided.sort()
print(json.dumps({"warm": warm, "prefix_tokens": len(prefix), "tokens_s": 1 / per_token[len(per_token) // 2],
                  "guided_s": guided[len(guided) // 2], "guided_tokens": answer.tokens, "answer": answer.text,
                  "peak_mb": status("VmHWM"), "rss_mb": status("VmRSS"), "file": str(backend.model_path),
                  "prompt": settings.prompt}))
"""


def _probe(model: str, adapter: str | None, args: argparse.Namespace) -> dict:
    command = [sys.executable, "-c", _PROBE, model, adapter or "none", str(args.threads), str(args.tokens),
               str(args.reps)]  # fmt: skip
    out = subprocess.run(command, capture_output=True, text=True, timeout=1800)
    if out.returncode != 0:
        raise SystemExit(f"bench_models: the probe of {model} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--threads", type=int, default=2, help="llama.cpp threads (default 2)")
    parser.add_argument("--rounds", type=int, default=2, help="fresh processes per model, interleaved")
    parser.add_argument("--tokens", type=int, default=48, help="tokens per unconstrained answer (default 48)")
    parser.add_argument("--reps", type=int, default=3, help="measurements per process (default 3)")
    args = parser.parse_args()
    print(machine_line())
    print(load_line("before"))
    runs: dict[str, list[dict]] = {label: [] for label, _, _ in VARIANTS}
    skipped: dict[str, str] = {}
    for _ in range(args.rounds):
        for label, model, adapter in VARIANTS:
            if label in skipped:
                continue
            data = _probe(model, adapter, args)
            if "skipped" in data:
                skipped[label] = data["skipped"]
                continue
            runs[label].append(data)
    rows, base = [], None
    for label, _, _ in VARIANTS:
        if label in skipped:
            continue
        data = runs[label]
        speed = median(d["tokens_s"] for d in data)
        base = base or speed
        rows.append([
            label, data[0]["prompt"], data[0]["prefix_tokens"], median(d["warm"] for d in data), speed,
            speed / base,
            median(d["guided_s"] for d in data), data[-1]["guided_tokens"],
            median(d["peak_mb"] for d in data), median(d["rss_mb"] for d in data),
        ])  # fmt: skip
    print_table(
        ["model", "prompt", "prefix tokens", "warm-up s", "tokens/s", "vs SmolLM2", "guided request s",
         "tokens", "peak MB", "RSS MB"],
        rows, formats=[None, None, None, ".1f", ".1f", ".2f", ".2f", None, ".0f", ".0f"],
        title=f"llama.cpp engine, {args.threads} thread(s), median of {args.rounds} process(es) "
        f"x {args.reps}",
    )  # fmt: skip
    for label, _, _ in VARIANTS:
        if label not in skipped and runs[label]:
            print(f"{label}: greedy guided answer: {runs[label][-1]['answer']}")
    for label, why in skipped.items():
        print(f"{label}: skipped: {why}")
    print(load_line("after"))


if __name__ == "__main__":
    main()
