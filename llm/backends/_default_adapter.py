"""The committed fine-tuned adapter of the embedded model, used by default when it is present.

``TXROBOT_ADAPTER`` overrides it: a folder path, or ``none`` for the base model.
The adapter only fits the embedded SmolLM2-135M; other models get none.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["DEFAULT_ADAPTER", "default_adapter"]

#: The adapter ``txrobot train run`` made for the embedded model (see its README for the command).
DEFAULT_ADAPTER = Path(__file__).resolve().parents[1] / "training" / "adapters" / "smollm2-135m-r8-5ep"


def default_adapter() -> Path | None:
    """``TXROBOT_ADAPTER`` (``none`` = no adapter), else :data:`DEFAULT_ADAPTER` if it exists, else None."""
    chosen = os.environ.get("TXROBOT_ADAPTER")
    if chosen is not None:
        return None if chosen.strip().lower() in ("", "none") else Path(chosen)
    return DEFAULT_ADAPTER if (DEFAULT_ADAPTER / "adapter_config.json").is_file() else None
