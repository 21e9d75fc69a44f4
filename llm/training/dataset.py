"""The training data file: generate, check against the evaluation set, write and read.

``data/train.jsonl`` holds one sample a line (``prompt``, ``label``,
``human``); ``data/train.meta.json`` records the seed and the command that
made it. No training prompt may be (nearly) an evaluation prompt: draws
whose similarity to one reaches :data:`NEAR_DUPLICATE` are discarded. From
edition 3 on the draws are checked against the blind held-out sets too
(:data:`HELD_OUT_SETS`); editions 1-2 keep the filter their data was made with.
"""

from __future__ import annotations

import json
import random
import re
from collections.abc import Sequence
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path
from typing import Any

from pydantic import ValidationError
from rapidfuzz import fuzz, process

from ..evalset import load_evaluation_set
from ..vocabulary import Response
from .exceptions import DatasetError, NearDuplicate
from .generator import EDITION_SETTINGS, GeneratorSettings, Sample, draw_sample
from .phrasebank import LATEST_EDITION, load_phrase_bank

__all__ = [
    "DATA_DIR",
    "HELD_OUT_SETS",
    "NEAR_DUPLICATE",
    "TRAIN_FILE",
    "Match",
    "generate_dataset",
    "near_duplicates",
    "read_dataset",
    "write_dataset",
]

#: Where the committed training data lives.
DATA_DIR = Path(__file__).resolve().parent / "data"
#: The committed training data file.
TRAIN_FILE = DATA_DIR / "train.jsonl"
#: rapidfuzz ``ratio`` (0..100, on lower-cased words) from which two prompts count as near-duplicates.
NEAR_DUPLICATE = 85.0
#: The held-out sets no training prompt may be near (the blind measure; read here only to filter).
HELD_OUT_SETS = (
    files("txrobot.llm.evalset") / "heldout_all.jsonl",
    files("txrobot.llm.evalset") / "heldout_basic.jsonl",
)
#: The first edition whose draws are filtered against :data:`HELD_OUT_SETS` as well.
_HELD_OUT_FROM_EDITION = 3
_MAX_DRAWS_PER_SAMPLE = 50


@dataclass(frozen=True)
class Match:
    """A training prompt and the evaluation prompt most similar to it."""

    prompt: str
    """The training prompt."""
    eval_prompt: str
    """The closest evaluation prompt."""
    similarity: float
    """rapidfuzz ratio, 0..100."""


def generate_dataset(
    count: int, seed: int, settings: GeneratorSettings | None = None, edition: int = LATEST_EDITION
) -> list[Sample]:
    """``count`` distinct samples of the phrase banks' ``edition``, none near an evaluation prompt.

    The same seed and edition give the same list; ``settings`` default to the edition's.
    """
    if count < 1:
        raise DatasetError(f"count must be at least 1, got {count}", count=count)
    if edition not in EDITION_SETTINGS:
        raise DatasetError(f"unknown phrase bank edition {edition!r}", edition=edition)
    bank, rng = load_phrase_bank(edition), random.Random(seed)
    settings = settings or EDITION_SETTINGS[edition]
    eval_prompts = [_normal(p) for p in _guarded_prompts(held_out=edition >= _HELD_OUT_FROM_EDITION)]
    samples: dict[str, Sample] = {}
    for _ in range(count * _MAX_DRAWS_PER_SAMPLE):
        if len(samples) == count:
            break
        sample = draw_sample(bank, rng, settings)
        key = _normal(sample.prompt)
        best = process.extractOne(key, eval_prompts, scorer=fuzz.ratio)
        if key not in samples and (best is None or best[1] < NEAR_DUPLICATE):
            samples[key] = sample
    if len(samples) < count:
        raise DatasetError(f"only {len(samples)} distinct samples after many draws", count=count, seed=seed)
    return list(samples.values())


def near_duplicates(
    prompts: Sequence[str], eval_prompts: Sequence[str], threshold: float = NEAR_DUPLICATE
) -> list[Match]:
    """Training prompts whose closest evaluation prompt scores ``threshold`` or more, most similar first."""
    normal_eval = [_normal(p) for p in eval_prompts]
    found = []
    for prompt in prompts:
        best = process.extractOne(_normal(prompt), normal_eval, scorer=fuzz.ratio)
        if best is not None and best[1] >= threshold:
            found.append(Match(prompt, eval_prompts[best[2]], round(best[1], 1)))
    return sorted(found, key=lambda m: -m.similarity)


def check_no_eval_prompts(samples: Sequence[Sample]) -> None:
    """Raise :class:`NearDuplicate` if any training prompt is near a prompt of the main or a held-out set."""
    matches = near_duplicates([s.prompt for s in samples], _guarded_prompts(held_out=True))
    if matches:
        first = matches[0]
        raise NearDuplicate(
            f"{len(matches)} training prompt(s) near evaluation prompts, e.g. {first.prompt!r} ~ "
            f"{first.eval_prompt!r} ({first.similarity})",
            matches=matches,
        )


def write_dataset(samples: Sequence[Sample], path: Path, meta: dict[str, Any]) -> None:
    """Write ``samples`` to ``path`` (JSONL) and ``meta`` beside it (``<stem>.meta.json``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = "".join(json.dumps(s.to_json(), ensure_ascii=False) + "\n" for s in samples)
    path.write_text(lines, encoding="utf-8")
    meta_path = path.with_name(f"{path.stem}.meta.json")
    meta_path.write_text(json.dumps({**meta, "count": len(samples)}, indent=2) + "\n", encoding="utf-8")


def read_dataset(path: Path = TRAIN_FILE) -> list[Sample]:
    """The samples of a training data file; :class:`DatasetError` names the first bad line."""
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise DatasetError(f"cannot read training data {path}: {exc}", path=str(path)) from exc
    samples = []
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            data = json.loads(line)
            label = Response.model_validate(data["label"])
            samples.append(Sample(str(data["prompt"]), label, tuple(data.get("human", ()))))
        except (json.JSONDecodeError, KeyError, TypeError, ValidationError) as exc:
            raise DatasetError(
                f"{path}:{number}: invalid sample: {exc}", path=str(path), line=number
            ) from exc
    if not samples:
        raise DatasetError(f"{path} holds no samples", path=str(path))
    return samples


def _guarded_prompts(*, held_out: bool) -> list[str]:
    """The main set's prompts, and the held-out sets' with ``held_out``."""
    items = [
        *load_evaluation_set(),
        *(i for path in HELD_OUT_SETS if held_out for i in load_evaluation_set(path)),
    ]
    return [item.prompt for item in items]


def _normal(text: str) -> str:
    return " ".join(re.findall(r"[a-z0-9äöüß]+", text.lower()))
