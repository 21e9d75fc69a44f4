"""The chatbot's figure-4.2 state machine, one per chat session, over the real LLM service."""

from __future__ import annotations

import asyncio
import itertools
from types import SimpleNamespace
from typing import Any

import pytest
from _llm_fakes import BEDROOM, GARAGE, KITCHEN, ScriptedBackend
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule

from txrobot.llm.backends import Backend
from txrobot.services.chat import (
    ChatConfig,
    ChatService,
    ChatState,
    EmptyMessage,
    InvalidChatTransition,
    MessageKind,
    TooManySessions,
    UnknownSession,
)
from txrobot.services.checked import Checked
from txrobot.services.exceptions import TooManyRequests
from txrobot.services.llm import LLMService, LLMServiceConfig
from txrobot.services.parameters import DEFAULT_LOCATIONS
from txrobot.shared.bus import InProcessBus
from txrobot.shared.clock import ManualClock
from txrobot.shared.verdict import Failure, FailureCode, Verdict


class FakeRegistry:
    """Stands in for the transaction and trigger services: hands out ids."""

    def __init__(self, prefix: str) -> None:
        self.weights: dict[str, Any] = {}
        self.prefix = prefix
        self.registered: list[Any] = []
        self._ids = itertools.count(1)

    def check(self, data: Any) -> Checked:
        return Checked(data, self)

    async def register(self, data: Checked) -> SimpleNamespace:
        self.registered.append(data.value)
        return SimpleNamespace(id=f"{self.prefix}-{next(self._ids)}")

    async def remove(self, _id: str) -> None:
        pass


class FakeTwin:
    """An evaluator whose verdicts the test sets."""

    def __init__(self) -> None:
        self.passes: list[bool] = []

    async def evaluate(self, transaction=None, triggers=()) -> Verdict:
        passed = self.passes.pop(0) if self.passes else True
        reasons = [] if passed else [Failure(code=FailureCode.COLLISION, message="Loomo hits the sofa")]
        return Verdict(passed=passed, reasons=reasons)


class FailingBackend(Backend):
    async def complete(self, messages, *, temperature=0.0, max_tokens=512, schema=None) -> str:
        from txrobot.llm import BackendError

        raise BackendError("the model crashed")


def make_chat(
    backend: Backend, twin: FakeTwin | None = None, **config: Any
) -> tuple[ChatService, FakeRegistry]:
    transactions = FakeRegistry("tx")
    llm = LLMService(
        InProcessBus(),
        backend,
        transactions=transactions,
        triggers=FakeRegistry("trigger"),
        world=SimpleNamespace(locations=DEFAULT_LOCATIONS),
        evaluator=twin or FakeTwin(),
        config=LLMServiceConfig(**config),
    )
    return ChatService(llm), transactions


@pytest.fixture
def chat() -> ChatService:
    return make_chat(ScriptedBackend([KITCHEN, BEDROOM], cycle=True))[0]


async def choosing(chat: ChatService, text: str = "go somewhere") -> str:
    session = chat.create()
    await chat.send(session.id, text)
    assert session.state is ChatState.CHOOSING
    await chat.llm.wait(session.request)  # the greedy choice comes first; the sampled ones join it
    return session.id


def last(chat: ChatService, session_id: str):
    return chat.get(session_id).view().messages[-1]


async def test_a_new_session_starts_with_a_greeting(chat):
    view = chat.create().view()
    assert view.state is ChatState.START and view.messages[0].role == "bot"
    assert "drive to the kitchen" in view.messages[0].text


async def test_an_instruction_offers_numbered_choices(chat):
    session_id = await choosing(chat)
    message = last(chat, session_id)
    assert message.kind is MessageKind.CHOICES
    assert [c.sentences for c in message.choices] == [
        ["Loomo reaches the kitchen"],
        ["Loomo reaches the bedroom"],
    ]
    assert "1 to 2" in message.text and "q" in message.text


