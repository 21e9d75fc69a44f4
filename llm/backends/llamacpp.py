"""The local backend on llama.cpp: the GGUF model in process through the ``llama_cpp`` binding.

The same prompts, guide and sampling as the transformers engine
(:class:`~txrobot.llm.backends.LocalBackend`), several times faster on a CPU:

* the chat template comes from the GGUF and is rendered as transformers
  renders it; prefix and rest are tokenized apart, as there;
* a LoRA adapter is merged into the weights and written as a GGUF once
  (``_merge.py``, cached by the adapter's hash);
* the system prompt's keys and values stay in sequence 0 of the KV cache and
  are saved to disk (keyed by the model and the prompt's tokens), so a
  restart restores them instead of evaluating ~2,400 tokens;
* the answers of one call that share the prefix decode together, one
  ``llama_decode`` per step, each in its own sequence;
* with a schema, llguidance masks the logits with the compact-whitespace
  regex the transformers engine gives xgrammar; greedy is the argmax, a
  temperature samples the softmax with a seeded generator;
* :meth:`~LlamaCppBackend.aclose` stops a running warm-up or generation within
  one graph node (llama.cpp's abort callback) instead of waiting for it.

Importing this module loads neither torch nor transformers.
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import os
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import BackendError
from ._chat import render_prompt
from ._offload import ThreadedBackend, offload
from ._results import Generation, RunStats
from .base import GenerationRequest, Message
from .local_config import LocalModelConfig

__all__ = ["LlamaCppBackend", "cache_dir_for"]

#: Bumped when the prefix state's meaning changes (file names carry it).
_STATE_VERSION = 1
#: Tokens of a prompt evaluated per llama_decode call (so the thread tuner can time chunks).
_PROMPT_CHUNK = 256
#: Seconds aclose waits for a running call to stop (an aborted decode ends within milliseconds;
#: only an adapter merge, on a cold cache, runs on to its end).
_CLOSE_WAIT = 2.0


class LlamaCppBackend(ThreadedBackend):
    """Generates with llama.cpp; loads the model on first use (or :meth:`load`)."""

    def __init__(self, config: LocalModelConfig | None = None) -> None:
        self.config = config or LocalModelConfig()
        self._engine: Any = None
        self._guides: Any = None
        self._renderer: Any = None
        self._eos: list[int] = []
        self._model_key = ""
        self._prefix_ids: list[int] | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._rng = np.random.default_rng(self.config.seed)
        self.model_path: Path | None = None
        """The GGUF file llama.cpp runs (the merged one when an adapter is set)."""
        self.prefix_stats = {"memory": 0, "disk": 0, "computed": 0}
        """How each prefix lookup was answered."""
        self.last_run = RunStats()
        """Statistics of the most recent generation."""
        self.load_seconds: dict[str, float] = {}
        """Where the load went: merge, model, vocabulary."""

    @property
    def loaded(self) -> bool:
        return self._engine is not None

    @property
    def engine(self) -> Any:
        """The :class:`~._llama.LlamaEngine` (loads the model if needed)."""
        self._ensure_loaded()
        return self._engine

    async def load(self) -> None:
        """Load the model now, in a worker thread."""

        def load() -> None:
            with self._locked():
                self._ensure_loaded()

        await offload(load)

    async def warm(self, messages: Sequence[Message], schema: dict[str, Any] | None = None) -> None:
        """Load, compute (or restore) the prefix of ``messages`` and compile the guide for ``schema``."""
        await offload(lambda: self.prepare(messages, schema))

    def prepare(self, messages: Sequence[Message], schema: dict[str, Any] | None = None) -> None:
        """Blocking :meth:`warm`."""
        with self._locked():
            self._ensure_loaded()
            prefix, _ = self._split(messages)
            self._ensure_prefix(prefix)
            if schema is not None and self._guide_name(True) is not None:
                self._guides.matcher(schema, self.config.whitespace)

    def generate(
        self,
        requests: Sequence[GenerationRequest],
        *,
        max_tokens: int = 512,
        schema: dict[str, Any] | None = None,
        guide: str | bool | None = True,
        on_finished: Callable[[int], None] | None = None,
    ) -> list[Generation]:
        """Answers for ``requests`` in order (blocking; one call at a time); as ``LocalBackend.generate``."""
        if max_tokens < 1:
            raise ValueError(f"max_tokens must be at least 1, got {max_tokens}")
        if not requests:
            return []
        with self._locked():
            self._ensure_loaded()
            self.last_run = RunStats()
            try:
                return self._generate_locked(requests, max_tokens, schema, guide, on_finished)
            except (RuntimeError, ValueError, OSError) as exc:
                raise BackendError(f"local generation failed: {exc}", kind="generation") from exc

    def tokenize_prompt(self, messages: Sequence[Message]) -> tuple[list[int], list[int]]:
        """The token ids of the rendered prompt: the reusable prefix and the rest."""
        self._ensure_loaded()
        prefix, rest = self._split(messages)
        return self._encode(prefix), self._encode(rest)

    @contextlib.contextmanager
    def _locked(self) -> Iterator[None]:
        """The one call at a time; a call that :meth:`aclose` stopped releases the model as it ends."""
        with self._lock:
            try:
                yield
            finally:
                if self._stop.is_set():
                    self._release()

    def _release(self) -> None:
        if self._engine is not None:
            self._engine.close()
            self._engine = None
            self._prefix_ids = None
        self._stop.clear()

    # generation

    def _generate_locked(
        self,
        requests: Sequence[GenerationRequest],
        max_tokens: int,
        schema: Any,
        guide: Any,
        on_finished: Callable[[int], None] | None,
    ) -> list[Generation]:
        results: list[Generation | None] = [None] * len(requests)
        groups: dict[str, list[tuple[int, list[int], float]]] = {}
        for index, request in enumerate(requests):
            prefix, rest = self._split(request.messages)
            suffix = self._encode(rest) or [self._eos[0]]
            groups.setdefault(prefix, []).append((index, suffix, request.temperature))
        name = self._guide_name(guide) if schema is not None else None
        for prefix, members in groups.items():
            prefix_ids = self._ensure_prefix(prefix)
            for chunk in self._chunks(len(prefix_ids), members, max_tokens):
                done = None if on_finished is None else (lambda row, c=chunk: on_finished(c[row][0]))
                outputs = self._decode_chunk(
                    len(prefix_ids), chunk, max_tokens, schema if name else None, done
                )
                for (index, _, _), output in zip(chunk, outputs, strict=True):
                    results[index] = output
        return [result for result in results if result is not None]

    def _chunks(
        self, prefix_len: int, members: list[tuple[int, list[int], float]], max_tokens: int
    ) -> list[list[tuple[int, list[int], float]]]:
        """Members split so each chunk has at most ``max_batch`` rows and fits the context."""
        room = self._engine.n_ctx - prefix_len
        chunks: list[list[tuple[int, list[int], float]]] = [[]]
        used = 0
        for member in members:
            need = len(member[1]) + max_tokens
            if need > room:
                raise BackendError(
                    f"a {prefix_len + need}-token answer does not fit the {self._engine.n_ctx}-token "
                    "context (raise LocalModelConfig.context)",
                    kind="generation",
                )
            if chunks[-1] and (
                len(chunks[-1]) >= min(self.config.max_batch, self._engine.n_seq) or used + need > room
            ):
                chunks.append([])
                used = 0
            chunks[-1].append(member)
            used += need
        return chunks

    def _decode_chunk(
        self,
        prefix_len: int,
        chunk: list[tuple[int, list[int], float]],
        max_tokens: int,
        schema: Any,
        on_finished: Callable[[int], None] | None,
    ) -> list[Generation]:
        from ._llama import BatchEntry

        engine, stats = self._engine, self.last_run
        started = time.perf_counter()
        matchers = [self._guides.matcher(schema, self.config.whitespace) for _ in chunk] if schema else None
        stats.guide_seconds += time.perf_counter() - started
        started = time.perf_counter()
        rows = len(chunk)
        generated: list[list[int]] = [[] for _ in chunk]
        finished = [False] * rows
        positions = [prefix_len + len(suffix) for _, suffix, _ in chunk]
        try:
            entries = []
            for row, (_, suffix, _) in enumerate(chunk):
                engine.copy_prefix(row + 1)
                entries.extend(
                    BatchEntry(token, prefix_len + i, row + 1, i == len(suffix) - 1)
                    for i, token in enumerate(suffix)
                )
            logits = engine.step(entries, prompt=True)
            active = list(range(rows))
            eos = set(self._eos)
            for step in range(max_tokens):
                if matchers is not None:
                    allowed = self._guides.masks([matchers[r] for r in active])
                    logits[~allowed] = -np.inf
                chosen = self._sample(logits, [chunk[r][2] for r in active])
                still = []
                for r, token in zip(active, chosen, strict=True):
                    if token in eos:
                        finished[r] = True
                    else:
                        generated[r].append(token)
                        if matchers is not None:
                            matchers[r].consume_token(token)
                            # the guide allows only end-of-sequence next: that is the next token
                            finished[r] = matchers[r].is_stopped() and step < max_tokens - 1
                    if finished[r]:
                        if on_finished is not None:
                            on_finished(r)
                    else:
                        still.append(r)
                active = still
                if not active or step == max_tokens - 1:
                    break  # no forward pass for a token nobody will read
                logits = engine.step(
                    [BatchEntry(generated[r][-1], positions[r] + step, r + 1, True) for r in active]
                )
                stats.steps += 1
        finally:
            for row in range(rows):
                engine.drop(row + 1)
        stats.decode_seconds += time.perf_counter() - started
        stats.batches.append(rows)
        stats.new_tokens += sum(len(tokens) for tokens in generated)
        return [
            Generation(engine.detokenize(tokens), len(tokens), done)
            for tokens, done in zip(generated, finished, strict=True)
        ]

    def _sample(self, logits: np.ndarray, temperatures: list[float]) -> list[int]:
        chosen = logits.argmax(axis=1).tolist()
        for row, temperature in enumerate(temperatures):
            if temperature > 0:
                scaled = logits[row].astype(np.float64) / temperature
                scaled -= scaled.max()
                weights = np.exp(scaled)
                cdf = np.cumsum(weights)
                if np.isfinite(cdf[-1]) and cdf[-1] > 0:
                    pick = int(np.searchsorted(cdf, self._rng.random() * cdf[-1], side="right"))
                    chosen[row] = min(pick, len(cdf) - 1)
        return chosen

    def _guide_name(self, guide: Any) -> str | None:
        return self.config.guide if guide is True else (guide or None)

    # prompts and the prefix

    def _split(self, messages: Sequence[Message]) -> tuple[str, str]:
        rendered = render_prompt(self._renderer, messages)
        return rendered.prefix, rendered.rest

    def _encode(self, text: str) -> list[int]:
        return self._engine.tokenize(text) if text else []

    def _ensure_prefix(self, text: str) -> list[int]:
        """Sequence 0 holds ``text``'s keys and values: kept, restored from disk or computed."""
        from ._llama import PREFIX_SEQ, BatchEntry

        ids = self._encode(text)
        if ids == self._prefix_ids:
            self.prefix_stats["memory"] += 1
            return ids
        started = time.perf_counter()
        engine = self._engine
        path = self._state_path(ids)
        restored = False
        if path is not None and path.is_file():
            self._prefix_ids = None  # a failed restore leaves sequence 0 empty
            restored = engine.load_prefix(path, ids)
        if restored:
            self.prefix_stats["disk"] += 1
            with contextlib.suppress(OSError):  # most recently used first when pruning
                os.utime(path)
        else:
            old = self._prefix_ids or []
            common = 0
            while common < min(len(old), len(ids)) and old[common] == ids[common]:
                common += 1
            self._prefix_ids = None
            engine.drop(PREFIX_SEQ, common)
            for start in range(common, len(ids), _PROMPT_CHUNK):
                chunk = ids[start : start + _PROMPT_CHUNK]
                engine.step([BatchEntry(t, start + i, PREFIX_SEQ) for i, t in enumerate(chunk)], prompt=True)
            self.prefix_stats["computed"] += 1
            if path is not None:
                self._save_prefix(path, ids)
        self._prefix_ids = ids
        self.last_run.prefix_seconds += time.perf_counter() - started
        return ids

    def _state_path(self, ids: list[int]) -> Path | None:
        if not ids or self.config.prefix_cache_size == 0:
            return None
        digest = hashlib.sha256(self._model_key.encode())
        digest.update(np.asarray(ids, dtype=np.int32).tobytes())
        return self._cache_dir() / f"prefix-v{_STATE_VERSION}-{digest.hexdigest()[:24]}.state"

    def _save_prefix(self, path: Path, ids: list[int]) -> None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".part")
            os.close(handle)
            try:
                self._engine.save_prefix(Path(temporary), ids)
                os.chmod(temporary, 0o644)
                os.replace(temporary, path)
            finally:
                Path(temporary).unlink(missing_ok=True)
        except OSError:
            return  # a read-only cache folder only costs the next start its warm-up
        states = sorted(path.parent.glob("prefix-v*.state"), key=lambda p: p.stat().st_mtime, reverse=True)
        for old in states[self.config.prefix_cache_size :]:
            old.unlink(missing_ok=True)

    def _cache_dir(self) -> Path:
        return cache_dir_for(self.config)

    # loading

    def _ensure_loaded(self) -> None:
        if self._engine is not None:
            return
        from ._llama import LlamaEngine, ThreadTuner
        from ._llama_guide import LlamaGuides
        from ._template import TemplateRenderer

        config = self.config
        path = self._model_file()
        started = time.perf_counter()
        threads = config.threads or min(4, os.cpu_count() or 1)
        if self._stop.is_set():  # closed while the adapter merged
            raise BackendError("loading stopped: the backend is closing", kind="stopped")
        try:
            engine = LlamaEngine(
                path,
                n_ctx=config.context,
                n_seq=config.max_batch,
                threads=threads,
                flash_attn=config.flash_attn,
                kv_type=config.kv_type,
                should_stop=self._stop.is_set,
            )
        except ValueError as exc:
            raise BackendError(str(exc), kind="load") from exc
        if config.threads is None and threads > 1:
            engine.tuner = ThreadTuner((1, threads))  # unset: whichever is faster on this CPU now
            engine.batch_tuner = ThreadTuner((1, threads), samples=1, every=8)
            engine.set_threads(1)  # until a probe shows that more are faster
        self.load_seconds["model"] = time.perf_counter() - started
        im_end = engine.token_id("<|im_end|>")
        self._eos = sorted({engine.eos, *([im_end] if im_end is not None else [])})
        self._renderer = TemplateRenderer(engine.chat_template())
        self._guides = LlamaGuides(engine.vocab, engine.n_vocab, self._eos)
        merged = config.adapter is not None
        self._model_key = f"{_file_key(path, merged)}|kv-{config.kv_type}|fa-{config.flash_attn}"
        self.model_path = path
        self._engine = engine

    def _model_file(self) -> Path:
        config = self.config
        if config.gguf_file is None:
            raise BackendError(
                f"the llamacpp engine runs GGUF files only; {config.model_dir} is a Hugging Face folder "
                "(use engine='transformers')",
                kind="load",
            )
        base = config.model_dir / config.gguf_file
        if not base.is_file():
            raise BackendError(f"model file {base} does not exist (run scripts/fetch-model.sh)", kind="load")
        if config.adapter is None:
            return base
        if not (config.adapter / "adapter_config.json").is_file():
            raise BackendError(
                f"{config.adapter} is not a LoRA adapter folder (no adapter_config.json)", kind="load"
            )
        from ._merge import merged_model

        started = time.perf_counter()
        try:
            merged = merged_model(base, config.adapter, self._cache_dir(), config.merge_type)
        except (OSError, ValueError, KeyError) as exc:
            raise BackendError(f"cannot merge the adapter {config.adapter}: {exc}", kind="load") from exc
        self.load_seconds["merge"] = time.perf_counter() - started
        return merged

    async def aclose(self) -> None:
        """Stop a running call and free the model (a later call loads it again).

        The running call ends with a BackendError (kind ``stopped``) within one graph node; if it
        does not let go of the model within ``_CLOSE_WAIT`` seconds (an adapter merge), this
        returns anyway and that call frees the model when it ends.
        """
        self._stop.set()
        deadline = time.monotonic() + _CLOSE_WAIT
        while not self._lock.acquire(blocking=False):  # polled: the event loop must not block
            if time.monotonic() > deadline:
                return
            await asyncio.sleep(0.01)
        try:
            self._release()
        finally:
            self._lock.release()


