"""The system prompt ``txrobot up`` and ``txrobot serve`` chat with: ``--prompt`` names it, and
``auto`` (the default) takes the one the local model's adapter was trained with."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from txrobot._llm_setup import add_llm_arguments, chat_prompt, llm_config
from txrobot.llm.backends import adapter_prompt, default_adapter


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_llm_arguments(parser)
    return parser.parse_args(list(argv))


@pytest.fixture(autouse=True)
def _no_environment(monkeypatch):
    for name in ("TXROBOT_ADAPTER", "TXROBOT_LLM_PROMPT", "TXROBOT_LLM", "TXROBOT_LLM_MODEL"):
        monkeypatch.delenv(name, raising=False)


def _trained_with(tmp_path: Path, prompt: str) -> Path:
    folder = tmp_path / f"adapter-{prompt}"
    folder.mkdir()
    (folder / "adapter_config.json").write_text("{}", encoding="utf-8")
    (folder / "training_log.json").write_text(f'{{"config": {{"prompt": "{prompt}"}}}}', encoding="utf-8")
    return folder


@pytest.mark.parametrize("name", ["default", "markdown", "compact"])
def test_a_named_prompt_is_taken_as_it_is(name):
    assert chat_prompt(_args("--prompt", name)) == name


def test_auto_is_the_prompt_of_the_committed_adapter():
    assert chat_prompt(_args()) == adapter_prompt(default_adapter())


def test_auto_is_the_prompt_a_given_adapter_was_trained_with(tmp_path):
    assert chat_prompt(_args("--adapter", str(_trained_with(tmp_path, "compact")))) == "compact"


def test_auto_is_the_default_prompt_for_a_server_model():
    args = _args("--llm", "openai", "--llm-url", "http://127.0.0.1:1/v1", "--llm-model", "m")
    assert chat_prompt(args) == "default"


def test_the_environment_names_the_prompt(monkeypatch):
    monkeypatch.setenv("TXROBOT_LLM_PROMPT", "markdown")
    assert chat_prompt(_args()) == "markdown"


def test_an_unknown_prompt_is_refused_naming_the_command():
    with pytest.raises(SystemExit, match=r"txrobot serve: --prompt: unknown prompt 'poetry'; choose auto"):
        chat_prompt(_args("--prompt", "poetry"), command="txrobot serve")


def test_an_adapter_with_a_broken_log_is_refused_naming_the_command(tmp_path):
    folder = _trained_with(tmp_path, "compact")
    (folder / "training_log.json").write_text("{not json", encoding="utf-8")
    with pytest.raises(SystemExit, match="txrobot up: cannot read the training log"):
        chat_prompt(_args("--adapter", str(folder)))


def test_the_service_settings_carry_the_prompt():
    assert llm_config(None, prompt="compact").choices.prompt == "compact"
    assert llm_config(None, prompt="default") is None  # the service's own defaults


def test_the_committed_compact_adapter_is_served_under_the_compact_prompt():
    from txrobot.llm.backends import DEFAULT_ADAPTER

    compact = DEFAULT_ADAPTER.with_name("smollm2-135m-r8-compact")
    assert chat_prompt(_args("--adapter", str(compact))) == "compact"
