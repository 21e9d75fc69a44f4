"""System prompts (thesis §5.2.1): the default prompt, its markdown variant and a compact one.

The prompt texts live in ``llm/prompts/*.md``; :func:`system_prompt` fills in
the map's named locations and, for the thesis' prompts, appends the JSON
schema generated from the vocabulary and the closing instruction the thesis
added, so the schema in a prompt can never drift from the models.

``compact`` (~350 tokens instead of ~2,400) lists the vocabulary in one line
per type and leaves the schema out: it is for a model fine-tuned on it, whose
answers guided generation keeps to the schema anyway. Attention over the long
prefix doubles a small model's decoding step (docs/benchmarks.md).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from importlib import resources

from .vocabulary import response_schema

__all__ = ["PROMPTS", "SCHEMA_FOOTER", "FewShotExample", "system_prompt"]

#: Available prompt variants.
PROMPTS = ("default", "markdown", "compact")
#: The prompts that carry the JSON schema and the thesis' closing instruction.
_WITH_SCHEMA = frozenset({"default", "markdown"})

SCHEMA_FOOTER = (
    "ONLY give a response in the mentioned JSON format, no additional text and only exactly one response. "
    "Do NOT add ```json and ``` around the response."
)


@dataclass(frozen=True)
class FewShotExample:
    """A request and the answer the model should give to it."""

    request: str
    """What the user says."""
    response: str
    """The answer, as JSON text in the vocabulary."""


def system_prompt(
    name: str = "default", *, locations: Iterable[str] = (), examples: Sequence[FewShotExample] = ()
) -> str:
    """The system prompt ``name`` with the named locations, the JSON schema and any examples.

    Few-shot examples go at the end of the system prompt (thesis §5.2.3), so
    requests with the same examples share the prompt's computed prefix.
    """
    if name not in PROMPTS:
        raise ValueError(f"unknown prompt {name!r}; choose one of {', '.join(PROMPTS)}")
    text = resources.files("txrobot.llm").joinpath("prompts", f"{name}.md").read_text(encoding="utf-8")
    names = ", ".join(f'"{location}"' for location in locations) or "(none)"
    text = text.replace("{locations}", names).rstrip() + "\n"
    if name in _WITH_SCHEMA:
        schema = json.dumps(response_schema(), separators=(",", ":"))
        text = f"{text}\nJSON schema of the response:\n{schema}\n\n{SCHEMA_FOOTER}\n"
    if examples:
        shots = "\n\n".join(f"Request: {e.request}\nResponse: {e.response}" for e in examples)
        text += f"\nExamples:\n\n{shots}\n"
    return text
