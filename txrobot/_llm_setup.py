"""The language model of ``txrobot up`` (and ``txrobot serve llm``): its options, the backend they
name, and the warm-up.

Importing this module is cheap (``txrobot --help`` imports it): the backend's
libraries load only when :func:`backend_of` makes a local backend.
"""

from __future__ import annotations

import argparse
import contextlib
import os
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from txrobot.llm import Environment
    from txrobot.llm.backends import Backend
    from txrobot.llm.choices import ChoiceSettings
    from txrobot.services.llm import LLMService, LLMServiceConfig

__all__ = [
    "LLM_CHOICES",
    "LLM_DIALECTS",
    "LLM_ENGINES",
    "add_llm_arguments",
    "backend_of",
    "chat_prompt",
    "llm_config",
    "warm_model",
    "warm_up",
]

#: ``--llm``: a backend name of :func:`txrobot.llm.backends.make_backend`, or none.
LLM_CHOICES = ("local", "openai", "none")
#: ``--llm-engine``: the local backend's engines (``txrobot.llm.backends.ENGINES``; not imported for --help).
LLM_ENGINES = ("llamacpp", "transformers")
#: ``--llm-dialect``: how an OpenAI-compatible server takes a schema (``auto`` and the names of
#: ``txrobot.llm.backends._dialects.DIALECTS``; not imported for --help).
LLM_DIALECTS = ("auto", "json_schema", "json_object_schema", "guided_json", "ollama_format", "none")


def add_llm_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``--llm*`` options of ``txrobot up`` and ``txrobot serve``."""
    env = os.environ.get
    parser.add_argument(
        "--llm", choices=LLM_CHOICES, default=env("TXROBOT_LLM", "local"), help="language model backend"
    )
    parser.add_argument("--llm-url", default=env("TXROBOT_LLM_URL"), help="OpenAI-compatible base URL")
    parser.add_argument(
        "--llm-model",
        default=env("TXROBOT_LLM_MODEL"),
        help="model name (openai); local: an embedded model's name (smollm2-135m, the default; "
        "gemma3-270m with the gemma extra), a .gguf file or a Hugging Face folder",
    )
    parser.add_argument("--adapter", default=env("TXROBOT_ADAPTER"), help="LoRA adapter folder (local)")
    parser.add_argument(
        "--prompt",
        default=env("TXROBOT_LLM_PROMPT") or "auto",
        help="system prompt: default, markdown, compact, or auto (the default: the prompt the local "
        "model's adapter was trained with, else default)",
    )
    parser.add_argument(
        "--llm-engine",
        choices=LLM_ENGINES,
        default=env("TXROBOT_LLM_ENGINE") or None,
        help="what runs the local model: llamacpp (default where installed) or transformers",
    )
    parser.add_argument(
        "--llm-dialect",
        choices=LLM_DIALECTS,
        default=env("TXROBOT_LLM_DIALECT") or "auto",
        help="how the OpenAI-compatible server takes a JSON schema (auto: detect on the first request)",
    )
    parser.add_argument(
        "--llm-parallel",
        type=_parallel,
        default=env("TXROBOT_LLM_PARALLEL") or "1",
        help="OpenAI-compatible server: requests in flight at once (default 1; raise it for a server "
        "that batches, such as vLLM)",
    )


def _parallel(text: str) -> int:
    """``--llm-parallel``: a whole number within 1..64 (what the OpenAI-compatible backend accepts)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if not 1 <= value <= 64:
        raise argparse.ArgumentTypeError(f"must be within 1..64, got {value}")
    return value


def llm_config(
    fewshot: str | None, *, prompt: str = "default", command: str = "txrobot up"
) -> LLMServiceConfig | None:
    """The LLM service's settings with ``--fewshot``'s examples and the system prompt ``prompt``
    (from :func:`chat_prompt`) in the chat's prompt (None: the defaults); an unknown set or a bad
    file is a :class:`SystemExit` naming ``command``."""
    if not fewshot and prompt == "default":
        return None
    from txrobot.llm.choices import ChoiceSettings
    from txrobot.llm.fewshot import FewShotError
    from txrobot.services.llm.config import LLMServiceConfig

    try:  # resolves the set; GET /llm then names it
        return LLMServiceConfig(choices=ChoiceSettings(prompt=prompt), fewshot=fewshot or "")
    except FewShotError as exc:
        raise SystemExit(f"{command}: --fewshot: {exc}") from exc


