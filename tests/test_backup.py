"""``txrobot backup`` / ``txrobot restore``: SQLite for real, PostgreSQL on the embedded server when its
``pg_dump`` is found."""

from __future__ import annotations

import asyncio
import sqlite3
import subprocess
import sys
import textwrap

import pytest

from txrobot.cli import main
from txrobot.shared.store import (
    SCHEMA_VERSION,
    STATE_FILE,
    BackupFailed,
    PostgresStore,
    SchemaTooNew,
    SqliteStore,
    StoreInUse,
    UnknownStore,
    _pg_backup,
    backup,
    environment_url,
    restore,
)

from _postgres import postgres_server, postgres_url  # noqa: F401


async def _fill(store, docs: int) -> None:
    await store.open()
    for i in range(docs):
        store.put("transactions", f"tx-{i}", {"n": i})
    store.raise_counter("transactions", docs)
    await store.close()


async def _contents(store) -> tuple[dict, int, int]:
    await store.open()
    try:
        return (
            await store.load("transactions"),
            await store.counter("transactions"),
            await store.schema_version(),
        )
    finally:
        await store.close()


def test_backup_and_restore_round_trip_through_the_cli(tmp_path, capsys):
    asyncio.run(_fill(SqliteStore(tmp_path / "live" / STATE_FILE), 50))
    assert main(["backup", str(tmp_path / "b.db"), "--state-dir", str(tmp_path / "live")]) == 0
    assert "schema version" in capsys.readouterr().out
    assert main(["restore", str(tmp_path / "b.db"), "--state-dir", str(tmp_path / "other")]) == 0
    docs, counter, version = asyncio.run(_contents(SqliteStore(tmp_path / "other" / STATE_FILE)))
    assert docs == {f"tx-{i}": {"n": i} for i in range(50)} and counter == 50 and version == SCHEMA_VERSION


def test_the_store_is_chosen_as_txrobot_up_chooses_it(tmp_path, monkeypatch):
    monkeypatch.setenv("TXROBOT_STATE_DIR", str(tmp_path / "state"))
    monkeypatch.delenv("TXROBOT_DATABASE_URL", raising=False)
    assert environment_url() == f"sqlite:///{(tmp_path / 'state' / STATE_FILE).resolve()}"
    asyncio.run(_fill(SqliteStore(tmp_path / "state" / STATE_FILE), 3))
    assert main(["backup", str(tmp_path / "b.db")]) == 0
    monkeypatch.setenv("TXROBOT_DATABASE_URL", "postgresql://u@db.invalid/x")
    assert environment_url(tmp_path) == "postgresql://u@db.invalid/x"


async def test_a_backup_is_a_consistent_snapshot_while_the_store_commits(tmp_path):
    live = SqliteStore(tmp_path / STATE_FILE)
    await live.open()
    stop = asyncio.Event()

    async def write() -> None:  # each commit holds document n and the counter n together
        n = 0
        while not stop.is_set():
            n += 1
            live.put("transactions", f"tx-{n}", {"n": n, "pad": "x" * 500})
            live.raise_counter("transactions", n)
            await live.flush()

    writer = asyncio.create_task(write())
    try:
        await asyncio.sleep(0.2)
        copies = [await backup(f"sqlite:///{live.path}", tmp_path / f"b{i}.db") for i in range(3)]
    finally:
        stop.set()
        await writer
        await live.close()
    for report in copies:
        docs, counter, _ = await _contents(SqliteStore(report.path))
        assert counter > 0 and sorted(d["n"] for d in docs.values()) == list(range(1, counter + 1))


def test_an_existing_backup_is_replaced_only_with_overwrite(tmp_path, capsys):
    asyncio.run(_fill(SqliteStore(tmp_path / STATE_FILE), 1))
    (tmp_path / "b.db").write_text("keep me")
    assert main(["backup", str(tmp_path / "b.db"), "--state-dir", str(tmp_path)]) == 1
    assert "exists" in capsys.readouterr().err and (tmp_path / "b.db").read_text() == "keep me"
    assert main(["backup", str(tmp_path / "b.db"), "--state-dir", str(tmp_path), "--overwrite"]) == 0


@pytest.mark.parametrize(
    ("url", "error", "match"),
    [
        pytest.param("memory:", BackupFailed, "keeps nothing", id="memory"),
        pytest.param("redis://x", UnknownStore, "unknown store 'redis'", id="unknown"),
        pytest.param("sqlite:////nonexistent/txrobot.db", BackupFailed, "no SQLite store", id="no-file"),
    ],
)
async def test_a_store_that_cannot_be_backed_up_says_why(tmp_path, url, error, match):
    with pytest.raises(error, match=match):
        await backup(url, tmp_path / "b.db")
    assert not (tmp_path / "b.db").exists()


_HOLD = textwrap.dedent(
    """
    import asyncio, sys
    from txrobot.shared.store import SqliteStore

    async def hold():
        store = SqliteStore(sys.argv[1])
        await store.open()
        print("open", flush=True)
        await asyncio.to_thread(sys.stdin.readline)
        await store.close()

    asyncio.run(hold())
    """
)


