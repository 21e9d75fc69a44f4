"""The store conformance suite: the same behaviours against memory, SQLite and a real PostgreSQL."""

from __future__ import annotations

import asyncio
import math
import sqlite3
from collections.abc import AsyncIterator

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from txrobot.shared.store import (
    SCHEMA_VERSION,
    LoggedEvent,
    MemoryStore,
    PostgresStore,
    SchemaTooNew,
    SqliteStore,
    Store,
    StoreError,
    UnknownStore,
    make_store,
    store_url,
)

from _postgres import postgres_server, postgres_url  # noqa: F401

BACKENDS = [
    pytest.param("memory", id="memory"),
    pytest.param("sqlite", id="sqlite"),
    pytest.param("postgres", id="postgres"),
]


@pytest.fixture
def make(request, tmp_path):
    """Builds stores of the parametrized backend, all on the same data (reopening = restarting)."""
    kind = getattr(request, "param", "memory")
    memory = MemoryStore()
    url = request.getfixturevalue("postgres_url") if kind == "postgres" else ""

    def build(**kwargs) -> Store:
        if kind == "memory":
            return memory  # memory survives only within the object: reopening reuses it
        if kind == "sqlite":
            return SqliteStore(tmp_path / "txrobot.db", **kwargs)
        return PostgresStore(url, **kwargs)

    build.kind = kind
    return build


@pytest.fixture
async def store(make) -> AsyncIterator[Store]:
    s = make()
    await s.open()
    try:
        yield s
    finally:
        await s.close()


def _event(i: int, **payload) -> LoggedEvent:
    return LoggedEvent(i, "transaction.queued", payload or {"n": i}, "test", 1_700_000_000.0 + i)


@pytest.mark.parametrize("make", BACKENDS, indirect=True)
async def test_documents_round_trip_and_replace(store):
    store.put("transactions", "tx-1", {"state": "queued", "n": [1, 2.5, None, "ü"]})
    store.put("transactions", "tx-2", {"state": "queued"})
    store.put("transactions", "tx-1", {"state": "running"})
    store.put("triggers", "tr-1", {"count": 3})
    await store.flush()
    assert await store.load("transactions") == {"tx-1": {"state": "running"}, "tx-2": {"state": "queued"}}
    assert await store.load("triggers") == {"tr-1": {"count": 3}}
    assert await store.load("nothing") == {}


@pytest.mark.parametrize("make", BACKENDS, indirect=True)
async def test_operations_apply_in_submission_order(store):
    store.put("c", "k", {"v": 1})
    store.delete("c", "k")
    store.put("c", "j", {"v": 2})
    store.delete("c", "j")
    store.put("c", "j", {"v": 3})
    await store.flush()
    assert await store.load("c") == {"j": {"v": 3}}


@pytest.mark.parametrize("make", BACKENDS, indirect=True)
async def test_a_document_that_is_not_strict_json_is_refused_at_submission(store):
    with pytest.raises(ValueError, match=r"JSON|Out of range"):
        store.put("c", "k", {"v": math.nan})
    store.put("c", "ok", {"v": 1})
    await store.flush()
    assert await store.load("c") == {"ok": {"v": 1}}


@pytest.mark.parametrize("make", BACKENDS, indirect=True)
async def test_counters_only_go_up(store):
    assert await store.counter("tx") == 0
    store.raise_counter("tx", 5)
    store.raise_counter("tx", 3)
    await store.flush()
    assert await store.counter("tx") == 5


@pytest.mark.parametrize("make", BACKENDS, indirect=True)
async def test_event_log_pages_in_id_order(store):
    for i in range(1, 26):
        store.append_event(_event(i))
    await store.flush()
    page = await store.events_after(0, 10)
    assert [e.id for e in page] == list(range(1, 11))
    assert [e.id for e in await store.events_after(20, 100)] == [21, 22, 23, 24, 25]
    assert page[0].payload == {"n": 1} and page[0].type == "transaction.queued" and page[0].source == "test"
    assert await store.event_bounds() == (1, 25)


@pytest.mark.parametrize("make", BACKENDS, indirect=True)
async def test_event_payloads_json_cannot_hold_are_kept_as_text(store):
    store.append_event(_event(1, x=math.inf, y=[math.nan]))
    await store.flush()
    (event,) = await store.events_after(0, 10)
    assert event.payload == {"x": "inf", "y": ["nan"]}


@pytest.mark.parametrize("make", BACKENDS, indirect=True)
async def test_trim_keeps_the_newest_and_drops_the_old(store):
    for i in range(1, 11):
        store.append_event(_event(i))
    await store.flush()
    assert await store.trim_events(keep=6) == 4
    assert await store.event_bounds() == (5, 10)
    assert await store.trim_events(keep=100, older_than=1_700_000_000.0 + 7) == 6
    assert await store.event_bounds() == (7, 10)
    assert await store.trim_events(keep=100) == 0