def chat_prompt(args: argparse.Namespace, *, command: str = "txrobot up") -> str:
    """The system prompt ``--prompt`` names; ``auto``: the one the local model's adapter was trained
    with (:func:`txrobot.llm.backends.adapter_prompt`), ``default`` for other backends.

    An unknown name or an unreadable adapter log is a :class:`SystemExit` naming ``command``.
    """
    from txrobot.llm import PROMPTS
    from txrobot.llm.backends import DEFAULT_ADAPTER_CHOICE, adapter_prompt, local_config

    name = (getattr(args, "prompt", None) or "auto").strip()
    if name != "auto":
        if name not in PROMPTS:
            known = ", ".join(PROMPTS)
            raise SystemExit(f"{command}: --prompt: unknown prompt {name!r}; choose auto, {known}")
        return name
    if getattr(args, "llm", "local") != "local":
        return "default"
    try:
        config = local_config(model=args.llm_model, adapter=args.adapter or DEFAULT_ADAPTER_CHOICE)
        return adapter_prompt(config.adapter)
    except ValueError as exc:
        raise SystemExit(f"{command}: {exc}") from exc


def backend_of(args: argparse.Namespace, *, command: str = "txrobot up") -> Backend | None:
    """The backend the options name (None for ``--llm none``), from the one backend factory.

    ``command``: what a :class:`SystemExit` for a bad option names.
    """
    from txrobot.llm.backends import DEFAULT_ADAPTER_CHOICE, make_backend

    if args.llm == "none":
        return None
    if args.llm == "openai" and not (args.llm_url and args.llm_model):
        raise SystemExit(f"{command}: --llm openai needs --llm-url and --llm-model")
    if args.llm == "openai":
        dialect = getattr(args, "llm_dialect", None) or "auto"
        parallel = _parallel(str(getattr(args, "llm_parallel", None) or 1))
        return make_backend(
            "openai", model=args.llm_model, base_url=args.llm_url, dialect=dialect, parallel=parallel
        )
    engine = getattr(args, "llm_engine", None)
    try:
        return make_backend(
            "local", model=args.llm_model, adapter=args.adapter or DEFAULT_ADAPTER_CHOICE, engine=engine
        )
    except ValueError as exc:  # an unknown model name, a missing optional model package, a bad adapter
        raise SystemExit(f"{command}: {exc}") from exc


async def warm_up(service: LLMService) -> None:
    """Load a local model and compute (or restore) the system prompt's prefix, so the first request is quick.

    Until it ends, ``GET /llm`` and ``/health`` say ``warming`` and ``POST /llm/requests`` answers 503
    with ``Retry-After`` (:func:`txrobot.llm.backends.readiness_of`); "language model ready" is
    printed once the model is warm. Backends without a local model need nothing.
    """
    if getattr(service.backend, "load", None) is None:
        return
    await warm_model(service.backend, service.environment(), service.config.choices)


async def warm_model(
    backend: Backend, environment: Environment, settings: ChoiceSettings, *, command: str = "txrobot up"
) -> None:
    """Warm ``backend`` on the system prompt of ``environment`` and ``settings`` (see :func:`warm_up`).

    A failure is printed (``command``: who says it), not raised: requests report it again.
    """
    from txrobot.llm.backends import warm_backend
    from txrobot.llm.choices import chat_for
    from txrobot.llm.vocabulary import response_schema

    if getattr(backend, "load", None) is None:
        return
    try:
        messages = chat_for("hello", environment, settings)
        schema = response_schema(bounded=True, locations=environment.locations)
        warmed = await warm_backend(backend, messages, schema)
    except Exception as exc:  # the API still serves; requests will report the failure
        print(f"{command}: the language model could not be loaded: {exc}", flush=True)
        return
    with contextlib.suppress(Exception):
        print(f"{command}: language model ready ({warmed.seconds or 0:.1f} s)", flush=True)
