"""One answer against its label: does it parse, and how close is it (thesis §5.1.3)."""

from __future__ import annotations

from ..evalset import EvalItem
from ..exceptions import InvalidResponse
from ..metric import score
from ..parsing import parse_response
from .results import ItemResult

__all__ = ["evaluate_answer"]


def evaluate_answer(item: EvalItem, output: str, seconds: float = 0.0) -> ItemResult:
    """The result of ``output`` for ``item``: parsed or the parser's reason, and the metric's score."""
    try:
        response = parse_response(output)
    except InvalidResponse as exc:
        parsed, error, value = False, f"{type(exc).__name__}: {exc.message}", 0.0
    else:
        parsed, error, value = True, None, score(response, item.label)
    return ItemResult(
        id=item.id,
        category=item.category,
        subcategory=item.subcategory,
        output=output,
        parsed=parsed,
        error=error,
        score=round(value, 6),
        seconds=round(seconds, 4),
    )
