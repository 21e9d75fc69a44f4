"""Keeping Python's cyclic garbage collector out of the way while a restart rebuilds its state.

Rebuilding 10,000 transactions allocates millions of objects, all of them kept. The collector,
triggered by the allocation count, ran hundreds of times meanwhile, its full collections traversing
everything built so far: 55-70 % of the restore's time (measured with ``gc.callbacks``). Pausing it
alone only defers the cost (the first collections after the pause traverse it all once more), so a
large restore also moves what it built to the permanent generation (``gc.freeze()``), which the
collector never traverses again, as Python's documentation advises for long-lived start-up state.

Reference counting still frees frozen objects that are dropped (the store's documents and the
service models hold no reference cycles); only cyclic garbage alive at the freeze would be kept, so
small restores (tests, a fresh deployment) do not freeze.
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Iterator

__all__ = ["FREEZE_FROM", "paused_gc"]

#: A restore of at least this many documents freezes what it built.
FREEZE_FROM = 1000


@contextlib.contextmanager
def paused_gc(*, keep: bool = False) -> Iterator[None]:
    """No cyclic collection inside the block; ``keep``: freeze what is alive at its end (a large
    restore's state). Nested pauses are fine: the outermost one resumes the collector."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
        if keep:
            gc.freeze()
    finally:
        if was_enabled:
            gc.enable()
