"""Guided generation for the llama.cpp engine: llguidance matchers over llama.cpp's vocabulary.

The grammar is the same one the transformers path gives xgrammar: the
inlined schema as outlines_core's regex with at most one space between JSON
tokens (``compact_regex``), so both engines allow exactly the same answers.
llguidance is used rather than xgrammar because xgrammar imports torch
(~2.8 s and ~200 MB here), which the llama.cpp engine otherwise never loads.
A compiled matcher is kept per schema and deep-copied for each answer.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import numpy as np

from ._guides import compact_regex, inline_refs

__all__ = ["LlamaGuides", "allowed_mask"]


class LlamaGuides:
    """Matchers for schemas on one llama.cpp vocabulary (built lazily; not thread-safe)."""

    def __init__(self, vocab: Any, n_vocab: int, eos_ids: Sequence[int]) -> None:
        self._vocab, self._n_vocab, self._eos = vocab, n_vocab, list(eos_ids)
        self._tokenizer: Any = None
        self._matchers: dict[str, Any] = {}

    def tokenizer(self) -> Any:
        if self._tokenizer is None:
            self._tokenizer = _lltokenizer(self._vocab, self._eos)
        return self._tokenizer

    def matcher(self, schema: dict[str, Any], whitespace: str = "compact") -> Any:
        """A fresh matcher for ``schema`` (compiled on first use, then copied).

        "compact": the compact regex (as the transformers engine); "free": llguidance's own
        JSON-schema grammar (free whitespace).
        """
        import llguidance

        if whitespace not in ("compact", "free"):
            raise ValueError(f"whitespace must be 'compact' or 'free', got {whitespace!r}")
        text = json.dumps(inline_refs(schema))  # key order kept: the regex follows it
        key = f"{whitespace}|{text}"
        if key not in self._matchers:
            if whitespace == "compact":
                grammar = llguidance.LLMatcher.grammar_from_regex(compact_regex(text))
            else:
                grammar = llguidance.LLMatcher.grammar_from_json_schema(text)
            matcher = llguidance.LLMatcher(self.tokenizer(), grammar)
            if matcher.is_error():
                raise ValueError(f"llguidance cannot compile the guide: {matcher.get_error()}")
            self._matchers[key] = matcher
        return self._matchers[key].deep_copy()

    def masks(self, matchers: Sequence[Any]) -> np.ndarray:
        """Per matcher, a boolean row over the vocabulary: which tokens may come next."""
        words = (self._n_vocab + 31) // 32
        bitmask = np.empty((len(matchers), words), dtype=np.int32)
        for row, matcher in enumerate(matchers):
            view = bitmask[row]
            matcher.unsafe_compute_mask_ptr(view.ctypes.data, view.nbytes)
        return allowed_mask(bitmask, self._n_vocab)


def allowed_mask(bitmask: np.ndarray, n_vocab: int) -> np.ndarray:
    """llguidance's packed int32 bitmask (bit i of word j = token 32 j + i) as booleans."""
    bits = np.unpackbits(bitmask.view(np.uint8), axis=1, bitorder="little")
    return bits[:, :n_vocab].astype(bool)


def _lltokenizer(vocab: Any, eos: list[int]) -> Any:
    """llguidance's tokenizer over a llama.cpp vocabulary (``llguidance.llamacpp.lltokenizer_from_vocab``
    without its deprecated per-token call, which warned 49,152 times)."""
    import ctypes

    import llama_cpp
    from llguidance import LLTokenizer

    buffer = ctypes.create_string_buffer(16 * 1024 + 1)
    tokens: list[bytes] = []
    for token in range(llama_cpp.llama_vocab_n_tokens(vocab)):
        n = llama_cpp.llama_token_to_piece(vocab, token, buffer, 16 * 1024, 0, True)
        if n < 0:
            raise ValueError(f"token {token} does not fit a 16 KiB buffer")
        text = bytes(buffer[:n])
        attr = llama_cpp.llama_vocab_get_attr(vocab, token)
        user = (
            attr & llama_cpp.LLAMA_TOKEN_ATTR_USER_DEFINED and text.startswith(b"<") and text.endswith(b">")
        )
        if attr & llama_cpp.LLAMA_TOKEN_ATTR_CONTROL or user:
            text = b"\xff" + text  # llguidance's mark of a special token
        tokens.append(text)
    tokenize = ctypes.cast(llama_cpp.llama_cpp._lib.llama_tokenize, ctypes.c_void_p).value
    return LLTokenizer.from_llamacpp(tokens=tokens, vocab_ptr=vocab, tokenize_fptr=tokenize, eos_token=eos)
