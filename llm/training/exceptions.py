"""Errors of the training pipeline; each carries its context as attributes."""

from __future__ import annotations

from txrobot.shared.exceptions import TxrobotError

__all__ = ["DatasetError", "NearDuplicate", "PhraseBankError", "TrainingError"]


class TrainingError(TxrobotError):
    """Base class: the message says what went wrong, ``context`` (and attributes) hold the details."""


class PhraseBankError(TrainingError):
    """A phrase bank file is missing, malformed or names an unknown slot."""


class DatasetError(TrainingError):
    """A training data file cannot be read or holds an invalid line."""


class NearDuplicate(DatasetError):
    """A training prompt is (nearly) an evaluation prompt."""