async def test_picking_a_choice_shows_the_verdict_runs_it_and_returns_to_the_start():
    chat, transactions = make_chat(ScriptedBackend([KITCHEN, BEDROOM], cycle=True))
    session_id = await choosing(chat)
    session = await chat.send(session_id, "2")
    message = last(chat, session_id)
    assert session.state is ChatState.START and session.choices == []
    assert message.kind is MessageKind.VERDICT and message.execution.executed
    assert "accepted choice 2" in message.text and "tx-1" in message.text
    assert transactions.registered[0].task_lists[0].tasks[0].parameters == {"location": "bedroom"}


async def test_q_goes_back_to_the_start(chat):
    session_id = await choosing(chat)
    session = await chat.send(session_id, " Q ")
    assert session.state is ChatState.START and session.request is None
    assert last(chat, session_id).text.startswith("Back to the start")


@pytest.mark.parametrize(
    "text",
    [
        pytest.param("3", id="past-the-last"),
        pytest.param("0", id="zero"),
        pytest.param("-1", id="negative"),
        pytest.param("1.5", id="fraction"),
        pytest.param("drive to the kitchen", id="words"),
        pytest.param("\u0661", id="non-ascii-digit"),
    ],
)
async def test_a_wrong_input_while_choosing_gets_a_short_message_and_stays(chat, text):
    session_id = await choosing(chat)
    session = await chat.send(session_id, text)
    message = last(chat, session_id)
    assert session.state is ChatState.CHOOSING and len(session.choices) == 2
    assert message.kind is MessageKind.ERROR and "is not a choice" in message.text


async def test_no_valid_choice_says_so_and_returns_to_the_start():
    chat, _ = make_chat(ScriptedBackend([GARAGE], cycle=True))
    session = chat.create()
    await chat.send(session.id, "drive to the garage")
    assert session.state is ChatState.START
    assert last(chat, session.id).kind is MessageKind.ERROR
    assert last(chat, session.id).text.startswith("No valid choice was generated")


async def test_a_failing_model_says_so_and_returns_to_the_start():
    chat, _ = make_chat(FailingBackend())
    session = chat.create()
    await chat.send(session.id, "drive to the kitchen")
    assert session.state is ChatState.START
    assert last(chat, session.id).text.startswith("The language model failed")


async def test_a_twin_rejection_keeps_the_choices_for_another_pick():
    twin = FakeTwin()
    twin.passes = [False, True]
    chat, transactions = make_chat(ScriptedBackend([KITCHEN, BEDROOM], cycle=True), twin)
    session_id = await choosing(chat)
    session = await chat.send(session_id, "1")
    assert session.state is ChatState.CHOOSING and not transactions.registered
    assert "rejected choice 1: Loomo hits the sofa" in last(chat, session_id).text
    session = await chat.send(session_id, "2")
    assert session.state is ChatState.START and len(transactions.registered) == 1


async def test_a_message_while_generating_is_refused_naming_the_call():
    chat, _ = make_chat(ScriptedBackend([KITCHEN], cycle=True, delay=0.2))
    session = chat.create()
    first = asyncio.create_task(chat.send(session.id, "drive to the kitchen"))
    await asyncio.sleep(0.05)
    with pytest.raises(InvalidChatTransition, match=r"^send: chat .* is generating"):
        await chat.send(session.id, "1")
    await first
    assert session.state is ChatState.CHOOSING


@pytest.mark.parametrize(
    "target",
    [pytest.param(ChatState.CHOOSING, id="choosing"), pytest.param(ChatState.EVALUATING, id="evaluating")],
)
def test_an_illegal_transition_raises_naming_the_call(chat, target):
    session = chat.create()
    with pytest.raises(
        InvalidChatTransition, match=rf"^offer: chat .* is start, cannot become {target.value}"
    ):
        session.move(target, "offer")
    assert session.state is ChatState.START


@pytest.mark.parametrize(
    "text",
    [pytest.param("", id="empty"), pytest.param("  \n", id="blank"), pytest.param("x" * 2001, id="long")],
)
async def test_a_bad_message_changes_nothing(chat, text):
    session = chat.create()
    with pytest.raises(EmptyMessage, match="the message is"):
        await chat.send(session.id, text)
    assert session.state is ChatState.START and len(session.view().messages) == 1


