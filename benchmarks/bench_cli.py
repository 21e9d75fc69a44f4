"""Start-up time of the ``txrobot`` command-line tool, at the working tree and at a baseline revision.

Run from the repository root::

    .venv/bin/python benchmarks/bench_cli.py               # 10 runs of each command
    .venv/bin/python benchmarks/bench_cli.py --runs 3      # shorter
    .venv/bin/python benchmarks/bench_cli.py --base HEAD~1 # another baseline revision

Every command is a fresh ``python`` subprocess (the project's interpreter,
``sys.executable``), timed from start to exit with ``time.perf_counter()``:

* ``python -c pass``: the floor (interpreter start-up, ``site``, the venv's
  ``.pth`` files);
* ``txrobot --help``, ``txrobot status --help``, ``submit --help``,
  ``events --help`` and ``estop --help`` at the **working tree** (the
  editable install), run as ``python -c "import sys; from txrobot.cli import
  main; sys.exit(main())" ARGS`` — the body of the installed ``txrobot``
  console script;
* the same commands at the **baseline** revision (``--base``): it is checked
  out with ``git worktree add --detach`` into a temporary folder (removed
  afterwards), and a ``site/txrobot`` folder mirrors the package layout of
  its ``pyproject.toml`` (``[tool.setuptools.package-dir]``: ``txrobot.llm``
  = ``llm/`` ...) with symbolic links; it goes first on ``PYTHONPATH``.

Before timing, each command runs once unmeasured under a probe that checks
that every ``txrobot`` module came from the tree it is meant to measure (the
run fails otherwise) and records which of torch, transformers, mujoco and
outlines were imported. Then ``--runs`` rounds run every command once each,
interleaved (the order rotates by one per round), and the probes run again:
their findings are printed, with a warning if they changed during the run
(someone edited the working tree meanwhile). All subprocesses run in
the temporary folder with ``PYTHONPATH`` unset except for the baseline, and
otherwise this process's environment: with ``PYTHONDONTWRITEBYTECODE`` set
(as on the project's shared machines) neither tree keeps ``.pyc`` files of
its own sources, so both compile the project modules they import on every
run (a small part of the baseline's time; installed packages keep theirs).
Figures are the median and the minimum over the runs; "x floor" is the
median over ``python -c pass``'s median, "speed-up" the baseline's median
over the working tree's. The machine is shared and noisy: read ratios. This
script never asserts a timing.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
import tomllib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from _stats import TIMES, Cell, load_line, machine_line, median, print_table

REPO = Path(__file__).resolve().parent.parent
DEFAULT_BASE = "98f1e0a9fe0ba4e6b5a8144996e98f90885b7ae8"
HEAVY = ("torch", "transformers", "mujoco", "outlines")
"""Modules ``--help`` should not need."""
SUBCOMMANDS: tuple[tuple[str, ...], ...] = ((), ("status",), ("submit",), ("events",), ("estop",))
ENTRY = "import sys; from txrobot.cli import main; sys.exit(main())"
"""The body of the ``txrobot`` console script (``txrobot.cli:main``)."""
PROBE = """\
import contextlib, io, json, sys
root, heavy, argv = sys.argv[1], sys.argv[2].split(","), sys.argv[3:]
from txrobot.cli import main
with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):
    main(argv)
import txrobot
loaded = {name: getattr(module, "__file__", None) for name, module in list(sys.modules.items())}
outside = sorted(
    f"{name} ({path})" for name, path in loaded.items()
    if name.partition(".")[0] == "txrobot" and path is not None and not path.startswith(root)
)
print(json.dumps({"txrobot": txrobot.__file__, "outside": outside, "modules": len(loaded),
                  "heavy": [name for name in heavy if name in loaded]}))
"""
"""``python -c PROBE ROOT HEAVY,... ARGS``: runs ``main(ARGS)`` quietly, then reports (JSON) where
txrobot came from, the txrobot modules not under ROOT, how many modules and which HEAVY ones got loaded."""


def _env(pythonpath: str | None) -> dict[str, str]:
    """This process's environment, with ``PYTHONPATH`` replaced by ``pythonpath`` (or unset)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    if pythonpath is not None:
        env["PYTHONPATH"] = pythonpath
    return env


