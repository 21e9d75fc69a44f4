"""The llama.cpp engine of the local backend: prompts, guide, adapter, prefix cache, engine choice."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("llama_cpp")

from txrobot.llm import Environment, check_response, parse_response, system_prompt
from txrobot.llm.backends import (
    GenerationRequest,
    LlamaCppBackend,
    LocalModelConfig,
    Message,
    make_backend,
)
from txrobot.llm.backends._llama import ThreadTuner
from txrobot.llm.backends._llama_guide import allowed_mask
from txrobot.llm.evalset import load_evaluation_set
from txrobot.llm.vocabulary import response_schema
from txrobot.shared.locations import DEFAULT_LOCATIONS

# the first run merges the adapter (~15 s) and evaluates the system prompt (~15-40 s on 2 cores);
# later runs find both in the model's cache folder
pytestmark = pytest.mark.timeout(600)

ENV = Environment.of(DEFAULT_LOCATIONS)
SYSTEM = Message("system", system_prompt("default", locations=sorted(DEFAULT_LOCATIONS)))
SCHEMA = response_schema(bounded=True, locations=DEFAULT_LOCATIONS)
ITEMS = load_evaluation_set()


def ask(text: str, temperature: float = 0.0, system: Message = SYSTEM) -> GenerationRequest:
    return GenerationRequest((system, Message("user", text)), temperature)


@pytest.fixture(scope="module")
def llama() -> LlamaCppBackend:
    """The embedded model with its committed adapter on llama.cpp (the default engine)."""
    backend = make_backend("local", engine="llamacpp", max_batch=8)
    assert isinstance(backend, LlamaCppBackend)
    backend.prepare([SYSTEM, Message("user", "hello")], SCHEMA)
    return backend


def test_the_llamacpp_backend_answers_a_guided_request_that_parses(llama):
    answers = llama.generate([ask("Go to the kitchen and say hello there.")], schema=SCHEMA, max_tokens=192)
    assert answers[0].finished, answers[0].text
    response = parse_response(answers[0].text)
    check_response(response, ENV)
    assert "kitchen" in answers[0].text


def test_three_choices_decode_in_one_batch_and_the_greedy_one_matches_alone(llama):
    text = "Drive to the bedroom"
    together = llama.generate([ask(text), ask(text, 0.7), ask(text, 0.7)], schema=SCHEMA, max_tokens=192)
    assert llama.last_run.batches == [3]
    alone = llama.generate([ask(text)], schema=SCHEMA, max_tokens=192)
    assert together[0].text == alone[0].text
    for answer in together:
        check_response(parse_response(answer.text), ENV)


@pytest.mark.parametrize(
    "text",
    [
        pytest.param("Go to the kitchen and say hello there.", id="typical"),
        pytest.param("Fahre in die Küche und sag «Hallo» 🤖", id="non-ascii"),
        pytest.param(ITEMS[-1].prompt, id="last-evaluation-item"),
    ],
)
def test_the_prompt_tokens_match_the_transformers_tokenizers(llama, text):
    from transformers import AutoTokenizer

    from txrobot.llm.backends._chat import render_prompt

    config = llama.config
    tokenizer = AutoTokenizer.from_pretrained(
        str(config.model_dir), gguf_file=config.gguf_file, local_files_only=True
    )
    messages = [SYSTEM, Message("user", text)]
    rendered = render_prompt(tokenizer, messages)
    expected = tuple(
        tokenizer(part, add_special_tokens=False)["input_ids"] for part in (rendered.prefix, rendered.rest)
    )
    assert llama.tokenize_prompt(messages) == expected


@pytest.mark.parametrize(
    "separators", [pytest.param((", ", ": "), id="spaced"), pytest.param((",", ":"), id="tight")]
)
def test_the_guide_accepts_every_evaluation_label(llama, separators):
    template = llama._guides.matcher(SCHEMA)
    rejected = []
    for item in ITEMS:
        text = json.dumps(item.to_json()["label"], ensure_ascii=False, separators=separators)
        matcher = template.deep_copy()
        if not (matcher.consume_tokens(llama.engine.tokenize(text)) and matcher.is_accepting()):
            rejected.append(item.id)
    assert rejected == []


def test_the_guide_refuses_what_the_vocabulary_refuses(llama):
    for text in ('[{"Direct": {"instructions": [{"LoomoFlies": 3}]}}]', '[{"Direct": {"instructions": []}}]'):
        matcher = llama._guides.matcher(SCHEMA)
        assert not (matcher.consume_tokens(llama.engine.tokenize(text)) and matcher.is_accepting())


def test_the_merged_adapter_gives_the_transformers_greedy_answers(llama, local_backend):
    """The adapter merged into an F16 GGUF decodes as peft's merge in float32 does (a handful of items;
    the whole evaluation set is compared in docs/benchmarks.md: 132 of 133 identical)."""
    requests = [ask(item.prompt) for item in ITEMS[:4]]
    ours = llama.generate(requests, schema=SCHEMA, max_tokens=96)
    theirs = local_backend.generate(requests, schema=SCHEMA, max_tokens=96)
    assert [a.text for a in ours] == [a.text for a in theirs]


def test_the_prefix_state_on_disk_is_reused_by_a_new_backend(tmp_path):
    system = Message("system", "You translate requests for a robot into JSON.")
    config = LocalModelConfig(adapter=None, cache_dir=tmp_path, max_batch=2)
    first = LlamaCppBackend(config)
    one = first.generate([ask("Say hi", system=system)], max_tokens=8, guide=None)
    assert first.prefix_stats == {"memory": 0, "disk": 0, "computed": 1}
    assert len(list(tmp_path.glob("prefix-*.state"))) == 1
    second = LlamaCppBackend(config)
    two = second.generate([ask("Say hi", system=system)], max_tokens=8, guide=None)
    assert second.prefix_stats == {"memory": 0, "disk": 1, "computed": 0}
    assert two[0].text == one[0].text
    second.generate([ask("Say bye", system=system)], max_tokens=2, guide=None)
    assert second.prefix_stats["memory"] == 1


def test_a_chunk_that_cannot_fit_the_context_is_refused(tmp_path):
    from txrobot.llm import BackendError

    backend = LlamaCppBackend(LocalModelConfig(adapter=None, cache_dir=tmp_path, context=256))
    with pytest.raises(BackendError, match="context"):
        backend.generate([ask("hi", system=Message("system", "x " * 200))], max_tokens=64, guide=None)


@pytest.mark.parametrize(
    "make",
    [
        pytest.param(lambda: make_backend("local", engine="vllm"), id="factory"),
        pytest.param(lambda: LocalModelConfig(engine="vllm"), id="config"),
    ],
)
def test_an_unknown_engine_is_a_value_error(make):
    with pytest.raises(ValueError, match="engine"):
        make()


def test_the_transformers_engine_stays_selectable_by_name():
    from txrobot.llm.backends import LocalBackend

    assert isinstance(make_backend("local", engine="transformers"), LocalBackend)


def test_the_thread_tuner_keeps_the_faster_count():
    tuner = ThreadTuner((1, 2), samples=3, every=4, gate=lambda threads: True)
    assert tuner.choose() == 1  # the fewest threads until a probe says otherwise
    cost = {1: 0.01, 2: 0.5}  # two threads on a busy CPU
    for _ in range(4):
        threads = tuner.choose()
        tuner.record(threads, cost[threads])
    assert tuner.current == 1
    cost = {1: 0.02, 2: 0.01}  # the CPU became idle
    for _ in range(8 + 3 + 3):  # eight steps at the kept choice (twice the wait), then a probe of each
        threads = tuner.choose()
        tuner.record(threads, cost[threads])
    assert tuner.current == 2


def test_the_thread_tuner_does_not_try_more_threads_on_a_busy_cpu():
    tried = []
    tuner = ThreadTuner((1, 2), samples=3, every=4, gate=lambda threads: False)
    for _ in range(20):
        threads = tuner.choose()
        tried.append(threads)
        tuner.record(threads, 0.01)
    assert set(tried) == {1} and tuner.current == 1


def test_the_packed_bitmask_unpacks_little_endian():
    import numpy as np

    bitmask = np.array([[0b101, 1 << 31]], dtype=np.uint32).view(np.int32)
    assert np.flatnonzero(allowed_mask(bitmask, 64)[0]).tolist() == [0, 2, 63]
    assert np.flatnonzero(allowed_mask(bitmask, 40)[0]).tolist() == [0, 2]


def test_the_cache_dir_defaults_beside_the_model(monkeypatch, tmp_path):
    from txrobot.llm.backends.llamacpp import cache_dir_for

    monkeypatch.delenv("TXROBOT_LLM_CACHE", raising=False)
    assert cache_dir_for(LocalModelConfig(model_dir=tmp_path)) == tmp_path / ".cache"
    monkeypatch.setenv("TXROBOT_LLM_CACHE", str(tmp_path / "elsewhere"))
    assert cache_dir_for(LocalModelConfig(model_dir=tmp_path)) == Path(tmp_path / "elsewhere")


async def test_aclose_stops_a_cold_warm_up_within_a_chunk_and_the_backend_loads_again(tmp_path):
    """A stop during the ~2,400-token prefix computation (15-40 s on 2 cores) returns at once."""
    import asyncio
    import time

    from txrobot.llm import BackendError

    backend = LlamaCppBackend(LocalModelConfig(adapter=None, cache_dir=tmp_path, max_batch=2))
    warming = asyncio.create_task(backend.warm([SYSTEM, Message("user", "hello")], SCHEMA))
    await asyncio.sleep(0.5)
    started = time.perf_counter()
    await backend.aclose()
    assert time.perf_counter() - started < 5
    with pytest.raises(BackendError, match="stopped") as stopped:
        await asyncio.wait_for(warming, 5)
    assert stopped.value.kind == "stopped"
    assert not backend.loaded and list(tmp_path.glob("prefix-*.state")) == []  # no partial state saved
    answer = backend.generate([ask("Say hi", system=Message("system", "Answer briefly."))], max_tokens=4)
    assert answer[0].tokens > 0 and backend.loaded


def test_the_default_engine_is_llamacpp_where_installed_else_transformers_saying_why(monkeypatch, caplog):
    import txrobot.llm.backends.factory as factory
    from txrobot.llm.backends import default_engine

    monkeypatch.delenv("TXROBOT_LLM_ENGINE", raising=False)
    assert default_engine() == "llamacpp"
    monkeypatch.setattr(factory, "_llama_cpp_installed", lambda: False)
    factory._log_fallback.cache_clear()
    with caplog.at_level("WARNING", logger=factory.__name__):
        assert default_engine() == "transformers"
    assert "llama-cpp-python is not installed" in caplog.text
    monkeypatch.setenv("TXROBOT_LLM_ENGINE", "llamacpp")
    assert default_engine() == "llamacpp"


async def test_aclose_stops_a_long_generation_between_steps(tmp_path):
    import asyncio
    import time

    from txrobot.llm import BackendError

    backend = LlamaCppBackend(LocalModelConfig(adapter=None, cache_dir=tmp_path, max_batch=2))
    story = ask("Tell me a long story about a robot.", system=Message("system", "You tell long stories."))
    backend.generate([story], max_tokens=1, guide=None)  # loaded, prefix computed
    generating = asyncio.create_task(backend.complete_many([story] * 2, max_tokens=2048))
    await asyncio.sleep(0.5)
    started = time.perf_counter()
    await backend.aclose()
    assert time.perf_counter() - started < 5
    with pytest.raises(BackendError, match="stopped"):
        await asyncio.wait_for(generating, 5)
    assert not backend.loaded


def test_a_restart_restores_the_prefix_though_the_merge_cache_touched_the_merged_model(llama):
    """Regression: the key of a prefix state held the merged file's mtime, which every start's merge
    lookup updates, so no start ever found the state it saved (cold warm-ups of 15-40 s)."""
    restarted = make_backend("local", engine="llamacpp", max_batch=8)
    assert isinstance(restarted, LlamaCppBackend)
    restarted.prepare([SYSTEM, Message("user", "hello")], SCHEMA)
    assert restarted.model_path == llama.model_path
    assert restarted.prefix_stats == {"memory": 0, "disk": 1, "computed": 0}
