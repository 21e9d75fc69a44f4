"""The two optimisations behind the metric (thesis section 5.1.3), in polynomial time.

* :func:`best_ascending_alignment`: the largest total weight of an ascending,
  injective, partial mapping between two sequences (a weighted longest common
  subsequence), by dynamic programming in O(m*n).
* :func:`best_assignment`: the largest total weight of an injective, partial
  mapping between two sets (maximum-weight bipartite matching), by
  :func:`scipy.optimize.linear_sum_assignment`.

Weights must be non-negative: then leaving an element unmatched never beats
matching it, which both algorithms rely on.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TypeVar

__all__ = ["best_ascending_alignment", "best_assignment"]

A = TypeVar("A")
B = TypeVar("B")


def best_ascending_alignment(a: Sequence[A], b: Sequence[B], weight: Callable[[A, B], float]) -> float:
    """Max over ascending injective partial maps s: {1..m} -> {1..n} or none of sum_i weight(a_i, b_s(i)).

    ``best[i][j]`` is the optimum for the prefixes ``a[:i]`` and ``b[:j]``:
    either ``a[i-1]`` stays unmatched, or ``b[j-1]`` does, or they are matched
    to each other (then every earlier match lies in both shorter prefixes,
    which is exactly the ascending condition). Only two rows are kept.
    """
    previous = [0.0] * (len(b) + 1)
    for x in a:
        current = [0.0] * (len(b) + 1)
        for j, y in enumerate(b, start=1):
            current[j] = max(previous[j], current[j - 1], previous[j - 1] + weight(x, y))
        previous = current
    return previous[-1]


def best_assignment(weights: Sequence[Sequence[float]]) -> float:
    """Max over injective partial maps t: rows -> columns or none of sum_k weights[k][t(k)].

    With non-negative weights an optimal t matches min(rows, columns) pairs,
    which is what ``linear_sum_assignment`` finds for a rectangular matrix.
    scipy is imported here, on first use: it takes about 0.3 s, and every
    importer of :mod:`txrobot.llm` (the vocabulary) would pay it otherwise.
    """
    if not weights or not weights[0]:
        return 0.0
    if len(weights) == 1:
        return float(max(weights[0]))
    if len(weights[0]) == 1:
        return float(max(row[0] for row in weights))
    from scipy.optimize import linear_sum_assignment

    rows, columns = linear_sum_assignment(weights, maximize=True)
    return float(sum(weights[r][c] for r, c in zip(rows.tolist(), columns.tolist(), strict=True)))
