"""Self-correction (issue 18): when no answer can run, the model is asked again with the reasons."""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Sequence
from typing import Any

import pytest
from _llm_fakes import GARAGE, KITCHEN, ScriptedBackend
from hypothesis import given
from hypothesis import strategies as st

from txrobot import cli
from txrobot.llm.backends import Backend, GenerationRequest, Message
from txrobot.llm.correction import FailedAnswer, corrected_chat, correction_turn, plain_reasons
from txrobot.llm.evalset import load_evaluation_set
from txrobot.llm.runner import RunConfig, load_results, run_evaluation
from txrobot.services.chat import MessageKind
from txrobot.services.llm import LLMServiceConfig, RequestRecord, RequestState
from txrobot.shared.store import SqliteStore
from txrobot.shared.verdict import Failure, FailureCode, Verdict
from txrobot.system import ControlPlane

from conftest import eventually, fast_config

WALL = '[{"Direct":{"instructions":[{"LoomoDrivesTo":{"GlobalCoordinateInCm":{"x":-5000,"y":-5000}}}]}}]'


def corrected(messages: Sequence[Message]) -> bool:
    """Whether the chat ends in a correction turn (the model is being asked again)."""
    return len(messages) > 2 and messages[-2].role == "assistant"


class Corrects(Backend):
    """Writes ``bad`` until told why, then ``good`` (``good=None``: never learns)."""

    def __init__(self, bad: str = "Sure, I will drive!", good: str | None = KITCHEN, delay: float = 0.0):
        self.bad, self.good, self.delay = bad, good, delay
        self.chats: list[tuple[Message, ...]] = []

    async def complete(self, messages, *, temperature=0.0, max_tokens=512, schema=None) -> str:
        self.chats.append(tuple(messages))
        if corrected(messages) and self.delay:
            await asyncio.sleep(self.delay)
        return self.good if corrected(messages) and self.good else self.bad


def plane_with(backend: Backend, store=None, twin: bool = False, **config: Any) -> ControlPlane:
    settings = fast_config()
    settings.twin = twin
    plane = ControlPlane(config=settings, store=store)
    plane.add_llm(backend, LLMServiceConfig(**config))
    return plane


# -- the correction turn (llm/correction.py) ---------------------------------------------------------


def test_the_turn_repeats_the_answer_and_says_why_in_plain_words():
    answer, ask = correction_turn("drive to the garage", [FailedAnswer(GARAGE, "unknown location 'garage'")])
    assert (answer.role, answer.content) == ("assistant", GARAGE)
    assert ask.role == "user"
    assert ask.content.startswith("That answer cannot be used: unknown location 'garage'.")
    assert '"drive to the garage"' in ask.content and "JSON document only" in ask.content


def test_several_failures_are_listed_and_a_runaway_answer_is_cut():
    failures = [FailedAnswer("x" * 5000, "not JSON"), FailedAnswer("[]", "not the vocabulary")]
    answer, ask = correction_turn("stop", failures)
    assert len(answer.content) < 1300 and answer.content.endswith("…(cut)")
    assert "1. not JSON.\n2. not the vocabulary." in ask.content


def test_a_turn_needs_a_failure():
    with pytest.raises(ValueError, match="at least one failed answer"):
        correction_turn("stop", [])


@given(
    st.lists(st.lists(st.builds(FailedAnswer, st.text(), st.text(min_size=1)), min_size=1), max_size=3),
    st.text(min_size=1),
)
def test_each_turn_adds_the_answer_and_the_reasons_after_the_request(turns, request):
    base = (Message("system", "prompt"), Message("user", request))
    chat = corrected_chat(base, request, turns)
    assert chat[:2] == base and len(chat) == 2 + 2 * len(turns)
    assert [m.role for m in chat[2:]] == ["assistant", "user"] * len(turns)
    assert plain_reasons([f for t in turns for f in t]) == list(
        dict.fromkeys(f.reason for t in turns for f in t)
    )


# -- the LLM service ------------------------------------------------------------------------------


async def test_a_request_with_no_usable_answer_is_asked_again_and_offers_what_then_passes():
    backend = Corrects()
    async with plane_with(backend) as plane:
        events = plane.bus.subscribe("llm.**")
        record = await plane.llm.request("drive to the kitchen")
        assert record.state is RequestState.READY
        assert [c.sentences for c in record.choices] == [["Loomo reaches the kitchen"]]
        assert [(a.number, a.cause, len(a.choices)) for a in record.attempts] == [
            (1, "first", 0),
            (2, "generation", 1),
        ]
        assert record.attempts[1].reasons == [record.attempts[0].rejected[0].reason]
        assert record.attempts[1].reasons[0].startswith("not JSON")
        last = backend.chats[-1]
        assert (last[-2].content, last[-1].role) == ("Sure, I will drive!", "user")
        assert "not JSON" in last[-1].content
        topics = [(await asyncio.wait_for(events.get(), 2)) for _ in range(3)]
    assert [e.type for e in topics] == ["llm.request.received", "llm.retry", "llm.choices.ready"]
    assert topics[1].payload["reasons"] == record.attempts[1].reasons
    assert topics[1].payload["attempt"] == 2 and topics[2].payload["attempt"] == 2


