"""Guided generation: outlines logits processors, compiled once per schema.

The processors come from outlines 1.x (``outlines_core``, ``llguidance`` or
``xgrammar``). "compact" whitespace turns the schema into outlines_core's
regex with at most one space between JSON tokens and gives that regex to
whichever backend is chosen, so no backend lets the model spend tokens on
newlines and indentation; "free" uses each backend's own JSON-schema grammar.

outlines_core compiles a regex into one automaton: bounded repetition
(``maxItems``, ``maxLength``) multiplies its states until memory runs out, so
it gets the schema without those bounds (``max_tokens`` still ends a loop).

Every schema is inlined (``$ref`` replaced by its definition) first:
outlines_core's regex builder turns a definition that refers to another one
(``LocalCoordinateInCm`` → ``Coordinate``) into an empty object, so guided
generation could never write a coordinate.
"""

from __future__ import annotations

import json
import time
from typing import Any

__all__ = ["COMPACT_WHITESPACE", "GUIDES", "GuideCache", "compact_regex", "inline_refs"]

#: The guided-generation libraries outlines can drive.
GUIDES = ("outlines_core", "llguidance", "xgrammar")

#: Between JSON tokens: nothing or one space.
COMPACT_WHITESPACE = r"[ ]?"


class GuideCache:
    """Compiled logits processors by (guide, schema, whitespace); not thread-safe."""

    def __init__(self, model: Any, tokenizer: Any) -> None:
        import outlines

        self._outlines_model = outlines.from_transformers(model, tokenizer)
        self._backends: dict[str, Any] = {}
        self._processors: dict[tuple[str, str, str], Any] = {}
        self.compile_seconds: dict[tuple[str, str, str], float] = {}
        """Seconds each processor took to build (the schema compile)."""

    def processor(self, guide: str, schema: dict[str, Any], whitespace: str = "compact") -> Any:
        """A reset processor for ``schema`` under ``guide``, built on first use."""
        if guide not in GUIDES:
            raise ValueError(f"unknown guide {guide!r}; choose one of {', '.join(GUIDES)}")
        if whitespace not in ("compact", "free"):
            raise ValueError(f"whitespace must be 'compact' or 'free', got {whitespace!r}")
        schema = inline_refs(schema)
        if guide == "outlines_core":
            schema = _without_bounds(schema)
        key = (guide, json.dumps(schema), whitespace)  # key order kept: the regex follows it
        if key not in self._processors:
            started = time.perf_counter()
            self._processors[key] = self._build(guide, key[1], whitespace)
            self.compile_seconds[key] = time.perf_counter() - started
        processor = self._processors[key]
        processor.reset()
        return processor

    def _build(self, guide: str, schema: str, whitespace: str) -> Any:
        backend = self._backend(guide)
        if whitespace == "free":
            return backend.get_json_schema_logits_processor(schema)
        return backend.get_regex_logits_processor(compact_regex(schema))

    def _backend(self, guide: str) -> Any:
        if guide not in self._backends:
            from outlines.backends import LLGuidanceBackend, OutlinesCoreBackend, XGrammarBackend

            classes = {
                "outlines_core": OutlinesCoreBackend,
                "llguidance": LLGuidanceBackend,
                "xgrammar": XGrammarBackend,
            }
            self._backends[guide] = classes[guide](self._outlines_model)
        return self._backends[guide]


def compact_regex(schema: dict[str, Any] | str) -> str:
    """The regex of ``schema`` (inlined) with at most one space between JSON tokens."""
    from outlines_core.json_schema import build_regex_from_schema

    text = schema if isinstance(schema, str) else json.dumps(inline_refs(schema))
    return build_regex_from_schema(text, COMPACT_WHITESPACE)


def inline_refs(schema: dict[str, Any]) -> dict[str, Any]:
    """``schema`` with every local ``#/$defs/NAME`` reference replaced by its definition.

    Raises ValueError for a reference to a missing definition or a recursive one
    (a response is finite, so the vocabulary has none).
    """
    definitions = schema.get("$defs", {})

    def resolve(node: Any, seen: tuple[str, ...]) -> Any:
        if isinstance(node, list):
            return [resolve(item, seen) for item in node]
        if not isinstance(node, dict):
            return node
        if "$ref" in node:
            name = str(node["$ref"]).removeprefix("#/$defs/")
            if name not in definitions or name in seen:
                raise ValueError(f"cannot inline $ref {node['$ref']!r} (missing or recursive)")
            rest = {k: v for k, v in node.items() if k != "$ref"}
            return resolve({**definitions[name], **rest}, (*seen, name))
        return {k: resolve(v, seen) for k, v in node.items() if k != "$defs"}

    return resolve(schema, ())


_BOUNDS = ("maxItems", "maxLength")


def _without_bounds(node: Any) -> Any:
    if isinstance(node, dict):
        return {k: _without_bounds(v) for k, v in node.items() if k not in _BOUNDS}
    if isinstance(node, list):
        return [_without_bounds(v) for v in node]
    return node