@dataclass(frozen=True)
class Tree:
    """Where ``txrobot`` is imported from: every one of its modules must lie under ``root``."""

    label: str
    root: Path
    pythonpath: str | None = None

    @property
    def prefix(self) -> str:
        return f"{self.root}{os.sep}"


@dataclass
class Command:
    """One command line, run again and again; its wall times in seconds."""

    label: str
    argv: list[str]
    tree: Tree | None
    args: tuple[str, ...] = ()
    """The ``txrobot`` arguments in ``argv``."""
    times: list[float] = field(default_factory=list)

    @property
    def env(self) -> dict[str, str]:
        return _env(self.tree.pythonpath if self.tree else None)

    @property
    def where(self) -> str:
        return self.tree.label if self.tree else "-"


@dataclass(frozen=True)
class Probe:
    """What one probe run of a command found."""

    heavy: list[str]
    modules: int


def _git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(REPO), *args], check=True, capture_output=True, text=True).stdout


def _package_dirs(tree: Path) -> dict[str, str]:
    """``[tool.setuptools.package-dir]`` of the tree's pyproject.toml."""
    with (tree / "pyproject.toml").open("rb") as file:
        config = tomllib.load(file)
    return config.get("tool", {}).get("setuptools", {}).get("package-dir", {})


def _mirror(tree: Path, site: Path) -> None:
    """``site/txrobot``: links to ``tree/txrobot``'s entries and to each mapped subpackage folder."""
    package = site / "txrobot"
    package.mkdir(parents=True)
    for entry in sorted((tree / "txrobot").iterdir()):
        if entry.name != "__pycache__":
            (package / entry.name).symlink_to(entry)
    for name, folder in _package_dirs(tree).items():
        sub = name.removeprefix("txrobot.")
        if sub == name or "." in sub or (package / sub).exists():
            raise SystemExit(f"bench_cli: cannot mirror package-dir {name!r} = {folder!r}")
        (package / sub).symlink_to(tree / folder)


@contextlib.contextmanager
def baseline(rev: str, folder: Path) -> Iterator[Path]:
    """Check ``rev`` out under ``folder`` as a detached worktree; yield its mirrored site folder."""
    tree, site = folder / "worktree", folder / "site"
    _git("worktree", "add", "--detach", "--quiet", str(tree), rev)
    try:
        _mirror(tree, site)
        yield site
    finally:
        with contextlib.suppress(subprocess.CalledProcessError):
            _git("worktree", "remove", "--force", str(tree))
        _git("worktree", "prune")


def _run(command: Command, cwd: Path, argv: Sequence[str] | None = None) -> str:
    """Run the command (or ``argv`` in its environment) in ``cwd``; its output, or exit on failure."""
    result = subprocess.run(
        argv or command.argv, cwd=cwd, env=command.env, capture_output=True, text=True, check=False
    )
    if result.returncode != 0:
        raise SystemExit(f"bench_cli: {command.label} ({command.where}) failed:\n{result.stderr}")
    return result.stdout


def probe(command: Command, cwd: Path) -> Probe:
    """Run the command once under :data:`PROBE`; exit unless txrobot came from the command's tree."""
    assert command.tree is not None
    prefix = command.tree.prefix
    output = _run(command, cwd, [sys.executable, "-c", PROBE, prefix, ",".join(HEAVY), *command.args])
    report = json.loads(output.splitlines()[-1])
    if not str(report["txrobot"]).startswith(prefix) or report["outside"]:
        raise SystemExit(
            f"bench_cli: {command.label} at {command.where} imported txrobot from {report['txrobot']}; "
            f"modules outside {prefix}: {report['outside']}"
        )
    return Probe(report["heavy"], report["modules"])


