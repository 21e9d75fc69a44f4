"""The 16 candidate examples (thesis §5.2.3) and the named sets chosen from them.

``pool.jsonl`` holds one candidate a line (``id``, ``category``,
``subcategory``, ``request``, ``label``): one per subcategory of every
category except the two the models already did well (Basic Evaluation and
the Multilingual Test), written for the purpose and never taken from the
evaluation set (:func:`near_evaluation_prompts` checks it with the training
data's near-duplicate measure). ``sets.json`` names sets of candidate ids
(``{"name": ["aom-0", "tsl-1"]}``) that ``--fewshot NAME`` selects.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

from txrobot.shared.locations import DEFAULT_LOCATIONS

from ..exceptions import InvalidResponse
from ..parsing import Environment, check_response, parse_response
from ..prompts import FewShotExample
from ..vocabulary import Response
from .exceptions import PoolError, UnknownSet

if TYPE_CHECKING:
    from ..training.dataset import Match

__all__ = [
    "POOL_FILE",
    "SETS_FILE",
    "Candidate",
    "examples_for",
    "load_pool",
    "named_sets",
    "near_evaluation_prompts",
    "resolve_fewshot",
]

POOL_FILE = "pool.jsonl"
SETS_FILE = "sets.json"
_KEYS = {"id", "category", "subcategory", "request", "label"}


@dataclass(frozen=True)
class Candidate:
    """One candidate example of the pool."""

    id: str
    """Short id, e.g. ``aom-0`` (Abstraction of Movement, its first subcategory)."""
    category: str
    """The evaluation category it is written for."""
    subcategory: str
    """The subcategory it is written for."""
    request: str
    """What the user says."""
    label: Response
    """The answer in the vocabulary."""

    @property
    def name(self) -> str:
        """The thesis' name: the category and its subcategory's index, e.g. "Abstraction of Movement 0"."""
        same = [c.id for c in load_pool() if c.category == self.category]
        return f"{self.category} {same.index(self.id)}"

    @property
    def example(self) -> FewShotExample:
        """The example as the system prompt shows it (compact JSON)."""
        return FewShotExample(self.request, self.label.model_dump_json(exclude_none=True))


@cache
def load_pool() -> tuple[Candidate, ...]:
    """The packaged candidates in file order; every label parses and runs on the default map."""
    text = resources.files("txrobot.llm.fewshot").joinpath(POOL_FILE).read_text(encoding="utf-8")
    environment = Environment.of(DEFAULT_LOCATIONS)
    pool: list[Candidate] = []
    for number, line in enumerate(text.splitlines(), start=1):
        if line.strip():
            pool.append(_candidate(line, number, environment))
    ids = [c.id for c in pool]
    repeated = sorted({i for i in ids if ids.count(i) > 1})
    if repeated:
        raise PoolError(f"{POOL_FILE}: repeated id(s) {', '.join(repeated)}", id=repeated[0])
    return tuple(pool)


def _candidate(line: str, number: int, environment: Environment) -> Candidate:
    try:
        data = json.loads(line)
    except json.JSONDecodeError as exc:
        raise PoolError(f"{POOL_FILE} line {number}: not JSON ({exc.msg})", line=number) from exc
    if not isinstance(data, dict) or set(data) != _KEYS:
        raise PoolError(f"{POOL_FILE} line {number}: needs exactly the keys {sorted(_KEYS)}", line=number)
    try:
        label = parse_response(json.dumps(data["label"]))
        check_response(label, environment)
    except InvalidResponse as exc:
        raise PoolError(f"{POOL_FILE} line {number} ({data['id']}): {exc.message}", line=number) from exc
    return Candidate(data["id"], data["category"], data["subcategory"], data["request"], label)


def near_evaluation_prompts(threshold: float | None = None) -> list[Match]:
    """Candidates whose request is (nearly) an evaluation prompt: the training data's check, one home."""
    from ..evalset import load_evaluation_set
    from ..training.dataset import NEAR_DUPLICATE, near_duplicates

    prompts = [item.prompt for item in load_evaluation_set()]
    limit = NEAR_DUPLICATE if threshold is None else threshold
    return near_duplicates([c.request for c in load_pool()], prompts, threshold=limit)


def named_sets() -> dict[str, tuple[str, ...]]:
    """The packaged named sets: name -> candidate ids in prompt order."""
    text = resources.files("txrobot.llm.fewshot").joinpath(SETS_FILE).read_text(encoding="utf-8")
    return {name: tuple(ids) for name, ids in json.loads(text).items()}


def resolve_fewshot(spec: str | None) -> tuple[str, ...]:
    """The candidate ids ``spec`` names, in order.

    ``spec`` is empty or ``none`` (no examples), a packaged set's name, a set
    file a search wrote (``best-set.json``: ``{"name": ..., "examples": [ids]}``)
    or comma-separated candidate ids (``aom-0,tsl-1``). Raises :class:`UnknownSet`.
    """
    spec = (spec or "").strip()
    if spec.lower() in ("", "none"):
        return ()
    sets = named_sets()
    if spec in sets:
        return _checked(sets[spec], spec)
    path = Path(spec)
    if path.suffix == ".json" and path.is_file():
        try:
            ids = json.loads(path.read_text(encoding="utf-8"))["examples"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise UnknownSet(f"{spec}: not a few-shot set file ({exc!r})", name=spec) from exc
        return _checked(tuple(ids), spec)
    return _checked(tuple(part.strip() for part in spec.split(",") if part.strip()), spec, sets)


def _checked(ids: tuple[str, ...], spec: str, sets: dict | None = None) -> tuple[str, ...]:
    known = [c.id for c in load_pool()]
    unknown = [i for i in ids if i not in known]
    if unknown:
        names = ", ".join(sorted(sets or named_sets())) or "(none packaged)"
        raise UnknownSet(
            f"unknown few-shot set or example {', '.join(map(repr, unknown))}; sets: {names}; "
            f"examples: {', '.join(known)}; or a best-set.json written by txrobot eval fewshot",
            name=spec,
            known=known,
        )
    return ids


def examples_for(ids: tuple[str, ...] | list[str]) -> tuple[FewShotExample, ...]:
    """The prompt examples of candidate ``ids``, in that order."""
    by_id = {c.id: c for c in load_pool()}
    _checked(tuple(ids), ",".join(ids))
    return tuple(by_id[i].example for i in ids)
