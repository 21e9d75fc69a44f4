"""Durable LLM requests and chat sessions (issue 16): a restart on the same store keeps them."""

from __future__ import annotations

import asyncio
import contextlib

import httpx
import pytest
from _llm_fakes import BEDROOM, GARAGE, KITCHEN, ScriptedBackend

from txrobot.llm.backends import Backend
from txrobot.services.chat import ChatState, MessageKind
from txrobot.services.gateway import Gateway, GatewayConfig
from txrobot.services.llm import LLMServiceConfig, RequestState, UnknownRequest
from txrobot.shared.store import SqliteStore
from txrobot.shared.verdict import Failure, FailureCode, Verdict
from txrobot.system import ControlPlane

from conftest import TOKEN, eventually, fast_config

AUTH = {"Authorization": f"Bearer {TOKEN}"}


class CrashingStore(SqliteStore):
    """SQLite that stops writing at :meth:`crash`: what was committed stays, nothing after is kept."""

    crashed = False

    def crash(self) -> None:
        self.crashed = True

    def _submit(self, op) -> None:
        if not self.crashed:
            super()._submit(op)

    async def committed_through(self, position: int) -> None:
        if not self.crashed:
            await super().committed_through(position)


class Twin:
    """An evaluator whose verdicts the test sets; ``hold`` keeps it evaluating until released."""

    def __init__(self, *passes: bool) -> None:
        self.passes = list(passes)
        self.hold: asyncio.Event | None = None

    async def evaluate(self, transaction=None, triggers=()) -> Verdict:
        if self.hold is not None:
            await self.hold.wait()
        passed = self.passes.pop(0) if self.passes else True
        reasons = [] if passed else [Failure(code=FailureCode.COLLISION, message="Loomo hits the sofa")]
        return Verdict(passed=passed, reasons=reasons)


def _plane(tmp_path, backend: Backend, twin: Twin | None = None, **llm) -> ControlPlane:
    config = fast_config()
    config.twin = False
    plane = ControlPlane(config=config, store=CrashingStore(tmp_path / "txrobot.db"))
    service = plane.add_llm(backend, LLMServiceConfig(**llm))  # before start: start restores
    service.evaluator = twin or Twin()
    return plane


def _idle() -> ScriptedBackend:
    return ScriptedBackend([])  # a restarted plane must not need to generate anything


async def test_requests_come_back_with_their_choices_verdicts_and_executions(tmp_path):
    async with _plane(tmp_path, ScriptedBackend([KITCHEN, GARAGE, BEDROOM]), Twin(False, True)) as plane:
        record = await plane.llm.request("drive somewhere")
        refused = await plane.llm.choose(record.id, 0)
        executed = await plane.llm.choose(record.id, 1)
        before = plane.llm.get(record.id).model_dump(mode="json")
    assert not refused.executed and executed.executed
    async with _plane(tmp_path, _idle()) as plane:
        again = plane.llm.get(record.id)
        assert again.model_dump(mode="json") == before
        assert again.state is RequestState.EXECUTED
        assert [e.verdict.passed for e in again.executions] == [False, True]
        assert again.executions[1].transaction == executed.transaction
        assert (await plane.transactions.get(executed.transaction)).id == executed.transaction


async def test_a_ready_request_can_be_chosen_after_a_restart(tmp_path):
    async with _plane(tmp_path, ScriptedBackend([KITCHEN, BEDROOM, GARAGE])) as plane:
        record = await plane.llm.request("drive somewhere")
    async with _plane(tmp_path, _idle()) as plane:
        assert plane.llm.get(record.id).state is RequestState.READY
        execution = await plane.llm.choose(record.id, 1)
        assert execution.executed and execution.transaction is not None
    async with _plane(tmp_path, _idle()) as plane:
        assert plane.llm.get(record.id).executions[0].transaction == execution.transaction


async def test_a_request_still_generating_comes_back_failed_gateway_restarted(tmp_path):
    async with _plane(tmp_path, ScriptedBackend([KITCHEN] * 3, delay=60)) as plane:
        record = await plane.llm.submit("drive to the kitchen")
        assert plane.llm.get(record.id).state is RequestState.GENERATING
        plane.store.crash()  # nothing after this point is kept, as if the process died here
    async with _plane(tmp_path, _idle()) as plane:
        again = plane.llm.get(record.id)
        assert again.state is RequestState.FAILED
        assert again.error == "gateway restarted"
        assert "gateway restarted" in again.message


async def test_a_request_being_evaluated_comes_back_failed_gateway_restarted(tmp_path):
    twin = Twin(True)
    twin.hold = asyncio.Event()
    async with _plane(tmp_path, ScriptedBackend([KITCHEN, BEDROOM, GARAGE]), twin) as plane:
        record = await plane.llm.request("drive somewhere")
        choosing = asyncio.create_task(plane.llm.choose(record.id, 0))
        await eventually(lambda: plane.llm.get(record.id).state is RequestState.EVALUATING)
        await plane.store.flush()
        plane.store.crash()
        choosing.cancel()
        with pytest.raises(asyncio.CancelledError):
            await choosing
    async with _plane(tmp_path, _idle()) as plane:
        again = plane.llm.get(record.id)
        assert (again.state, again.error) == (RequestState.FAILED, "gateway restarted")
        assert [e.choice for e in again.executions] == [0]  # the attempt is on record


