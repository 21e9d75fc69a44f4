"""A thin layer over llama.cpp's C API (the ``llama_cpp`` binding): one model, one context.

Sequence 0 holds the shared prompt prefix (the system prompt's keys and
values); each answer decodes in its own sequence 1..n, which starts as a copy
of sequence 0 (in llama.cpp's unified KV cache a copy shares the cells, it
copies nothing) and is removed when the answer ends. Several sequences are
decoded in one ``llama_decode`` call per step.

A stop (``should_stop``, e.g. the backend closing) ends a decode within one
graph node: llama.cpp's abort callback asks it between the nodes of a long
call (a prompt of many tokens), and every call asks it first.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import BackendError

__all__ = ["BatchEntry", "LlamaEngine", "ThreadTuner"]

PREFIX_SEQ = 0
#: Calls of more tokens than this may be aborted midway; shorter ones (decoding steps, ~20 ms) are
#: checked before they start, which saves ~600 Python callbacks a step (~1.5 % of its time).
_ABORTABLE_TOKENS = 16
#: llama_decode's status when the abort callback stopped it.
_ABORTED = 2


@dataclass(frozen=True)
class BatchEntry:
    """One token to evaluate: its id, position, sequence and whether its logits are wanted."""

    token: int
    pos: int
    seq: int
    logits: bool = False


class ThreadTuner:
    """Picks the faster of a few thread counts by timing decoding steps, and checks again now and then.

    On a CPU shared with other jobs, llama.cpp's threads wait for each other at
    every operation: two threads on two busy cores decoded 20-100x slower than
    one here (one step took 8 s instead of 0.08 s), while on an idle machine two
    are ~1.5x faster than one. So a count above one is only tried while the
    load average says its cores are free (``gate``), and the fewest threads are
    used until a probe shows more are faster.
    """

    def __init__(
        self,
        candidates: Sequence[int],
        *,
        samples: int = 3,
        every: int = 128,
        gate: Callable[[int], bool] | None = None,
    ) -> None:
        self.candidates = sorted(set(candidates))
        self.samples, self.every = samples, every
        self.gate = gate or cores_free
        self.current = self.candidates[0]
        self._times: dict[int, list[float]] = {c: [] for c in self.candidates}
        self._since = 0
        self._wait = every

    def choose(self) -> int:
        """The thread count for the next step."""
        for candidate in self.candidates:
            times = self._times[candidate]
            if len(times) < self.samples:
                if candidate == self.candidates[0] or self.gate(candidate):
                    return candidate
                times.extend([math.inf] * (self.samples - len(times)))  # busy CPU: not now
                self._settle()
        return self.current

    def record(self, threads: int, seconds: float) -> None:
        times = self._times[threads]
        if len(times) < self.samples:
            times.append(seconds)
            done = [sorted(t)[len(t) // 2] for t in self._times.values() if len(t) >= self.samples]
            if done and seconds > 2 * min(done):
                times.extend([seconds] * (self.samples - len(times)))  # clearly slower: stop probing it
            self._settle()
            return
        self._since += 1
        if self._since >= self._wait and len(self.candidates) > 1:
            self._times = {c: [] for c in self.candidates}  # probe again (less often while nothing changes)

    def _settle(self) -> None:
        if all(len(t) >= self.samples for t in self._times.values()):
            best = min(self.candidates, key=lambda c: sorted(self._times[c])[self.samples // 2])
            self._wait = min(self._wait * 2, 64 * self.every) if best == self.current else self.every
            self.current, self._since = best, 0


def cores_free(threads: int) -> bool:
    """Whether ``threads`` cores look free: the 1-minute load average (this process's one running
    thread included) leaves room for ``threads - 1`` more."""
    try:
        load = os.getloadavg()[0]
    except OSError:
        return True
    return load <= (os.cpu_count() or 1) - threads + 1.0


class LlamaEngine:
    """A llama.cpp model and context with ``n_seq`` sequences (blocking, not thread-safe)."""

    def __init__(
        self,
        path: Path,
        *,
        n_ctx: int,
        n_seq: int,
        threads: int,
        n_batch: int = 512,
        flash_attn: bool = False,
        kv_type: str = "f16",
        should_stop: Callable[[], bool] | None = None,
    ) -> None:
        import llama_cpp

        logging.getLogger("llama-cpp-python").setLevel(logging.ERROR)  # the binding prints C logs otherwise
        self._lib = llama_cpp
        llama_cpp.llama_backend_init()
        model_params = llama_cpp.llama_model_default_params()
        self.model = llama_cpp.llama_model_load_from_file(str(path).encode(), model_params)
        if not self.model:
            raise ValueError(f"llama.cpp cannot load {path}")
        self.vocab = llama_cpp.llama_model_get_vocab(self.model)
        self.n_vocab = llama_cpp.llama_vocab_n_tokens(self.vocab)
        params = llama_cpp.llama_context_default_params()
        params.n_ctx = n_ctx
        params.n_batch = n_batch
        params.n_ubatch = n_batch
        params.n_seq_max = n_seq + 1
        params.n_threads = threads
        params.n_threads_batch = threads
        params.kv_unified = True
        kv = {
            "f32": llama_cpp.GGML_TYPE_F32,
            "f16": llama_cpp.GGML_TYPE_F16,
            "q8_0": llama_cpp.GGML_TYPE_Q8_0,
        }
        params.type_k = params.type_v = kv[kv_type]
        params.no_perf = True
        params.flash_attn_type = (
            llama_cpp.LLAMA_FLASH_ATTN_TYPE_ENABLED
            if flash_attn
            else llama_cpp.LLAMA_FLASH_ATTN_TYPE_DISABLED
        )
        self.ctx = llama_cpp.llama_init_from_model(self.model, params)
        if not self.ctx:
            llama_cpp.llama_model_free(self.model)
            raise ValueError(f"llama.cpp cannot create a context of {n_ctx} tokens for {path}")
        self.n_ctx = llama_cpp.llama_n_ctx(self.ctx)
        self.n_batch = n_batch
        self.n_seq = n_seq
        self.memory = llama_cpp.llama_get_memory(self.ctx)
        self._batch = llama_cpp.llama_batch_init(n_batch, 0, 1)
        self._pieces: list[bytes] | None = None
        self.threads = threads
        self.tuner: ThreadTuner | None = None
        """Picks the thread count of decoding steps (None: always ``threads``)."""
        self.batch_tuner: ThreadTuner | None = None
        """Picks the thread count of prompt chunks (None: always ``threads``)."""
        self.should_stop = should_stop or (lambda: False)
        """Asked before each decode and between the graph nodes of a long one: True aborts it."""
        # C keeps only the pointer: the ctypes object must live as long as the context
        self._abort = llama_cpp.ggml_abort_callback(lambda _data: bool(self.should_stop()))
        self._no_abort = ctypes.cast(None, llama_cpp.ggml_abort_callback)
        self._abortable = False

    def set_threads(self, threads: int) -> None:
        if threads != self.threads:
            self._lib.llama_set_n_threads(self.ctx, threads, threads)
            self.threads = threads

    def step(self, entries: Sequence[BatchEntry], *, prompt: bool = False) -> np.ndarray:
        """:meth:`decode` of one decoding step (or prompt chunk) at the thread count its tuner picks."""
        tuner = self.batch_tuner if prompt else self.tuner
        if tuner is None:
            return self.decode(entries)
        threads = tuner.choose()
        self.set_threads(threads)
        started = time.perf_counter()
        try:
            return self.decode(entries)
        finally:
            tuner.record(threads, time.perf_counter() - started)

    # tokens

    def tokenize(self, text: str) -> list[int]:
        """Token ids of ``text``; special tokens (``<|im_start|>``) are parsed, none is added."""
        data = text.encode("utf-8")
        capacity = len(data) + 8
        buffer = (self._lib.llama_token * capacity)()
        count = self._lib.llama_tokenize(self.vocab, data, len(data), buffer, capacity, False, True)
        if count < 0:
            raise ValueError(f"cannot tokenize {len(data)} bytes")
        return list(buffer[:count])

    def pieces(self) -> list[bytes]:
        """Every token's text as bytes (control tokens: empty), indexed by id."""
        if self._pieces is None:
            buffer = ctypes.create_string_buffer(256)
            pieces = []
            for token in range(self.n_vocab):
                n = self._lib.llama_token_to_piece(self.vocab, token, buffer, 256, 0, False)
                pieces.append(bytes(buffer[: max(n, 0)]))
            self._pieces = pieces
        return self._pieces

    def detokenize(self, tokens: Sequence[int]) -> str:
        """The text of ``tokens`` without special tokens."""
        pieces = self.pieces()
        return b"".join(pieces[t] for t in tokens).decode("utf-8", errors="replace")

    def token_id(self, text: str) -> int | None:
        """The id of a token that is exactly ``text`` (e.g. ``<|im_end|>``), else None."""
        ids = self.tokenize(text)
        return ids[0] if len(ids) == 1 else None

    @property
    def eos(self) -> int:
        return int(self._lib.llama_vocab_eos(self.vocab))

    def chat_template(self) -> str | None:
        """The model's chat template (GGUF metadata ``tokenizer.chat_template``)."""
        text = self._lib.llama_model_chat_template(self.model, None)
        return text.decode("utf-8") if text else None

    # decoding

    def decode(self, entries: Sequence[BatchEntry]) -> np.ndarray:
        """Evaluate ``entries`` (in chunks of ``n_batch``); the logits of those that want them, in order."""
        wanted = [i for i, e in enumerate(entries) if e.logits]
        out = np.empty((len(wanted), self.n_vocab), dtype=np.float32)
        row = 0
        self._set_abortable(len(entries) > _ABORTABLE_TOKENS)
        for start in range(0, len(entries), self.n_batch):
            if self.should_stop():
                raise BackendError("generation stopped: the backend is closing", kind="stopped")
            chunk = entries[start : start + self.n_batch]
            batch = self._batch
            batch.n_tokens = len(chunk)
            for i, entry in enumerate(chunk):
                batch.token[i] = entry.token
                batch.pos[i] = entry.pos
                batch.n_seq_id[i] = 1
                batch.seq_id[i][0] = entry.seq
                batch.logits[i] = entry.logits
            status = self._lib.llama_decode(self.ctx, batch)
            if status == _ABORTED:
                raise BackendError("generation stopped: the backend is closing", kind="stopped")
            if status != 0:
                raise RuntimeError(f"llama_decode failed ({status}): the KV cache may be full")
            for i, entry in enumerate(chunk):
                if entry.logits:
                    pointer = self._lib.llama_get_logits_ith(self.ctx, i)
                    out[row] = np.ctypeslib.as_array(pointer, shape=(self.n_vocab,))
                    row += 1
        return out

    def _set_abortable(self, abortable: bool) -> None:
        if abortable != self._abortable:
            callback = self._abort if abortable else self._no_abort
            self._lib.llama_set_abort_callback(self.ctx, callback, None)
            self._abortable = abortable

    def copy_prefix(self, seq: int) -> None:
        """Sequence ``seq`` starts as the prefix (shared cells, no copy)."""
        self._lib.llama_memory_seq_rm(self.memory, seq, -1, -1)
        self._lib.llama_memory_seq_cp(self.memory, PREFIX_SEQ, seq, -1, -1)

    def drop(self, seq: int, from_pos: int = -1) -> None:
        """Forget sequence ``seq`` from ``from_pos`` on (-1: all of it)."""
        self._lib.llama_memory_seq_rm(self.memory, seq, from_pos, -1)

    def clear(self) -> None:
        """Forget every sequence."""
        self._lib.llama_memory_clear(self.memory, True)

    # the prefix's state on disk

    def save_prefix(self, path: Path, tokens: Sequence[int]) -> None:
        array = (self._lib.llama_token * len(tokens))(*tokens)
        written = self._lib.llama_state_seq_save_file(
            self.ctx, str(path).encode(), PREFIX_SEQ, array, len(tokens)
        )
        if written == 0:
            raise OSError(f"llama.cpp could not write {path}")

    def load_prefix(self, path: Path, tokens: Sequence[int]) -> bool:
        """Restore the prefix from ``path`` if it holds exactly ``tokens``; False otherwise."""
        self.drop(PREFIX_SEQ)
        capacity = len(tokens) + 1
        array = (self._lib.llama_token * capacity)()
        count = ctypes.c_size_t(0)
        read = self._lib.llama_state_seq_load_file(
            self.ctx, str(path).encode(), PREFIX_SEQ, array, capacity, ctypes.byref(count)
        )
        if read == 0 or list(array[: count.value]) != list(tokens):
            self.drop(PREFIX_SEQ)
            return False
        return True

    def close(self) -> None:
        lib: Any = self._lib
        if getattr(self, "ctx", None):
            lib.llama_batch_free(self._batch)
            lib.llama_free(self.ctx)
            self.ctx = None
        if getattr(self, "model", None):
            lib.llama_model_free(self.model)
            self.model = None

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # interpreter shutdown: the library may be gone
            self.close()
