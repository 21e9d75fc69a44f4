"""The committed fine-tuned adapter of the embedded model, used by default when it is present,
and the system prompt an adapter was trained with.

``TXROBOT_ADAPTER`` overrides it: a folder path, or ``none`` for the base model.
The adapter only fits the embedded SmolLM2-135M; another named model gets its own
(``_named_models.committed_adapter``), a model from elsewhere none.
An adapter answers best under the prompt it was trained with (``prompt`` of its
``training_log.json``, written by ``txrobot train run``): :func:`adapter_prompt`
is what the ``auto`` prompt of ``txrobot up`` and ``txrobot eval run`` resolves to.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from ..prompts import PROMPTS

__all__ = ["DEFAULT_ADAPTER", "adapter_prompt", "default_adapter"]

#: The adapter ``txrobot train run`` made for the embedded model (see its README for the command).
DEFAULT_ADAPTER = Path(__file__).resolve().parents[1] / "training" / "adapters" / "smollm2-135m-r8-5ep"


def default_adapter() -> Path | None:
    """``TXROBOT_ADAPTER`` (``none`` = no adapter), else :data:`DEFAULT_ADAPTER` if it exists, else None."""
    chosen = os.environ.get("TXROBOT_ADAPTER")
    if chosen is not None:
        return None if chosen.strip().lower() in ("", "none") else Path(chosen)
    return DEFAULT_ADAPTER if (DEFAULT_ADAPTER / "adapter_config.json").is_file() else None


def adapter_prompt(adapter: Path | None) -> str:
    """The system prompt ``adapter`` was trained with; ``default`` for no adapter or one without a
    training log (an adapter from elsewhere). A log naming an unknown prompt is a :class:`ValueError`."""
    if adapter is None:
        return "default"
    try:  # the trainer's LOG_FILE (not imported: the trainer imports torch)
        log = json.loads((Path(adapter) / "training_log.json").read_text(encoding="utf-8"))
    except FileNotFoundError:
        return "default"
    except (OSError, ValueError) as exc:
        raise ValueError(f"cannot read the training log of the adapter {adapter}: {exc}") from exc
    prompt = (log.get("config") or {}).get("prompt", "default") if isinstance(log, dict) else None
    if prompt not in PROMPTS:
        raise ValueError(f"the adapter {adapter} was trained with an unknown prompt {prompt!r}")
    return prompt