def cache_dir_for(config: LocalModelConfig) -> Path:
    """Where merged models and prefix states go (see ``LocalModelConfig.cache_dir``)."""
    if config.cache_dir is not None:
        return config.cache_dir
    chosen = os.environ.get("TXROBOT_LLM_CACHE")
    if chosen:
        return Path(chosen)
    beside = config.model_dir / ".cache"
    if os.access(beside if beside.is_dir() else config.model_dir, os.W_OK):
        return beside
    return Path(os.environ.get("TXROBOT_STATE_DIR") or ".state") / "llm-cache"


def _file_key(path: Path, content_addressed: bool = False) -> str:
    """What identifies the model file's contents: a merged file's name carries the hash of what it
    was made from, and its modification time changes on every use (the merge cache's LRU), so it
    must not be in the key (it was: every start computed the prefix again)."""
    stat = path.stat()
    if content_addressed:
        return f"{path.name}|{stat.st_size}"
    return f"{path.resolve()}|{stat.st_size}|{stat.st_mtime_ns}"


def warm_default() -> str:
    """Merge the embedded model's adapter and save the default system prompt's prefix (what
    ``txrobot up`` and ``txrobot eval`` start with), so their first start is warm too."""
    from txrobot.shared.locations import DEFAULT_LOCATIONS

    from ..choices import ChoiceSettings, chat_for
    from ..parsing import Environment
    from ..vocabulary import response_schema
    from .factory import make_backend

    started = time.perf_counter()
    backend = make_backend("local", engine="llamacpp")
    # Run as ``python -m``, this module is __main__: compare with the class the factory imported.
    from txrobot.llm.backends.llamacpp import LlamaCppBackend as _Engine

    assert isinstance(backend, _Engine), type(backend)
    environment = Environment.of(DEFAULT_LOCATIONS)
    messages = chat_for("hello", environment, ChoiceSettings())
    backend.prepare(messages, response_schema(bounded=True, locations=environment.locations))
    return (
        f"llamacpp engine warm in {time.perf_counter() - started:.1f} s: {backend.model_path} "
        f"(prefix {backend.prefix_stats}, cache {cache_dir_for(backend.config)})"
    )


if __name__ == "__main__":
    print(warm_default())