def test_restore_is_refused_while_another_process_has_the_store_open(tmp_path, capsys):
    db = tmp_path / "live" / STATE_FILE
    asyncio.run(_fill(SqliteStore(db), 5))
    assert main(["backup", str(tmp_path / "b.db"), "--state-dir", str(tmp_path / "live")]) == 0
    asyncio.run(_fill(SqliteStore(db), 7))  # newer than the backup
    holder = subprocess.Popen(
        [sys.executable, "-c", _HOLD, str(db)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "open"
        assert main(["restore", str(tmp_path / "b.db"), "--state-dir", str(tmp_path / "live")]) == 1
        assert "in use" in capsys.readouterr().err
    finally:
        holder.communicate("\n", timeout=30)
    docs, counter, _ = asyncio.run(_contents(SqliteStore(db)))
    assert counter == 7 and len(docs) == 7  # untouched
    assert main(["restore", str(tmp_path / "b.db"), "--state-dir", str(tmp_path / "live")]) == 0
    docs, counter, _ = asyncio.run(_contents(SqliteStore(db)))
    assert counter == 5 and len(docs) == 5


async def test_restore_refuses_a_backup_of_a_newer_schema(tmp_path):
    await _fill(SqliteStore(tmp_path / "live.db"), 2)
    await backup(f"sqlite:///{tmp_path / 'live.db'}", tmp_path / "b.db")
    with sqlite3.connect(tmp_path / "b.db") as db:
        db.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION + 1),))
    await _fill(SqliteStore(tmp_path / "target.db"), 4)
    with pytest.raises(SchemaTooNew, match=f"schema version {SCHEMA_VERSION + 1}"):
        await restore(f"sqlite:///{tmp_path / 'target.db'}", tmp_path / "b.db")
    docs, _, _ = await _contents(SqliteStore(tmp_path / "target.db"))
    assert len(docs) == 4


async def test_a_backup_of_an_older_schema_is_restored_and_migrates_on_open(tmp_path):
    await _fill(SqliteStore(tmp_path / "old.db", migrate_to=1), 3)
    report = await backup(f"sqlite:///{tmp_path / 'old.db'}", tmp_path / "b.db")
    assert report.schema_version == 1
    assert (await restore(f"sqlite:///{tmp_path / 'new.db'}", tmp_path / "b.db")).schema_version == 1
    docs, _, version = await _contents(SqliteStore(tmp_path / "new.db"))
    assert len(docs) == 3 and version == SCHEMA_VERSION


@pytest.mark.parametrize(
    ("content", "match"),
    [
        pytest.param(b"not a database at all" * 100, "not a SQLite backup", id="text"),
        pytest.param(None, "not a txrobot store backup", id="foreign-sqlite"),
    ],
)
async def test_restore_refuses_a_file_that_is_no_txrobot_backup(tmp_path, content, match):
    source = tmp_path / "b.db"
    if content is None:
        with sqlite3.connect(source) as db:
            db.execute("CREATE TABLE other (x)")
    else:
        source.write_bytes(content)
    with pytest.raises(BackupFailed, match=match):
        await restore(f"sqlite:///{tmp_path / 'target.db'}", source)
    assert not (tmp_path / "target.db").exists()


def test_a_missing_pg_dump_names_what_to_install(monkeypatch):
    monkeypatch.setenv("PATH", "")
    monkeypatch.setattr(_pg_backup, "_wheel_tool", lambda name: None)  # the wheel is installed here
    with pytest.raises(BackupFailed, match=r"pg_dump was not found: install .*postgresql-client"):
        _pg_backup.tool("pg_dump")


# -- PostgreSQL ------------------------------------------------------------------------------------


@pytest.fixture
def pg_url(request) -> str:
    """A fresh database on the test server (``tests/_postgres.py``) where pg_dump and pg_restore exist."""
    try:
        _pg_backup.tool("pg_dump"), _pg_backup.tool("pg_restore")
    except BackupFailed as exc:
        pytest.skip(f"no pg_dump/pg_restore here: {exc}")
    return request.getfixturevalue("postgres_url")


async def test_postgres_backup_and_restore_round_trip(pg_url, tmp_path):
    await _fill(PostgresStore(pg_url), 40)
    report = await backup(pg_url, tmp_path / "b.dump")
    assert report.schema_version == SCHEMA_VERSION and report.size > 0
    live = PostgresStore(pg_url)
    await live.open()
    live.put("transactions", "tx-late", {"n": -1})  # after the backup: the restore drops it
    await live.flush()
    with pytest.raises(StoreInUse, match="other session"):
        await restore(pg_url, tmp_path / "b.dump")
    await live.close()
    await restore(pg_url, tmp_path / "b.dump")
    docs, counter, version = await _contents(PostgresStore(pg_url))
    assert docs == {f"tx-{i}": {"n": i} for i in range(40)} and counter == 40 and version == SCHEMA_VERSION


async def test_postgres_restore_refuses_a_newer_schema(pg_url, tmp_path):
    import asyncpg

    await _fill(PostgresStore(pg_url), 2)
    conn = await asyncpg.connect(pg_url)
    try:
        await conn.execute("UPDATE meta SET value = $1 WHERE key = 'schema_version'", str(SCHEMA_VERSION + 1))
    finally:
        await conn.close()
    report = await backup(pg_url, tmp_path / "b.dump")  # backing up a newer store is fine
    assert report.schema_version == SCHEMA_VERSION + 1
    with pytest.raises(SchemaTooNew, match=f"schema version {SCHEMA_VERSION + 1}"):
        await restore(pg_url, tmp_path / "b.dump")


async def test_postgres_restore_refuses_a_sqlite_file(pg_url, tmp_path):
    await _fill(SqliteStore(tmp_path / "s.db"), 1)
    with pytest.raises(BackupFailed, match="not a pg_dump backup"):
        await restore(pg_url, tmp_path / "s.db")
