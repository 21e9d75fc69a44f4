"""The one backend factory: a backend chosen by name, with a clear error for an unknown one."""

from __future__ import annotations

import functools
import importlib.util
import logging
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .base import Backend

if TYPE_CHECKING:
    from .local_config import LocalModelConfig

__all__ = ["BACKENDS", "DEFAULT_ADAPTER_CHOICE", "ENGINES", "default_engine", "local_config", "make_backend"]

log = logging.getLogger(__name__)

#: The backend names: the local model in process, or an OpenAI-compatible server.
BACKENDS = ("local", "openai")

#: The local backend's engines: llama.cpp (the default where ``llama_cpp`` is installed) or transformers.
ENGINES = ("llamacpp", "transformers")

#: ``adapter=`` value meaning the embedded model's committed adapter (the local backend's default).
DEFAULT_ADAPTER_CHOICE = "default"


def make_backend(
    name: str,
    *,
    model: str | Path | None = None,
    base_url: str | None = None,
    adapter: str | Path | None = DEFAULT_ADAPTER_CHOICE,
    api_key: str | None = None,
    **local: Any,
) -> Backend:
    """A new backend named ``name`` (a local model loads on first use, so this is quick).

    ``local``: a GGUF file, a Hugging Face folder or an embedded model's name (default: the embedded
    SmolLM2-135M; ``"gemma3-270m"`` with the optional ``gemma`` extra), a LoRA
    ``adapter`` folder (``"default"``: the embedded model's committed one; ``None``: none), the
    ``engine`` (``"llamacpp"`` or ``"transformers"``; None: :func:`default_engine`), and further
    :class:`~txrobot.llm.backends.LocalModelConfig` fields as keywords (``guide``, ``max_batch``,
    ...). An unknown engine is a ValueError. ``openai``: ``base_url`` and ``model`` (the model's
    name) are required; ``api_key`` defaults to ``$OPENAI_API_KEY``; keywords ``dialect`` (how a
    schema is sent: ``"auto"``, the default, detects it; an unknown one is a ValueError) and
    ``timeout`` (seconds per request from when it is sent, default 300) and ``parallel`` (requests
    in flight at once, default 1: a llama.cpp server answers one at a time).
    """
    if name == "openai":
        return _openai(model, base_url, api_key, local)
    if name == "local":
        return _local(model, adapter, local)
    raise ValueError(f"unknown backend {name!r} (known: {', '.join(BACKENDS)})")


def _openai(model: str | Path | None, base_url: str | None, api_key: str | None, extra: dict) -> Backend:
    if not base_url or not model:
        raise ValueError("the openai backend needs a base URL and a model name")
    named = ("dialect", "timeout", "parallel")
    options = {key: extra.pop(key) for key in named if extra.get(key) is not None}
    if extra:
        raise ValueError(f"the openai backend takes no {', '.join(sorted(extra))}")
    from .openai_compatible import OpenAICompatibleBackend

    key = api_key or os.environ.get("OPENAI_API_KEY")
    return OpenAICompatibleBackend(base_url, str(model), api_key=key, **options)


def _local(model: str | Path | None, adapter: str | Path | None, options: dict[str, Any]) -> Backend:
    config = local_config(model=model, adapter=adapter, **options)
    if config.engine == "transformers":
        from .local import LocalBackend

        return LocalBackend(config)
    from .llamacpp import LlamaCppBackend

    return LlamaCppBackend(config)


def default_engine() -> str:
    """``$TXROBOT_LLM_ENGINE``, else llamacpp where ``llama_cpp`` is installed, else transformers.

    llama.cpp is several times faster on a CPU (docs/benchmarks.md); it is not a plain dependency
    (``scripts/install-llamacpp.sh`` builds it with this CPU's flags), so a machine without it falls
    back to transformers and logs why, once.
    """
    chosen = os.environ.get("TXROBOT_LLM_ENGINE", "").strip()
    if chosen:
        return chosen
    if _llama_cpp_installed():
        return "llamacpp"
    _log_fallback()
    return "transformers"


def _llama_cpp_installed() -> bool:
    # find_spec only locates the package: importing the binding loads the C library (~0.1 s)
    return importlib.util.find_spec("llama_cpp") is not None


@functools.cache
def _log_fallback() -> None:
    log.warning(
        "llama-cpp-python is not installed, so the local model runs on transformers (slower; "
        "bash scripts/install-llamacpp.sh installs it, TXROBOT_LLM_ENGINE=transformers silences this)"
    )


def local_config(
    *, model: str | Path | None = None, adapter: str | Path | None = DEFAULT_ADAPTER_CHOICE, **options: Any
) -> LocalModelConfig:
    """The local backend's settings, with the same meaning of ``model`` and ``adapter`` as above;
    ``model`` may also name an embedded model (``smollm2-135m``, the default, or ``gemma3-270m``:
    :data:`~._named_models.NAMED_MODELS`), and an adapter trained on another named model is refused."""
    from ._named_models import check_adapter_fits
    from .local_config import LocalModelConfig, model_location

    engine = options.pop("engine", None) or default_engine()
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r} (known: {', '.join(ENGINES)})")
    options["engine"] = engine
    if adapter != DEFAULT_ADAPTER_CHOICE:
        options["adapter"] = Path(adapter) if adapter else None
    if model:
        options.update(model_location(model))
    config = LocalModelConfig(**options)
    check_adapter_fits(config.gguf_file, config.adapter)
    return config
