"""The configuration of one evaluation run: which backend, which prompt, which items, where to write."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from ..backends import BACKENDS, ENGINES, GUIDES, default_engine
from ..prompts import PROMPTS

__all__ = ["BACKENDS", "IDENTITY_FIELDS", "LEGACY_IDENTITY", "RunConfig"]


#: The fields that decide what an answer is; a result file only resumes under the same values.
#: ``limit``, ``batch`` and ``output`` are not among them: raising the limit extends a run,
#: and the batch size only changes how fast greedy answers come.
IDENTITY_FIELDS = (
    "backend", "engine", "model", "base_url", "adapter", "guided", "guide", "prompt", "max_tokens",
    "categories", "subcategories", "ids", "fewshot", "retries",
)  # fmt: skip

#: What a result file written before a field existed meant by it (every earlier local run used transformers).
LEGACY_IDENTITY = {"engine": "transformers", "fewshot": [], "retries": 0}


@dataclass(frozen=True)
class RunConfig:
    """One evaluation run over the evaluation set (or a subset of it)."""

    output: Path
    """The JSON result file; rewritten atomically after every batch, resumed if it exists."""
    backend: str = "local"
    """"local" (the embedded model, or ``model``: a GGUF file or HF folder) or "openai" (a server)."""
    engine: str = field(default_factory=default_engine)
    """local: what runs the model, "llamacpp" or "transformers" (default: llamacpp where the binding is
    installed, ``TXROBOT_LLM_ENGINE`` overrides; openai: recorded, unused)."""
    model: str | None = None
    """local: a model folder (default: the embedded SmolLM2-135M); openai: the model name (required)."""
    base_url: str | None = None
    """openai: the server's URL, e.g. http://127.0.0.1:8000/v1 (required); local: unused."""
    adapter: str | None = None
    """local: a LoRA adapter folder applied on top of the model."""
    guided: bool = True
    """Constrain generation to the vocabulary's JSON schema (openai: sent as ``response_format``)."""
    guide: str = "xgrammar"
    """local, when guided: the guided-generation library (xgrammar, llguidance, outlines_core); xgrammar by
    default because outlines_core's index of this schema took over 20 GB of memory here."""
    prompt: str = "default"
    """The system prompt variant (:data:`~txrobot.llm.PROMPTS`)."""
    categories: tuple[str, ...] = ()
    """Only items of these top-level categories (empty: every category)."""
    subcategories: tuple[str, ...] = ()
    """Only items of these subcategories (empty: every subcategory)."""
    ids: tuple[str, ...] = ()
    """Only these item ids (empty: every id)."""
    limit: int | None = None
    """At most this many items of the selection, in the set's order (None: all)."""
    max_tokens: int = 192
    """Token limit per answer; a longer answer is cut and usually does not parse."""
    batch: int = 8
    """Prompts sent to the backend per call (the local backend decodes them together)."""
    evalset: Path | None = None
    """A JSONL evaluation set in the packaged set's format (None: the packaged 133-item set)."""
    fewshot: tuple[str, ...] = ()
    """Few-shot candidate ids (``llm/fewshot/pool.jsonl``) appended to the system prompt, in order."""
    retries: int = 0
    """Self-correction (0..3): an answer that does not parse or fails the environment checks is asked
    again with the reason, up to this many times, through the LLM service's correction turn."""

    def __post_init__(self) -> None:
        _check(self.backend in BACKENDS, "backend", self.backend, f"one of {', '.join(BACKENDS)}")
        _check(self.prompt in PROMPTS, "prompt", self.prompt, f"one of {', '.join(PROMPTS)}")
        _check(self.guide in GUIDES, "guide", self.guide, f"one of {', '.join(GUIDES)}")
        _check(self.engine in ENGINES, "engine", self.engine, f"one of {', '.join(ENGINES)}")
        _check(1 <= self.max_tokens <= 4096, "max_tokens", self.max_tokens, "within 1..4096")
        _check(1 <= self.batch <= 256, "batch", self.batch, "within 1..256")
        _check(self.limit is None or self.limit >= 1, "limit", self.limit, "at least 1")
        _check(0 <= self.retries <= 3, "retries", self.retries, "within 0..3")
        if self.fewshot:
            from ..fewshot.pool import examples_for  # lazy: the few-shot search imports the runner

            examples_for(self.fewshot)  # an unknown id raises UnknownSet here, before a model loads
        if self.backend == "openai":
            _check(bool(self.model), "model", self.model, "a model name for the openai backend")
            _check(bool(self.base_url), "base_url", self.base_url, "a URL for the openai backend")

    def identity(self) -> dict[str, Any]:
        """The fields that must match to resume a result file, as JSON data."""
        data = self.to_json()
        return {name: data[name] for name in IDENTITY_FIELDS}

    def to_json(self) -> dict[str, Any]:
        """Every field as JSON data (what the result file records)."""
        data = {name: _jsonable(value) for name, value in asdict(self).items()}
        if not self.guided:
            data["guide"] = None  # no library runs, so unguided runs match whatever --guide said
        return data

    @property
    def label(self) -> str:
        """A short name for reports: model, prompt, guided or not."""
        model = Path(self.model).name if self.backend == "local" and self.model else self.model
        name = model or "SmolLM2-135M"
        if self.adapter:
            name += f"+{Path(self.adapter).name}"
        shots = f" +{len(self.fewshot)}-shot" if self.fewshot else ""
        retries = f" +{self.retries} retr{'y' if self.retries == 1 else 'ies'}" if self.retries else ""
        return f"{name} {self.prompt}{shots} {self.guide if self.guided else 'unguided'}{retries}"


def _check(ok: bool, field: str, value: object, expected: str) -> None:
    if not ok:
        raise ValueError(f"{field} must be {expected}, got {value!r}")


def _jsonable(value: Any) -> Any:
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, tuple):
        return list(value)
    return value
