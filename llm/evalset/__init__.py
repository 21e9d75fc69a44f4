"""The evaluation set of the LLM (thesis §5.1.2): 133 handwritten prompts, labels, loader and validator."""

from .exceptions import (
    CountMismatch,
    DuplicateId,
    EvalSetError,
    InvalidLabel,
    ItemFormatError,
    UnknownCategory,
    UnknownLocation,
)
from .loader import (
    CATEGORIES,
    DATA_FILE,
    FIELDS,
    SUBCATEGORIES,
    EvalItem,
    load_evaluation_set,
    named_locations,
    parse_evaluation_set,
    subset,
    validate_evaluation_set,
)

__all__ = [
    "CATEGORIES",
    "DATA_FILE",
    "FIELDS",
    "SUBCATEGORIES",
    "CountMismatch",
    "DuplicateId",
    "EvalItem",
    "EvalSetError",
    "InvalidLabel",
    "ItemFormatError",
    "UnknownCategory",
    "UnknownLocation",
    "load_evaluation_set",
    "named_locations",
    "parse_evaluation_set",
    "subset",
    "validate_evaluation_set",
]
