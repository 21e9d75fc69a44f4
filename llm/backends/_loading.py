"""Loading a local model and tokenizer: GGUF or Hugging Face folder, optional LoRA adapter.

Only local files are read (``local_files_only``, and ``HF_HUB_OFFLINE`` /
``TRANSFORMERS_OFFLINE`` set before the libraries load, so peft does not look
the adapter's base model up on the hub either): nothing comes from a model
hub, and a machine without a resolver does not wait on DNS.
"""

from __future__ import annotations

import os
from typing import Any

from ..exceptions import BackendError
from .local_config import LocalModelConfig

__all__ = ["load_model"]


def load_model(config: LocalModelConfig) -> tuple[Any, Any]:
    """The model (eval mode, float32) and tokenizer that ``config`` names."""
    _check_files(config)
    for name in ("HF_HUB_OFFLINE", "TRANSFORMERS_OFFLINE"):
        os.environ.setdefault(name, "1")  # read by huggingface_hub when it is first imported
    import torch
    import transformers
    from transformers import AutoModelForCausalLM, AutoTokenizer

    transformers.logging.set_verbosity_error()
    if config.threads is not None:
        torch.set_num_threads(config.threads)
    options: dict[str, Any] = {"local_files_only": True}
    if config.gguf_file is not None:
        options["gguf_file"] = config.gguf_file
    try:
        tokenizer = AutoTokenizer.from_pretrained(str(config.model_dir), **options)
        model = AutoModelForCausalLM.from_pretrained(str(config.model_dir), dtype=torch.float32, **options)
    except (OSError, ValueError) as exc:
        raise BackendError(f"cannot load the model in {config.model_dir}: {exc}", kind="load") from exc
    if config.adapter is not None:
        model = _with_adapter(model, config)
    model.eval()
    return model, tokenizer


def _check_files(config: LocalModelConfig) -> None:
    if not config.model_dir.is_dir():
        raise BackendError(
            f"model folder {config.model_dir} does not exist (run scripts/fetch-model.sh)", kind="load"
        )
    if config.gguf_file is not None and not (config.model_dir / config.gguf_file).is_file():
        raise BackendError(
            f"model file {config.model_dir / config.gguf_file} does not exist (run scripts/fetch-model.sh)",
            kind="load",
        )
    if config.adapter is not None and not (config.adapter / "adapter_config.json").is_file():
        raise BackendError(
            f"{config.adapter} is not a LoRA adapter folder (no adapter_config.json)", kind="load"
        )


def _with_adapter(model: Any, config: LocalModelConfig) -> Any:
    from peft import PeftModel

    try:
        adapted = PeftModel.from_pretrained(model, str(config.adapter), is_trainable=False)
    except (OSError, ValueError, KeyError) as exc:
        raise BackendError(f"cannot apply the adapter {config.adapter}: {exc}", kind="load") from exc
    # merged weights decode at the base model's speed
    return adapted.merge_and_unload()
