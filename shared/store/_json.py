"""Parsing stored JSON fast: a restart reads back thousands of documents at once.

pydantic-core's parser (a dependency already) is about twice as fast as :func:`json.loads` on the
store's documents and gives the same values; it refuses lone surrogate escapes (``"\\ud800"``), which
:func:`json.dumps` writes and :func:`json.loads` reads, so those few fall back to the standard parser.
"""

from __future__ import annotations

import json
from typing import Any

from pydantic_core import from_json

__all__ = ["parse"]


def parse(text: str | bytes) -> Any:
    """The value of the JSON document ``text``."""
    try:
        return from_json(text)
    except ValueError:
        return json.loads(text)