async def test_a_model_that_never_learns_is_asked_n_times_then_the_request_has_no_choices():
    backend = Corrects(bad=GARAGE, good=None)
    async with plane_with(backend, retries=2) as plane:
        record = await plane.llm.request("drive to the garage")
    assert record.state is RequestState.NO_CHOICES
    assert [a.number for a in record.attempts] == [1, 2, 3]
    assert all("unknown location 'garage'" in a.reasons[0] for a in record.attempts[1:])
    assert len(backend.chats) == 3 * 3  # three answers per attempt
    assert len(backend.chats[-1]) == 2 + 2 * 2  # both earlier attempts are in the last chat


@pytest.mark.parametrize("retries", [pytest.param(0, id="off"), pytest.param(1, id="default")])
async def test_retries_zero_turns_it_off(retries):
    backend = Corrects()
    async with plane_with(backend, retries=retries) as plane:
        record = await plane.llm.request("drive to the kitchen")
    assert len(record.attempts) == 1 + retries
    assert record.state is (RequestState.READY if retries else RequestState.NO_CHOICES)


async def test_a_correction_past_the_time_bound_is_cut_off_and_the_request_keeps_what_it_had():
    backend = Corrects(delay=30)
    async with plane_with(backend, retry_budget_s=0.3) as plane:
        started = time.monotonic()
        record = await plane.llm.request("drive to the kitchen")
        took = time.monotonic() - started
    assert took < 5  # bounded by the 0.3 s budget, not the backend's 30 s
    assert record.state is RequestState.NO_CHOICES and "no usable answer" in record.message
    assert "time bound of 0.3 s" in record.attempts[1].error
    assert record.rejected == record.attempts[0].rejected


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        pytest.param("retries", -1, "retries must be within 0..3", id="negative"),
        pytest.param("retries", 4, "retries must be within 0..3", id="too-many"),
        pytest.param("retry_budget_s", 0, r"retry_budget_s must be within \(0, 600\]", id="no-time"),
    ],
)
def test_the_settings_are_range_checked(field, value, match):
    with pytest.raises(ValueError, match=match):
        LLMServiceConfig(**{field: value})


async def test_attempts_survive_a_restart(tmp_path):
    async with plane_with(Corrects(), SqliteStore(tmp_path / "db")) as plane:
        before = (await plane.llm.request("drive to the kitchen")).model_dump(mode="json")
    async with plane_with(ScriptedBackend([]), SqliteStore(tmp_path / "db")) as plane:
        again = plane.llm.get(before["id"])
        assert again.model_dump(mode="json") == before
        assert [a.number for a in again.attempts] == [1, 2]


def test_a_record_from_before_attempts_is_read():
    doc = {"id": "request-1", "text": "stop", "state": "ready", "created_at": "2025-01-01T00:00:00Z"}
    record = RequestRecord.model_validate(doc)
    assert (record.attempts, record.attempt, record.retry_reasons) == ([], 1, [])


class Twin:
    """An evaluator that rejects everything but what ``passes`` says, the twin's way."""

    def __init__(self, passes) -> None:
        self.passes = passes

    async def evaluate(self, transaction=None, triggers=()) -> Verdict:
        drives = [t.parameters for tl in transaction.value.task_lists for t in tl.tasks]
        if self.passes(drives):
            return Verdict(passed=True)
        reason = Failure(code=FailureCode.UNREACHABLE, message="Loomo cannot reach (-5000, -5000)")
        return Verdict(passed=False, reasons=[reason])


async def test_when_the_twin_rejects_every_choice_the_model_is_asked_again_with_its_reasons(add_loomo, plane):
    await add_loomo("loomo-1", x_cm=250.0, y_cm=250.0)
    await eventually(lambda: "loomo-1" in plane.world.poses)
    backend = Corrects(bad=WALL)
    service = plane.add_llm(backend, LLMServiceConfig())
    record = await service.request("drive far away")
    assert [c.response.model_dump(mode="json") for c in record.choices] == [json.loads(WALL)]
    rejected = await service.choose(record.id, 0)  # the real twin: outside the map
    assert not rejected.executed and rejected.attempt == 1
    assert record.state is RequestState.READY and record.attempt == 2
    assert record.attempts[1].cause == "twin"
    assert record.attempts[1].reasons[0].startswith("the digital twin rejected it:")
    assert "(" in record.attempts[1].reasons[0]  # the failure code, after the sentence
    assert json.loads(backend.chats[-1][-2].content) == json.loads(WALL)
    accepted = await service.choose(record.id, 0)
    assert accepted.executed and accepted.attempt == 2


