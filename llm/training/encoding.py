"""Training examples as token ids, rendered exactly as the local backend renders a request.

The chat is :func:`~txrobot.llm.choices.chat_for` (the chosen system prompt
with the map's locations) through
:func:`~txrobot.llm.backends._chat.render_prompt`; the prefix (the system
prompt) and the rest are tokenized separately, as the backend does when it
reuses the prefix. The answer is the label's JSON and the end-of-turn token:
only these tokens carry loss.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from txrobot.shared.locations import DEFAULT_LOCATIONS

from ..backends._chat import render_prompt
from ..backends.base import Message
from ..choices import ChoiceSettings, chat_for
from ..parsing import Environment
from ..vocabulary import Response
from .generator import Sample

__all__ = ["Encoded", "answer_text", "encode_samples", "end_token_id"]


@dataclass(frozen=True)
class Encoded:
    """One example's token ids in three parts."""

    prefix: tuple[int, ...]
    """The rendered system prompt (the same for every example of a prompt)."""
    request: tuple[int, ...]
    """The user's turn and the assistant's generation prompt (no loss)."""
    answer: tuple[int, ...]
    """The answer and the end-of-turn token (the loss is taken on these alone)."""


def answer_text(label: Response) -> str:
    """The answer the model should write: the label as one-line JSON."""
    return json.dumps(label.model_dump(mode="json"), ensure_ascii=False)


def end_token_id(tokenizer: Any) -> int:
    """The token that ends an answer: ``<|im_end|>`` where the vocabulary has it, else EOS."""
    im_end = tokenizer.convert_tokens_to_ids("<|im_end|>")
    if isinstance(im_end, int) and im_end != tokenizer.unk_token_id:
        return im_end
    return int(tokenizer.eos_token_id)


def encode_samples(
    tokenizer: Any, samples: Sequence[Sample], *, prompt: str = "default", system: str | None = None
) -> list[Encoded]:
    """Each sample as ids; ``system`` replaces the named system prompt (tests use a short one)."""
    environment = Environment.of(DEFAULT_LOCATIONS)
    end = end_token_id(tokenizer)
    encoded = []
    for sample in samples:
        messages = chat_for(sample.prompt, environment, ChoiceSettings(n=1, prompt=prompt))
        if system is not None:
            messages = (Message("system", system), messages[1])
        rendered = render_prompt(tokenizer, messages)
        answer = [*_ids(tokenizer, answer_text(sample.label)), end]
        encoded.append(
            Encoded(_ids(tokenizer, rendered.prefix), _ids(tokenizer, rendered.rest), tuple(answer))
        )
    return encoded


def _ids(tokenizer: Any, text: str) -> tuple[int, ...]:
    return tuple(tokenizer(text, add_special_tokens=False)["input_ids"]) if text else ()
