"""``txrobot backup PATH`` and ``txrobot restore PATH``: the store ``txrobot up`` uses, to a file and back.

The store is chosen as ``txrobot up`` chooses it (:func:`~txrobot.shared.store.environment_url`):
``TXROBOT_DATABASE_URL`` if set, else the SQLite file in ``--state-dir`` (``TXROBOT_STATE_DIR``,
default ``.state``). A backup may run while txrobot runs; a restore refuses to.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
from pathlib import Path

__all__ = ["BACKUP_COMMANDS", "add_backup_commands", "run_backup_command"]

#: The top-level commands this module handles.
BACKUP_COMMANDS = ("backup", "restore")


def add_backup_commands(commands: argparse._SubParsersAction) -> None:
    """Add ``backup`` and ``restore`` to the ``txrobot`` parser."""
    backup = commands.add_parser(
        "backup", help="copy the store (SQLite or PostgreSQL) to a file; safe while txrobot runs"
    )
    backup.add_argument("path", type=Path, help="the backup file to write")
    backup.add_argument("--overwrite", action="store_true", help="replace the file if it exists")
    restore = commands.add_parser("restore", help="replace the store with a backup (txrobot must be stopped)")
    restore.add_argument("path", type=Path, help="the backup file to read")
    for parser in (backup, restore):
        parser.add_argument(
            "--state-dir",
            type=Path,
            default=None,
            help="the state directory holding the SQLite store (TXROBOT_STATE_DIR, default .state); "
            "TXROBOT_DATABASE_URL names a PostgreSQL store instead",
        )


def run_backup_command(args: argparse.Namespace) -> int:
    """Run ``backup`` or ``restore``; 0 on success, 1 with the reason on stderr otherwise."""
    from txrobot.shared.store import StoreError, backup, environment_url, restore

    url = environment_url(args.state_dir)
    try:
        if args.command == "backup":
            report = asyncio.run(backup(url, args.path, overwrite=args.overwrite))
            size = _size(report.size)
            done = f"{report.store} -> {report.path} ({size}, schema version {report.schema_version})"
        else:
            report = asyncio.run(restore(url, args.path))
            done = (
                f"{report.path} -> {report.store} (schema version {report.schema_version}); start txrobot up"
            )
    except StoreError as exc:
        print(f"txrobot {args.command}: {exc}", file=sys.stderr)
        return 1
    print(f"txrobot {args.command}: {done}")
    return 0


def _size(size: int) -> str:
    return f"{size:,} bytes" if size < 1 << 20 else f"{size / (1 << 20):,.1f} MiB"