async def test_request_ids_are_never_reused_and_the_history_bound_drops_the_oldest(tmp_path):
    backend = ScriptedBackend([KITCHEN], cycle=True)
    async with _plane(tmp_path, backend, history=2) as plane:
        ids = [(await plane.llm.request(f"go {i}")).id for i in range(3)]
    assert ids == ["request-1", "request-2", "request-3"]
    async with _plane(tmp_path, ScriptedBackend([KITCHEN], cycle=True), history=2) as plane:
        assert [r.id for r in plane.llm.list()] == ["request-3", "request-2"]
        with pytest.raises(UnknownRequest, match="request-1"):
            plane.llm.get("request-1")
        assert len(await plane.store.load("llm_requests")) == 2  # dropped from the store too
        assert (await plane.llm.request("go on")).id == "request-4"
    async with _plane(tmp_path, _idle(), history=2) as plane:  # even when the newest was forgotten
        assert [r.id for r in plane.llm.list()] == ["request-4", "request-3"]


async def test_chat_sessions_come_back_and_go_on_where_they_were(tmp_path):
    async with _plane(tmp_path, ScriptedBackend([KITCHEN, BEDROOM, GARAGE])) as plane:
        session = plane.chat.create()
        await plane.chat.send(session.id, "drive somewhere")
        # the greedy choice is offered first: wait for the sampled ones to join the offer (a race
        # before: the kept session had two choices where this snapshot had one, under load)
        await plane.llm.wait(session.request)
        before = plane.chat.get(session.id).view()
        closed = plane.chat.create()
        plane.chat.close(closed.id)
        await plane.chat.commit()
    assert before.state is ChatState.CHOOSING
    async with _plane(tmp_path, _idle()) as plane:
        assert plane.chat.get(session.id).view() == before
        with pytest.raises(Exception, match="no chat session"):
            plane.chat.get(closed.id)
        await plane.chat.pick(session.id, 2)
        view = plane.chat.get(session.id).view()
        assert view.state is ChatState.START
        assert view.messages[-1].kind is MessageKind.VERDICT and view.messages[-1].execution.executed
        assert [m.seq for m in view.messages] == list(range(1, len(view.messages) + 1))


async def test_a_chat_cut_off_while_generating_comes_back_in_start_saying_so(tmp_path):
    async with _plane(tmp_path, ScriptedBackend([KITCHEN] * 3, delay=60)) as plane:
        session = plane.chat.create()
        sending = asyncio.create_task(plane.chat.send(session.id, "drive to the kitchen"))
        await eventually(lambda: session.state is ChatState.GENERATING)
        await plane.store.flush()
        plane.store.crash()
        sending.cancel()
        with pytest.raises(asyncio.CancelledError):
            await sending
    async with _plane(tmp_path, _idle()) as plane:
        view = plane.chat.get(session.id).view()
        assert (view.state, view.request, view.choices) == (ChatState.START, None, [])
        assert [m.role for m in view.messages] == ["bot", "user", "bot"]
        assert view.messages[-1].kind is MessageKind.ERROR and "restarted" in view.messages[-1].text
        request = view.messages[1].request
        assert plane.llm.get(request).error == "gateway restarted"


async def test_the_api_reads_requests_and_chats_kept_across_a_restart(tmp_path):
    first = await _serve(_plane(tmp_path, ScriptedBackend([KITCHEN, BEDROOM, GARAGE])), tmp_path)
    async with first as http:
        request = (await http.post("/llm/requests", json={"text": "drive somewhere"})).json()
        chat = (await http.post("/chat/sessions")).json()
    async with await _serve(_plane(tmp_path, _idle()), tmp_path) as http:
        got = await http.get(f"/llm/requests/{request['id']}")
        assert got.status_code == 200 and got.json() == request
        assert [r["id"] for r in (await http.get("/llm/requests")).json()] == [request["id"]]
        assert (await http.get(f"/chat/sessions/{chat['id']}")).json() == chat


async def _serve(plane: ControlPlane, tmp_path):
    """An HTTP client of a gateway over ``plane``; leaving it stops both."""
    stack = contextlib.AsyncExitStack()
    await stack.enter_async_context(plane)
    config = GatewayConfig(port=0, robot_port=0, token=TOKEN, state_dir=tmp_path)
    gateway = await stack.enter_async_context(Gateway(plane, config))
    http = await stack.enter_async_context(httpx.AsyncClient(base_url=gateway.url, headers=AUTH))

    @contextlib.asynccontextmanager
    async def serving():
        async with stack:
            yield http

    return serving()
