"""What a local generation returns, shared by both engines (no torch import)."""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["Generation", "RunStats"]


@dataclass(frozen=True)
class Generation:
    """One generated answer."""

    text: str
    """The answer."""
    tokens: int
    """New tokens it took."""
    finished: bool
    """False when it stopped at the token limit (and is probably truncated)."""


@dataclass
class RunStats:
    """Where the time of the last ``generate`` call went."""

    prefix_seconds: float = 0.0
    """Computing system-prompt prefixes (0 when every prefix was reused)."""
    decode_seconds: float = 0.0
    """Prefilling the suffixes and decoding."""
    guide_seconds: float = 0.0
    """Building guided-generation processors (schema compiles)."""
    new_tokens: int = 0
    """Tokens generated over all rows."""
    steps: int = 0
    """Forward passes after the prefills, over all batches."""
    batches: list[int] = field(default_factory=list)
    """The size of each batch decoded."""
