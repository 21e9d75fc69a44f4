"""Chat prompts for local models: the template's system role, or Context:/Request: blocks (thesis §5.2.1)."""

from __future__ import annotations

import pytest

from txrobot.llm.backends import Message
from txrobot.llm.backends._chat import fold_system_prompt, render_prompt

CHAT = [Message("system", "You control Loomo."), Message("user", "drive to the kitchen")]


class TemplateTokenizer:
    """A tokenizer whose chat template renders like SmolLM2's (ChatML)."""

    chat_template = "chatml"

    def apply_chat_template(self, chat, tokenize=False, add_generation_prompt=True):
        turns = "".join(f"<|im_start|>{m['role']}\n{m['content']}<|im_end|>\n" for m in chat)
        return turns + ("<|im_start|>assistant\n" if add_generation_prompt else "")


class NoSystemRoleTokenizer(TemplateTokenizer):
    """Like Gemma's template: a system message raises."""

    def apply_chat_template(self, chat, **kwargs):
        if any(m["role"] == "system" for m in chat):
            raise ValueError("System role not supported")
        return super().apply_chat_template(chat, **kwargs)


class NoTemplateTokenizer:
    chat_template = None


def test_template_with_a_system_role_keeps_it_and_splits_after_it():
    prompt = render_prompt(TemplateTokenizer(), CHAT)
    assert prompt.prefix == "<|im_start|>system\nYou control Loomo."
    user = "<|im_start|>user\ndrive to the kitchen<|im_end|>\n"
    assert prompt.rest == f"<|im_end|>\n{user}<|im_start|>assistant\n"


def test_template_without_a_system_role_gets_context_and_request_blocks():
    prompt = render_prompt(NoSystemRoleTokenizer(), CHAT)
    text = prompt.prefix + prompt.rest
    assert "<|im_start|>system" not in text
    assert "<|im_start|>user\nContext:\nYou control Loomo.\n\nRequest:\ndrive to the kitchen" in text
    assert prompt.prefix.endswith("You control Loomo.")


def test_tokenizer_without_a_template_gets_plain_turns():
    prompt = render_prompt(NoTemplateTokenizer(), CHAT)
    assert (prompt.prefix + prompt.rest).endswith("Request:\ndrive to the kitchen\n\nAssistant: ")


@pytest.mark.parametrize(
    ("messages", "expected"),
    [
        pytest.param([Message("user", "hi")], [Message("user", "hi")], id="no-system"),
        pytest.param([Message("system", "S")], [Message("user", "Context:\nS")], id="system-only"),
        pytest.param(
            [Message("system", "S"), Message("user", "U"), Message("assistant", "A")],
            [Message("user", "Context:\nS\n\nRequest:\nU"), Message("assistant", "A")],
            id="later-turns-kept",
        ),
    ],
)
def test_fold_system_prompt(messages, expected):
    assert fold_system_prompt(messages) == expected


def test_empty_chat_is_refused():
    with pytest.raises(ValueError, match="empty chat"):
        render_prompt(TemplateTokenizer(), [])
