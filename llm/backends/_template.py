"""A model's chat template rendered as transformers renders it, without transformers.

The llama.cpp engine reads the template from the GGUF metadata and renders it
with jinja2 under the settings of ``transformers``' ``apply_chat_template``
(sandboxed, ``trim_blocks``, ``lstrip_blocks``, ``loopcontrols``), so
``render_prompt`` splits the same text for both engines.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

__all__ = ["TemplateRenderer"]


class TemplateRenderer:
    """Duck-types the part of a Hugging Face tokenizer that ``_chat.render_prompt`` uses."""

    def __init__(self, chat_template: str | None, special_tokens: dict[str, str] | None = None) -> None:
        self.chat_template = chat_template
        self._special = special_tokens or {}
        self._compiled: Any = None

    def apply_chat_template(
        self, chat: list[dict[str, str]], *, tokenize: bool = False, add_generation_prompt: bool = True
    ) -> str:
        if tokenize:
            raise ValueError("TemplateRenderer renders text only")
        if self._compiled is None:
            self._compiled = _compile(self.chat_template or "")
        return self._compiled.render(
            messages=chat, add_generation_prompt=add_generation_prompt, **self._special
        )


def _compile(template: str) -> Any:
    import jinja2
    import jinja2.ext
    from jinja2.sandbox import ImmutableSandboxedEnvironment

    def raise_exception(message: str) -> None:
        raise jinja2.exceptions.TemplateError(message)

    env = ImmutableSandboxedEnvironment(
        trim_blocks=True, lstrip_blocks=True, extensions=[jinja2.ext.loopcontrols]
    )
    env.globals["raise_exception"] = raise_exception
    env.globals["strftime_now"] = lambda fmt: datetime.now().strftime(fmt)
    return env.from_string(template)
