"""The language model of ``txrobot up``: its options, the backend they name, and the warm-up.

Importing this module is cheap (``txrobot --help`` imports it): the backend's
libraries load only when :func:`backend_of` makes a local backend.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import time
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from txrobot.llm.backends import Backend
    from txrobot.services.llm import LLMService

__all__ = ["LLM_CHOICES", "add_llm_arguments", "backend_of", "warm_up"]

#: ``--llm``: a backend name of :func:`txrobot.llm.backends.make_backend`, or none.
LLM_CHOICES = ("local", "openai", "none")


def add_llm_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``--llm*`` options of ``txrobot up``."""
    env = os.environ.get
    parser.add_argument(
        "--llm", choices=LLM_CHOICES, default=env("TXROBOT_LLM", "local"), help="language model backend"
    )
    parser.add_argument("--llm-url", default=env("TXROBOT_LLM_URL"), help="OpenAI-compatible base URL")
    parser.add_argument(
        "--llm-model",
        default=env("TXROBOT_LLM_MODEL"),
        help="model name (openai) or a .gguf file / Hugging Face folder (local; default: the embedded one)",
    )
    parser.add_argument("--adapter", default=env("TXROBOT_ADAPTER"), help="LoRA adapter folder (local)")


def backend_of(args: argparse.Namespace) -> Backend | None:
    """The backend the options name (None for ``--llm none``), from the one backend factory."""
    from txrobot.llm.backends import DEFAULT_ADAPTER_CHOICE, make_backend

    if args.llm == "none":
        return None
    if args.llm == "openai" and not (args.llm_url and args.llm_model):
        raise SystemExit("txrobot up: --llm openai needs --llm-url and --llm-model")
    if args.llm == "openai":
        return make_backend("openai", model=args.llm_model, base_url=args.llm_url)
    return make_backend("local", model=args.llm_model, adapter=args.adapter or DEFAULT_ADAPTER_CHOICE)


async def warm_up(service: LLMService) -> None:
    """Load a local model and compute the system prompt's prefix, so the first request is quick."""
    from txrobot.llm.backends import LocalBackend
    from txrobot.llm.choices import chat_for
    from txrobot.llm.vocabulary import response_schema

    backend = service.backend
    if not isinstance(backend, LocalBackend):
        return
    started = time.perf_counter()
    try:
        await backend.load()
        environment = service.environment()
        messages = chat_for("hello", environment, service.config.choices)
        schema = response_schema(bounded=True, locations=environment.locations)
        await backend.complete(list(messages), max_tokens=1, schema=schema)
    except Exception as exc:  # the API still serves; requests will report the failure
        print(f"txrobot up: the language model could not be loaded: {exc}", flush=True)
        return
    with contextlib.suppress(Exception):
        print(f"txrobot up: language model ready ({time.perf_counter() - started:.0f} s)", flush=True)