async def test_the_chat_shows_that_a_retry_happened_and_why():
    async with plane_with(Corrects()) as plane:
        session = plane.chat.create()
        await plane.chat.send(session.id, "drive to the kitchen")
        shown = session.view().messages[-1]
    assert shown.kind is MessageKind.CHOICES
    assert shown.note.startswith("retried once: not JSON")


async def test_the_chat_offers_the_choices_of_a_twin_correction():
    twin = Twin(lambda drives: all(d.get("x_cm", 0) > -1000 for d in drives))
    async with plane_with(Corrects(bad=WALL)) as plane:
        plane.llm.evaluator = twin
        session = plane.chat.create()
        await plane.chat.send(session.id, "drive far away")
        await plane.chat.pick(session.id, 1)
        kinds = [(m.kind, m.note) for m in session.view().messages[-2:]]
        assert kinds[0][0] is MessageKind.VERDICT
        assert kinds[1][0] is MessageKind.CHOICES
        assert kinds[1][1].startswith("retried once: the digital twin rejected it: Loomo cannot reach")
        assert session.choices[0].sentences == ["Loomo reaches the kitchen"]


# -- the evaluation runner -----------------------------------------------------------------------

ITEMS = load_evaluation_set()[:4]


class LearnsOnCorrection(Backend):
    """Prose for every first answer; the label once told why (and counts what it was asked)."""

    def __init__(self, learns: bool = True) -> None:
        self.learns, self.asked = learns, []

    async def complete(self, messages, *, temperature=0.0, max_tokens=512, schema=None) -> str:
        raise AssertionError("batched through complete_many")

    async def complete_many(self, requests: Sequence[GenerationRequest], *, max_tokens=512, schema=None):
        self.asked.append(len(requests))
        by_prompt = {item.prompt: item for item in ITEMS}
        answers = []
        for request in requests:
            item = by_prompt[request.messages[1].content]
            fixed = self.learns and corrected(request.messages)
            answers.append(item.label.model_dump_json() if fixed else "Sure!")
        return answers


@pytest.mark.parametrize(
    ("learns", "retries", "score", "attempts", "asked"),
    [
        pytest.param(True, 0, 0.0, [1] * 4, [4], id="off"),
        pytest.param(True, 1, 1.0, [2] * 4, [4, 4], id="fixed-on-the-correction"),
        pytest.param(False, 2, 0.0, [3] * 4, [4, 4, 4], id="never-fixed"),
    ],
)
async def test_the_runner_asks_again_with_the_same_correction_turn(
    tmp_path, learns, retries, score, attempts, asked
):
    backend = LearnsOnCorrection(learns)
    config = RunConfig(output=tmp_path / "run.json", backend="openai", model="m", base_url="http://x/v1",
                       retries=retries, guided=False)  # fmt: skip
    result = await run_evaluation(config, backend, items=ITEMS)
    assert [r.score for r in result.results] == [score] * 4
    assert [r.attempts for r in load_results(tmp_path / "run.json").results] == attempts
    assert backend.asked == asked


async def test_an_old_result_file_resumes_with_retries_zero_and_refuses_another(tmp_path):
    path = tmp_path / "run.json"
    options = {"output": path, "backend": "openai", "model": "m", "base_url": "http://x/v1", "guided": False}
    await run_evaluation(RunConfig(**options, limit=2), LearnsOnCorrection(), items=ITEMS)
    document = json.loads(path.read_text())
    del document["config"]["retries"]
    for result in document["results"]:
        del result["attempts"]
    path.write_text(json.dumps(document))
    resumed = await run_evaluation(RunConfig(**options), LearnsOnCorrection(), items=ITEMS)
    assert [r.attempts for r in resumed.results] == [1] * 4
    with pytest.raises(ValueError, match="retries: file has 0, now 1"):
        await run_evaluation(RunConfig(**options, retries=1), LearnsOnCorrection(), items=ITEMS)


def test_the_cli_refuses_more_than_three_retries(tmp_path):
    with pytest.raises(SystemExit):
        cli.main(["eval", "run", "--retries", "4", "--out", str(tmp_path / "x.json")])


# -- the chat page --------------------------------------------------------------------------------


@pytest.mark.timeout(60)
async def test_the_chat_page_shows_retried_once_with_the_reasons_above_the_choices(tmp_path):
    from _webui import browser, expect, open_chat, running_stack, say

    async with running_stack(Corrects(bad=GARAGE), tmp_path) as stack, browser() as chromium:
        page = await open_chat(await chromium.new_context(), stack)
        await say(page, "drive to the garage")
        note = page.locator(".msg.choices .note")
        await expect(note).to_contain_text("retried once: instruction 0.0: unknown location 'garage'")
        await expect(page.locator("button.choice:enabled")).to_have_count(1)
        box = await note.bounding_box()
        text = await page.locator(".msg.choices .text").bounding_box()
        assert box["y"] < text["y"]  # above the choices
