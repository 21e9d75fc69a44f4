"""The local backend: a Hugging Face transformers model in this process.

The embedded default is SmolLM2-135M-Instruct (GGUF, de-quantised to float32
on load). With a schema, outlines masks the vocabulary at every step so the
answer always parses. Requests that share a system prompt reuse its computed
prefix and are decoded together in one batch; the model runs in a worker
thread, one batch at a time.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from ..exceptions import BackendError
from ._chat import render_prompt
from ._decoding import Row, decode, prefill
from ._guides import GuideCache
from ._loading import load_model
from ._offload import ThreadedBackend
from ._offload import offload as _offload
from ._prefixes import PrefixCache
from ._results import Generation, RunStats
from .base import GenerationRequest
from .local_config import LocalModelConfig

__all__ = ["Generation", "LocalBackend", "RunStats"]


class LocalBackend(ThreadedBackend):
    """Generates with a local model; loads it on first use (or :meth:`load`)."""

    def __init__(self, config: LocalModelConfig | None = None) -> None:
        self.config = config or LocalModelConfig()
        self._model: Any = None
        self._tokenizer: Any = None
        self._guides: GuideCache | None = None
        self._prefixes = PrefixCache(self.config.prefix_cache_size)
        self._lock = threading.Lock()
        self._generator: Any = None
        self.last_run = RunStats()
        """Statistics of the most recent generation."""

    @property
    def loaded(self) -> bool:
        """Whether the model is in memory."""
        return self._model is not None

    @property
    def tokenizer(self) -> Any:
        """The tokenizer (loads the model if needed)."""
        self._ensure_loaded()
        return self._tokenizer

    @property
    def prefixes(self) -> PrefixCache:
        """The cache of computed system-prompt prefixes."""
        return self._prefixes

    async def load(self) -> None:
        """Load the model now, in a worker thread."""
        await _offload(self._ensure_loaded)

    def generate(
        self,
        requests: Sequence[GenerationRequest],
        *,
        max_tokens: int = 512,
        schema: dict[str, Any] | None = None,
        guide: str | bool | None = True,
        on_finished: Callable[[int], None] | None = None,
    ) -> list[Generation]:
        """Answers for ``requests`` in order (blocking; one call at a time).

        ``guide`` True uses the configured guide when a schema is given, None
        or False generates unconstrained, a name picks that guide.
        ``on_finished(index)`` is called as the answer to ``requests[index]``
        ends with an end-of-sequence token.
        """
        if max_tokens < 1:
            raise ValueError(f"max_tokens must be at least 1, got {max_tokens}")
        if not requests:
            return []
        with self._lock:
            self._ensure_loaded()
            self.last_run = RunStats()
            try:
                return self._generate_locked(requests, max_tokens, schema, guide, on_finished)
            except (RuntimeError, ValueError) as exc:
                raise BackendError(f"local generation failed: {exc}", kind="generation") from exc

    def _generate_locked(
        self,
        requests: Sequence[GenerationRequest],
        max_tokens: int,
        schema: Any,
        guide: Any,
        on_finished: Callable[[int], None] | None,
    ) -> list[Generation]:
        results: list[Generation | None] = [None] * len(requests)
        for prefix, members in _group_by_prefix(self._tokenizer, requests).items():
            for start in range(0, len(members), self.config.max_batch):
                chunk = members[start : start + self.config.max_batch]
                done = None if on_finished is None else (lambda row, c=chunk: on_finished(c[row][0]))
                outputs = self._decode_chunk(prefix, chunk, max_tokens, schema, guide, done)
                for (index, _, _), output in zip(chunk, outputs, strict=True):
                    results[index] = output
        return [result for result in results if result is not None]

    def _decode_chunk(
        self,
        prefix: str,
        chunk: list[tuple[int, str, float]],
        max_tokens: int,
        schema: Any,
        guide: Any,
        on_finished: Callable[[int], None] | None,
    ) -> list[Generation]:
        stats = self.last_run
        started = time.perf_counter()
        prefix_ids, cache = self._prefixes.get(prefix, self._compute_prefix)
        stats.prefix_seconds += time.perf_counter() - started
        processor = self._processor(schema, guide)
        rows = [Row(suffix=self._encode(rest) or [self._eos_ids()[0]], temperature=t) for _, rest, t in chunk]
        started = time.perf_counter()
        result = decode(
            self._model,
            prefix_len=len(prefix_ids),
            prefix_cache=cache,
            rows=rows,
            max_new_tokens=max_tokens,
            eos_ids=set(self._eos_ids()),
            processor=processor,
            generator=self._generator,
            on_finished=on_finished,
        )
        stats.decode_seconds += time.perf_counter() - started
        stats.steps += result.steps
        stats.batches.append(len(rows))
        stats.new_tokens += sum(len(tokens) for tokens in result.tokens)
        return [
            Generation(self._tokenizer.decode(tokens, skip_special_tokens=True), len(tokens), finished)
            for tokens, finished in zip(result.tokens, result.finished, strict=True)
        ]

    def _processor(self, schema: Any, guide: Any) -> Any:
        name = self.config.guide if guide is True else (guide or None)
        if schema is None or name is None:
            return None
        assert self._guides is not None
        started = time.perf_counter()
        processor = self._guides.processor(name, schema, self.config.whitespace)
        self.last_run.guide_seconds += time.perf_counter() - started
        return processor

    def _compute_prefix(self, text: str) -> tuple[list[int], Any]:
        ids = self._encode(text)
        return ids, prefill(self._model, ids)

    def _encode(self, text: str) -> list[int]:
        return list(self._tokenizer(text, add_special_tokens=False)["input_ids"]) if text else []

    def _eos_ids(self) -> list[int]:
        ids = self._tokenizer.eos_token_id
        ids = ids if isinstance(ids, list) else [ids]
        im_end = self._tokenizer.convert_tokens_to_ids("<|im_end|>")
        extra = [im_end] if isinstance(im_end, int) and im_end != self._tokenizer.unk_token_id else []
        return sorted({*ids, *extra} - {None})

    def _ensure_loaded(self) -> None:
        if self._model is not None:
            return
        import torch

        model, tokenizer = load_model(self.config)
        self._guides = GuideCache(model, tokenizer)
        self._generator = torch.Generator().manual_seed(self.config.seed)
        self._model, self._tokenizer = model, tokenizer


def _group_by_prefix(
    tokenizer: Any, requests: Sequence[GenerationRequest]
) -> dict[str, list[tuple[int, str, float]]]:
    groups: dict[str, list[tuple[int, str, float]]] = {}
    for index, request in enumerate(requests):
        rendered = render_prompt(tokenizer, request.messages)
        groups.setdefault(rendered.prefix, []).append((index, rendered.rest, request.temperature))
    return groups
