"""The root of every txrobot error: a message, plus context as keyword arguments.

``raise UnknownRobot("no robot 'loomo-2'", robot="loomo-2")`` gives an error
whose ``message`` is the sentence, whose ``context`` is ``{"robot": "loomo-2"}``
and whose ``robot`` attribute is ``"loomo-2"``, so callers and tests can tell
what went wrong without parsing the message. ``str()`` is the message (the
client's :class:`~txrobot.client.exceptions.ApiError` adds status and type).

Each area keeps its own tree, with its docstring, in its ``exceptions`` module;
this is how they hang together::

    TxrobotError                      this module
    ├── ServiceError                  txrobot.services.exceptions (the gateway maps it to 4xx/5xx)
    │   ├── … chat errors             txrobot.services.chat.exceptions
    │   ├── … leader lease errors     txrobot.services.leadership.exceptions
    │   ├── … LLM service errors      txrobot.services.llm.exceptions
    │   └── … remote call errors      txrobot.services.remote.exceptions
    ├── BusError                      txrobot.shared.bus.exceptions
    ├── StoreError                    txrobot.shared.store.exceptions
    ├── RobotError                    txrobot.shared.robot.exceptions
    │   └── TaskFailed
    │       └── … twin failures       txrobot.twin.exceptions (each with a FailureCode)
    ├── LLMError                      txrobot.llm.exceptions
    ├── EvalSetError                  txrobot.llm.evalset.exceptions (also a ValueError)
    ├── FewShotError                  txrobot.llm.fewshot.exceptions (also a ValueError)
    ├── RunnerError                   txrobot.llm.runner.exceptions (also a ValueError)
    ├── TrainingError                 txrobot.llm.training.exceptions
    └── ApiError                      txrobot.client.exceptions
"""

from __future__ import annotations

from typing import Any

__all__ = ["TxrobotError"]

_RESERVED = frozenset({"message", "context", "args"})


def _rebuild(cls: type[TxrobotError], message: str) -> TxrobotError:
    """Unpickling: the bare error; pickle then restores its attributes (``context`` among them)."""
    error = cls.__new__(cls, message)
    error.args = (message,)  # OSError.__new__ (a WaitTimeout is a TimeoutError) leaves args to __init__
    return error


class TxrobotError(Exception):
    """Base of every txrobot error; keyword arguments are kept in ``context`` and as attributes.

    ``message`` is positional only, so that a keyword named ``message`` is
    context like any other, and refused: a keyword that would shadow
    ``message``, ``context``, ``args``, a dunder name, or a method or property
    of the class raises :class:`ValueError`. Errors pickle with their context
    (the instance's attributes are restored, ``__init__`` is not called again).
    """

    message: str
    context: dict[str, Any]

    def __init__(self, message: str, /, **context: object) -> None:
        for key in context:
            found = getattr(type(self), key, None)
            if key in _RESERVED or key.startswith("__") or callable(found) or hasattr(found, "__get__"):
                raise ValueError(f"{type(self).__name__}: context key {key!r} would shadow an attribute")
        super().__init__(message)
        self.message = message
        self.context = context
        for key, value in context.items():
            setattr(self, key, value)

    def __reduce__(self) -> tuple[Any, ...]:
        # Not ``cls(message, **context)``: subclasses may take other keywords
        # (the client's errors do), so the instance dict is restored instead.
        return _rebuild, (type(self), self.message), self.__dict__

    def __repr__(self) -> str:
        parts = [repr(self.message), *(f"{key}={value!r}" for key, value in self.context.items())]
        return f"{type(self).__name__}({', '.join(parts)})"
