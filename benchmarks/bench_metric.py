"""Time to score the evaluation set x 3 responses with the similarity metric (issue 6).

Predictions per item: the label itself, the label with its last instruction
dropped, and the next item's label (so most pairs are partial matches). The
baseline in the same run is parsing the same texts alone (``Response``
validation), so the ratio shows what the metric adds to reading the answers.
"""

from __future__ import annotations

import argparse
import time

from _stats import median, percentile

from txrobot.llm import Response, score
from txrobot.llm.evalset import load_evaluation_set


def _predictions(items) -> list[tuple[str, Response]]:
    pairs = []
    for index, item in enumerate(items):
        label = item.label
        data = label.model_dump(mode="json")
        shorter = [dict(entry) for entry in data]
        body = next(iter(shorter[-1].values()))
        if len(body["instructions"]) > 1:
            body = {**body, "instructions": body["instructions"][:-1]}
            shorter[-1] = {next(iter(shorter[-1])): body}
        other = items[(index + 1) % len(items)].label
        for prediction in (label, Response.model_validate(shorter), other):
            pairs.append((prediction.model_dump_json(), label))
    return pairs


def _time(fn, rounds: int) -> list[float]:
    times = []
    for _ in range(rounds):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--rounds", type=int, default=21, help="rounds to time (median reported)")
    parser.add_argument("--quick", action="store_true", help="3 rounds")
    args = parser.parse_args()
    rounds = 3 if args.quick else args.rounds
    items = load_evaluation_set()
    pairs = _predictions(items)
    score(pairs[0][0], pairs[0][1])  # warm up (scipy import)
    scored = _time(lambda: [score(text, label) for text, label in pairs], rounds)
    parsed = _time(lambda: [Response.model_validate_json(text) for text, _ in pairs], rounds)
    mean = sum(score(text, label) for text, label in pairs) / len(pairs)
    print(f"bench_metric: {len(items)} items x 3 predictions = {len(pairs)} scored pairs, {rounds} rounds")
    print("| what | median ms | p90 ms | µs per pair | vs parsing x |")
    print("|---|---:|---:|---:|---:|")
    for name, times in (("parse + score", scored), ("parse only (baseline)", parsed)):
        ms = median(times) * 1e3
        ratio = median(times) / median(parsed)
        p90 = percentile(times, 90) * 1e3
        print(f"| {name} | {ms:.1f} | {p90:.1f} | {ms * 1e3 / len(pairs):.0f} | {ratio:.2f} |")
    print(f"mean score of the predictions: {mean:.3f} (1.0 for the labels themselves)")


if __name__ == "__main__":
    main()