def time_all(commands: list[Command], runs: int, cwd: Path) -> None:
    """``runs`` rounds, each command once a round, the order rotated by one per round."""
    for round_number in range(runs):
        shift = round_number % len(commands)
        for command in commands[shift:] + commands[:shift]:
            started = time.perf_counter()
            _run(command, cwd)
            command.times.append(time.perf_counter() - started)


def _commands(trees: list[Tree]) -> list[Command]:
    floor = Command("python -c pass", [sys.executable, "-c", "pass"], None)
    helps = [(*sub, "--help") for sub in SUBCOMMANDS]
    return [floor] + [
        Command(" ".join(["txrobot", *args]), [sys.executable, "-c", ENTRY, *args], tree, args)
        for args in helps
        for tree in trees
    ]


def _print_imports(commands: list[Command], probes: list[Probe]) -> None:
    rows: list[list[Cell]] = [
        [c.label, c.where, *("yes" if m in p.heavy else "no" for m in HEAVY), p.modules]
        for c, p in zip(commands, probes, strict=True)
    ]
    print_table(
        ["command", "tree", *HEAVY, "modules loaded"],
        rows,
        title="Heavy modules imported: sys.modules once the command is done (probe run after the timed runs)",
    )


def _print_times(commands: list[Command], runs: int) -> None:
    floor = median(commands[0].times)
    base = {c.label: median(c.times) for c in commands if c.where.startswith("base")}
    rows: list[list[Cell]] = []
    for command in commands:
        mid = median(command.times)
        speed_up = base[command.label] / mid if command.where == "working tree" else None
        rows.append([command.label, command.where, mid, min(command.times), mid / floor, speed_up])
    print_table(
        ["command", "tree", "median s", "min s", f"{TIMES} floor", f"speed-up {TIMES}"],
        rows,
        title=f"Start-up: wall time of a fresh process, {runs} runs each, interleaved; {TIMES} floor = "
        "median / median of 'python -c pass'; speed-up = baseline median / working-tree median",
        formats=[None, None, ".3f", ".3f", ".2f", ".2f"],
    )


def _describe_working_tree() -> str:
    head = _git("rev-parse", "--short", "HEAD").strip()
    dirty = " + uncommitted changes" if _git("status", "--porcelain", "--untracked-files=no").strip() else ""
    return f"{REPO} at {head}{dirty}"


def main(args: argparse.Namespace) -> None:
    rev = _git("rev-parse", "--verify", f"{args.base}^{{commit}}").strip()
    print("bench_cli: start-up time of the txrobot command-line tool")
    print(machine_line())
    print(f"working tree: {_describe_working_tree()}; baseline: {rev}; interpreter {sys.executable}")
    print(load_line("start"))
    if os.environ.get("PYTHONDONTWRITEBYTECODE"):
        print(
            "PYTHONDONTWRITEBYTECODE is set: neither tree keeps .pyc files, each run compiles what it imports"
        )
    with tempfile.TemporaryDirectory(prefix="bench_cli-") as name:
        folder = Path(os.path.realpath(name))
        with baseline(rev, folder) as site:
            trees = [Tree("working tree", REPO), Tree(f"base {rev[:7]}", site, str(site))]
            commands = _commands(trees)
            _run(commands[0], folder)  # unmeasured, like the probes
            before = [probe(c, folder) for c in commands[1:]]
            time_all(commands, args.runs, folder)
            after = [probe(c, folder) for c in commands[1:]]
    _print_imports(commands[1:], after)
    _print_times(commands, args.runs)
    print(load_line("end"))
    if before != after:
        print(
            "WARNING: the imports changed during the run (was the working tree edited?): the timings mix both"
        )


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=10, help="timed runs of each command")
    parser.add_argument("--base", default=DEFAULT_BASE, help="baseline git revision")
    parser.add_argument("--quick", action="store_true", help="smoke run: 2 runs of each command")
    args = parser.parse_args(argv)
    if args.quick:
        args.runs = min(args.runs, 2)
    if args.runs < 1:
        parser.error("--runs must be at least 1")
    return args


if __name__ == "__main__":
    began = time.perf_counter()
    main(parse_args())
    print(f"\ntotal wall time {time.perf_counter() - began:.1f} s")
