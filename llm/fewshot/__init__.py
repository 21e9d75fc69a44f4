"""Few-shot examples (thesis §5.2.3): the candidate pool, named sets, the search and its report.

:func:`load_pool` gives the 16 packaged candidates; :func:`resolve_fewshot`
turns ``--fewshot NAME`` into candidate ids; :func:`run_fewshot_search` runs
the single-shot analysis, the 24 multi-shot sets and the recency-bias pairs;
:func:`write_fewshot_report` renders them. How to use it: docs/integration.md.
"""

from .exceptions import FewShotError, PoolError, UnknownSet
from .pool import (
    POOL_FILE,
    SETS_FILE,
    Candidate,
    examples_for,
    load_pool,
    named_sets,
    near_evaluation_prompts,
    resolve_fewshot,
)
from .report import add_fewshot_sections, write_fewshot_report
from .search import (
    BEST_SET_FILE,
    SEARCH_FILE,
    SET_LENGTHS,
    STRIDES,
    FewShotSet,
    multi_shot_sets,
    run_fewshot_search,
    single_shot_order,
)

__all__ = [
    "BEST_SET_FILE",
    "POOL_FILE",
    "SEARCH_FILE",
    "SETS_FILE",
    "SET_LENGTHS",
    "STRIDES",
    "Candidate",
    "FewShotError",
    "FewShotSet",
    "PoolError",
    "UnknownSet",
    "add_fewshot_sections",
    "examples_for",
    "load_pool",
    "multi_shot_sets",
    "named_sets",
    "near_evaluation_prompts",
    "resolve_fewshot",
    "run_fewshot_search",
    "single_shot_order",
    "write_fewshot_report",
]