@pytest.mark.parametrize("make", BACKENDS, indirect=True)
async def test_empty_log_bounds(store):
    assert await store.event_bounds() == (0, 0)
    assert await store.events_after(0, 10) == []


@pytest.mark.parametrize("make", BACKENDS, indirect=True)
async def test_concurrent_flushes_commit_everything_in_groups(store):
    async def writer(n: int) -> None:
        for i in range(20):
            store.put("c", f"{n}-{i}", {"i": i})
            await store.flush()

    await asyncio.gather(*(writer(n) for n in range(10)))
    assert len(await store.load("c")) == 200


@pytest.mark.parametrize("make", BACKENDS, indirect=True)
async def test_reopening_keeps_everything(make):
    first = make()
    await first.open()
    first.put("parameters", "map", {"value": 1})
    first.raise_counter("transaction", 7)
    first.append_event(_event(3))
    await first.close()  # close commits what is pending
    second = make()
    await second.open()
    try:
        assert await second.load("parameters") == {"map": {"value": 1}}
        assert await second.counter("transaction") == 7
        assert [e.id for e in await second.events_after(0, 10)] == [3]
        assert await second.schema_version() == SCHEMA_VERSION
    finally:
        await second.close()


@pytest.mark.parametrize("make", BACKENDS, indirect=True)
async def test_a_store_written_by_the_previous_schema_migrates(make):
    if make.kind == "memory":
        pytest.skip("the memory store has no schema")
    old = make(migrate_to=SCHEMA_VERSION - 1)
    await old.open()
    assert await old.schema_version() == SCHEMA_VERSION - 1
    old.put("transactions", "tx-1", {"state": "queued"})
    old.append_event(_event(1))
    await old.close()
    new = make()
    await new.open()
    try:
        assert await new.schema_version() == SCHEMA_VERSION
        assert await new.load("transactions") == {"tx-1": {"state": "queued"}}
        assert [e.id for e in await new.events_after(0, 10)] == [1]
    finally:
        await new.close()


@pytest.mark.parametrize("make", BACKENDS, indirect=True)
async def test_a_store_of_a_newer_schema_refuses_to_start(make, tmp_path):
    if make.kind == "memory":
        pytest.skip("the memory store has no schema")
    s = make()
    await s.open()
    await s.close()
    if make.kind == "sqlite":
        db = sqlite3.connect(tmp_path / "txrobot.db")
        db.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION + 1),))
        db.commit()
        db.close()
    else:
        import asyncpg

        conn = await asyncpg.connect(s.url)
        await conn.execute("UPDATE meta SET value = $1 WHERE key = 'schema_version'", str(SCHEMA_VERSION + 1))
        await conn.close()
    with pytest.raises(SchemaTooNew, match=f"schema version {SCHEMA_VERSION + 1}, newer than"):
        await make().open()


@pytest.mark.parametrize("make", BACKENDS, indirect=True)
async def test_submitting_to_a_closed_store_is_an_error(make):
    s = make()
    with pytest.raises(StoreError, match="not open"):
        s.put("c", "k", {})


@pytest.mark.parametrize("make", BACKENDS, indirect=True)
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    ops=st.lists(
        st.one_of(
            st.tuples(st.just("put"), st.sampled_from("abc"), st.integers(0, 9)),
            st.tuples(st.just("delete"), st.sampled_from("abc"), st.just(0)),
            st.tuples(st.just("count"), st.just(""), st.integers(0, 1000)),
        ),
        max_size=30,
    ),
    flush_every=st.integers(1, 10),
)
async def test_the_store_matches_a_model_of_it(store, ops, flush_every):
    # One store for every example: start each from what the previous one left.
    docs = await store.load("m")
    counter = await store.counter("m")
    for i, (op, key, value) in enumerate(ops):
        if op == "put":
            store.put("m", key, {"v": value})
            docs[key] = {"v": value}
        elif op == "delete":
            store.delete("m", key)
            docs.pop(key, None)
        else:
            store.raise_counter("m", value)
            counter = max(counter, value)
        if i % flush_every == 0:
            await store.flush()
    await store.flush()
    assert await store.load("m") == docs
    assert await store.counter("m") == counter


def test_urls_choose_the_backend(tmp_path):
    assert isinstance(make_store("memory:"), MemoryStore)
    sqlite_store = make_store(f"sqlite:///{tmp_path}/x.db")
    assert isinstance(sqlite_store, SqliteStore) and sqlite_store.location == f"{tmp_path}/x.db"
    pg = make_store("postgresql://txrobot:secret@db:5432/txrobot")
    assert isinstance(pg, PostgresStore) and pg.location == "postgresql://txrobot:***@db:5432/txrobot"
    with pytest.raises(UnknownStore, match="unknown store 'mysql'"):
        make_store("mysql://x")
    assert store_url(None, tmp_path) == f"sqlite:///{tmp_path.resolve()}/txrobot.db"
    assert store_url("postgresql://h/db", tmp_path) == "postgresql://h/db"
    assert store_url(None, None) == "memory:"