async def test_a_busy_model_changes_nothing():
    chat, _ = make_chat(ScriptedBackend([KITCHEN], cycle=True, delay=0.2), max_pending=1)
    first, second = chat.create(), chat.create()
    task = asyncio.create_task(chat.send(first.id, "drive to the kitchen"))
    await asyncio.sleep(0.05)
    with pytest.raises(TooManyRequests, match="requests are generating"):
        await chat.send(second.id, "drive to the bedroom")
    assert second.state is ChatState.START and len(second.view().messages) == 1
    await task


async def test_an_unknown_session_is_not_found(chat):
    with pytest.raises(UnknownSession, match="no chat session 'nope'"):
        await chat.send("nope", "hello")


async def test_sessions_keep_their_own_state(chat):
    one = await choosing(chat)
    two = chat.create()
    await chat.send(one, "q")
    await chat.send(two.id, "drive to the bedroom")
    assert chat.get(one).state is ChatState.START and chat.get(two.id).state is ChatState.CHOOSING
    assert all(m.request != chat.get(two.id).request for m in chat.get(one).view().messages if m.request)


async def test_idle_sessions_expire():
    clock = ManualClock()
    chat = ChatService(make_chat(ScriptedBackend([]))[0].llm, ChatConfig(idle_timeout_s=10), clock=clock)
    old = chat.create()
    await clock.advance(6)
    kept = chat.create()
    await clock.advance(5)
    with pytest.raises(UnknownSession):
        chat.get(old.id)
    assert chat.get(kept.id) is kept and len(chat) == 1


def test_the_session_count_is_bounded():
    chat = ChatService(make_chat(ScriptedBackend([]))[0].llm, ChatConfig(max_sessions=2))
    chat.create(), chat.create()
    with pytest.raises(TooManySessions, match="2 chat sessions are open"):
        chat.create()


def test_a_closed_session_is_gone(chat):
    session = chat.create()
    chat.close(session.id)
    with pytest.raises(UnknownSession):
        chat.get(session.id)


class ChatMachine(RuleBasedStateMachine):
    """Any sequence of inputs keeps the session where figure 4.2 says."""

    def __init__(self) -> None:
        super().__init__()
        self.loop = asyncio.new_event_loop()
        self.twin = FakeTwin()
        self.chat, _ = make_chat(ScriptedBackend([KITCHEN, BEDROOM, GARAGE], cycle=True), self.twin)
        self.session = self.chat.create()
        self.expected = ChatState.START

    def send(self, text: str) -> None:
        self.loop.run_until_complete(self.chat.send(self.session.id, text))

    @precondition(lambda self: self.expected is ChatState.START)
    @rule()
    def instruct(self) -> None:
        self.send("go somewhere")
        self.expected = ChatState.CHOOSING

    @precondition(lambda self: self.expected is ChatState.CHOOSING)
    @rule(passes=st.booleans(), number=st.integers(1, 2))
    def pick(self, passes: bool, number: int) -> None:
        self.twin.passes = [passes]
        self.send(str(number))
        self.expected = ChatState.START if passes else ChatState.CHOOSING

    @precondition(lambda self: self.expected is ChatState.CHOOSING)
    @rule()
    def quit(self) -> None:
        self.send("q")
        self.expected = ChatState.START

    @precondition(lambda self: self.expected is ChatState.CHOOSING)
    @rule(text=st.text(min_size=1, max_size=8).filter(lambda t: t.strip().lower() not in {"q", "1", "2"}))
    def wrong(self, text: str) -> None:
        if not text.strip():
            return
        self.send(text)

    @invariant()
    def state_is_as_expected(self) -> None:
        assert self.session.state is self.expected
        assert bool(self.session.choices) == (self.expected is ChatState.CHOOSING)

    def teardown(self) -> None:
        self.loop.run_until_complete(self.chat.llm.stop())
        self.loop.close()


ChatMachine.TestCase.settings = settings(
    max_examples=25, stateful_step_count=12, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
test_the_state_machine_follows_figure_4_2 = ChatMachine.TestCase
