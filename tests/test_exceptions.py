"""Every txrobot error derives from TxrobotError: message, context, attributes, pickling, repr."""

from __future__ import annotations

import importlib
import inspect
import pickle
from pathlib import Path

import pytest

import txrobot.shared
from txrobot.shared.exceptions import TxrobotError

ROOT = Path(__file__).resolve().parents[1]
#: The source folders of the txrobot packages (pyproject's package-dir, and txrobot/ itself).
PACKAGE_ROOTS = ("idl", "llm", "services", "shared", "twin", "txrobot", "webui")

#: Each package's ``exceptions`` module (the source folder is in the id).
MODULES = [
    pytest.param("txrobot.shared.exceptions", id="shared"),
    pytest.param("txrobot.shared.bus.exceptions", id="shared/bus"),
    pytest.param("txrobot.shared.robot.exceptions", id="shared/robot"),
    pytest.param("txrobot.shared.store.exceptions", id="shared/store"),
    pytest.param("txrobot.services.exceptions", id="services"),
    pytest.param("txrobot.services.chat.exceptions", id="services/chat"),
    pytest.param("txrobot.services.leadership.exceptions", id="services/leadership"),
    pytest.param("txrobot.services.llm.exceptions", id="services/llm"),
    pytest.param("txrobot.services.remote.exceptions", id="services/remote"),
    pytest.param("txrobot.services.robots.exceptions", id="services/robots"),
    pytest.param("txrobot.llm.exceptions", id="llm"),
    pytest.param("txrobot.llm.evalset.exceptions", id="llm/evalset"),
    pytest.param("txrobot.llm.fewshot.exceptions", id="llm/fewshot"),
    pytest.param("txrobot.llm.runner.exceptions", id="llm/runner"),
    pytest.param("txrobot.llm.training.exceptions", id="llm/training"),
    pytest.param("txrobot.twin.exceptions", id="twin"),
    pytest.param("txrobot.client.exceptions", id="txrobot/client"),
]

MESSAGE = "something is wrong"
CONTEXT = {"probe": ("a", 1), "where": "here"}


def _all_subclasses(cls: type) -> set[type]:
    found = set()
    for sub in cls.__subclasses__():
        found |= {sub, *_all_subclasses(sub)}
    return found


def _errors_of(module_name: str) -> list[type[TxrobotError]]:
    """The TxrobotError classes defined in ``module_name`` (importing it registers them)."""
    module = importlib.import_module(module_name)
    classes = [cls for cls in _all_subclasses(TxrobotError) if cls.__module__ == module.__name__]
    if module_name == TxrobotError.__module__:
        classes.append(TxrobotError)
    assert classes, f"{module_name} defines no TxrobotError"
    return sorted(classes, key=lambda cls: cls.__qualname__)


def _takes_any_keyword(cls: type) -> bool:
    return any(p.kind is p.VAR_KEYWORD for p in inspect.signature(cls).parameters.values())


def _make(cls: type[TxrobotError]) -> TxrobotError:
    """An instance with CONTEXT where the class takes arbitrary keywords, else with the message alone."""
    return cls(MESSAGE, **CONTEXT) if _takes_any_keyword(cls) else cls(MESSAGE)


def test_every_exceptions_module_is_covered():
    listed = {param.values[0] for param in MODULES}
    on_disk = set()
    for top in PACKAGE_ROOTS:
        for path in (ROOT / top).rglob("exceptions.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            on_disk.add(".".join(parts if top == "txrobot" else ("txrobot", *parts)))
    assert on_disk == listed


@pytest.mark.parametrize("module_name", MODULES)
def test_every_error_class_derives_from_txrobot_error(module_name):
    module = importlib.import_module(module_name)
    errors = [
        obj
        for obj in vars(module).values()
        if inspect.isclass(obj) and issubclass(obj, BaseException) and obj.__module__ == module_name
    ]
    assert errors
    assert [cls.__name__ for cls in errors if not issubclass(cls, TxrobotError)] == []


@pytest.mark.parametrize("module_name", MODULES)
def test_errors_keep_message_and_context(module_name):
    for cls in _errors_of(module_name):
        err = _make(cls)
        assert err.message == MESSAGE, cls
        assert err.args == (MESSAGE,), cls
        assert isinstance(err.context, dict), cls
        if _takes_any_keyword(cls):
            assert CONTEXT.items() <= err.context.items(), cls
        for key, value in err.context.items():
            assert getattr(err, key) == value, (cls, key)


@pytest.mark.parametrize("module_name", MODULES)
def test_errors_pickle_with_their_context(module_name):
    for cls in _errors_of(module_name):
        err = _make(cls)
        copy = pickle.loads(pickle.dumps(err))
        assert type(copy) is cls
        assert (copy.message, copy.args, copy.context) == (err.message, err.args, err.context), cls
        assert vars(copy) == vars(err), cls
        assert str(copy) == str(err), cls


@pytest.mark.parametrize("module_name", MODULES)
def test_str_is_the_message(module_name):
    for cls in _errors_of(module_name):
        err = _make(cls)
        if cls.__str__ is BaseException.__str__:
            assert str(err) == MESSAGE, cls
        else:  # the client's errors add field, status and type after the message
            assert str(err).startswith(MESSAGE), cls


@pytest.mark.parametrize("module_name", MODULES)
def test_repr_shows_the_context(module_name):
    for cls in _errors_of(module_name):
        err = _make(cls)
        text = repr(err)
        assert text.startswith(f"{cls.__name__}({MESSAGE!r}"), cls
        for key, value in err.context.items():
            assert f"{key}={value!r}" in text, (cls, key)


@pytest.mark.parametrize(
    "key",
    [
        pytest.param("message", id="message"),
        pytest.param("context", id="context"),
        pytest.param("args", id="args"),
        pytest.param("with_traceback", id="method"),
        pytest.param("__cause__", id="dunder"),
    ],
)
def test_a_context_key_that_shadows_is_refused(key):
    with pytest.raises(ValueError, match=f"context key '{key}' would shadow"):
        TxrobotError(MESSAGE, **{key: 1})


def test_a_subclass_method_or_property_cannot_be_shadowed():
    class Probe(TxrobotError):
        @property
        def size(self) -> int:
            return 1

        def describe(self) -> str:
            return "probe"

    for key in ("size", "describe"):
        with pytest.raises(ValueError, match=f"Probe: context key '{key}' would shadow"):
            Probe(MESSAGE, **{key: 1})


def test_area_keywords_are_context():
    from txrobot.client.exceptions import EventStreamClosed, error_for_status
    from txrobot.llm.evalset.exceptions import DuplicateId

    closed = EventStreamClosed("closed", code=1013, reason="too slow")
    assert closed.context == {"status": None, "type": "EventStreamClosed", "field": None, "details": []} | {
        "code": 1013,
        "reason": "too slow",
    }
    assert str(closed) == "closed [EventStreamClosed]"
    body = {"error": {"message": "no robot", "type": "UnknownRobot", "field": "robot"}}
    found = error_for_status(404, body)
    assert (found.status, found.type, found.field, found.details) == (404, "UnknownRobot", "robot", [])
    duplicate = DuplicateId("id used twice", line=3, id="a-1", first_line=1)
    assert duplicate.context == {"line": 3, "id": "a-1", "first_line": 1}
    assert (duplicate.line, duplicate.id, duplicate.first_line) == (3, "a-1", 1)
    assert isinstance(duplicate, ValueError)


def test_txrobot_error_is_exported_from_shared():
    assert txrobot.shared.TxrobotError is TxrobotError
    assert "TxrobotError" in txrobot.shared.__all__
