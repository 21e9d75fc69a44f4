"""The layers import downwards only: shared/ is the bottom, llm/ and twin/ stand on it, services/ on top.

Checking an LLM answer loads no physics engine and no neural-network
library, and the Loomo test double no physics engine.
"""

from __future__ import annotations

import ast
import subprocess
import sys
import tomllib
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
_PACKAGE_DIRS = {
    folder: package
    for package, folder in tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"][
        "package-dir"
    ].items()
}


def module_name(path: Path) -> str:
    """The installed name of a source file, e.g. ``llm/runner/config.py`` -> ``txrobot.llm.runner.config``."""
    folder, *rest = path.relative_to(ROOT).with_suffix("").parts
    parts = [_PACKAGE_DIRS[folder], *rest]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(source: str, module: str, *, is_package: bool = False) -> Iterator[str]:
    """Every module ``source`` (the code of ``module``) imports, relative imports made absolute.

    ``from A import b`` yields ``A`` and ``A.b`` (``b`` may be a submodule).
    """
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1])
                target = ".".join(filter(None, [base, node.module]))
            else:
                target = node.module or ""
            yield target
            yield from (f"{target}.{alias.name}" for alias in node.names)


def forbidden_imports(folder: str, forbidden: tuple[str, ...]) -> list[str]:
    found = []
    for path in sorted((ROOT / folder).rglob("*.py")):
        name = module_name(path)
        imports = imported_modules(path.read_text(), name, is_package=path.name == "__init__.py")
        found += [
            f"{path.relative_to(ROOT)}: {target}"
            for target in sorted(set(imports))
            if any(target == bad or target.startswith(bad + ".") for bad in forbidden)
        ]
    return found


@pytest.mark.parametrize(
    ("module", "heavy"),
    [
        pytest.param("txrobot.llm.parsing", ("mujoco", "torch"), id="answer-checks"),
        pytest.param("txrobot.llm", ("mujoco", "torch"), id="llm-package"),
        pytest.param("txrobot.twin.fake_loomo", ("mujoco", "torch"), id="fake-loomo"),
        pytest.param("txrobot.shared.catalogue", ("mujoco", "torch"), id="catalogue"),
    ],
)
def test_importing_a_light_module_loads_no_heavy_library(module, heavy):
    code = f"import sys, {module}; print(sorted(set({heavy!r}) & set(sys.modules)))"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"


SERVICES, TWIN, LLM = "txrobot.services", "txrobot.twin", "txrobot.llm"


@pytest.mark.parametrize(
    ("folder", "forbidden"),
    [
        pytest.param("llm", (SERVICES, TWIN), id="llm-on-shared-only"),
        pytest.param("twin", (SERVICES,), id="twin-below-services"),
        pytest.param("shared", (SERVICES, TWIN, LLM), id="shared-at-the-bottom"),
    ],
)
def test_a_layer_imports_nothing_above_it(folder, forbidden):
    assert forbidden_imports(folder, forbidden) == []


@pytest.mark.parametrize(
    ("module", "is_package", "source", "expected"),
    [
        pytest.param("txrobot.llm.parsing", False, "from ..twin import FakeLoomo", TWIN, id="climbs"),
        pytest.param("txrobot.llm.runner", True, "from ...twin import x", TWIN, id="from-init"),
        pytest.param("txrobot.llm.runner.x", False, "from ... import twin", TWIN, id="bare-from"),
        pytest.param("txrobot.llm.x", False, "from .backends import base", f"{LLM}.backends", id="within"),
        pytest.param(
            "txrobot.llm.x", False, "import txrobot.services.chat", f"{SERVICES}.chat", id="absolute"
        ),
        pytest.param(
            "txrobot.llm.x", False, "def f():\n    from txrobot import twin", TWIN, id="in-a-function"
        ),
    ],
)
def test_imports_are_resolved_to_their_absolute_module(module, is_package, source, expected):
    assert expected in set(imported_modules(source, module, is_package=is_package))


_HEAVY = ("torch", "transformers", "mujoco", "outlines")
_NOWHERE = ("--url", "http://127.0.0.1:9", "--timeout", "1")  # a closed port: the command fails fast


@pytest.mark.parametrize(
    "argv",
    [
        pytest.param(["--help"], id="help"),
        pytest.param(["status", "--help"], id="status-help"),
        pytest.param(["status", *_NOWHERE], id="status"),
        pytest.param(["submit", "-", *_NOWHERE], id="submit"),
        pytest.param(["events", *_NOWHERE, "--count", "1"], id="events"),
        pytest.param(["estop", *_NOWHERE], id="estop"),
        pytest.param(["eval", "--help"], id="eval-help"),
        pytest.param(["train", "--help"], id="train-help"),
    ],
)
def test_the_client_commands_load_no_heavy_library(argv, tmp_path):
    """Regression: ``txrobot --help`` took 2.7 s because the CLI imported torch (through the LLM setup)."""
    code = (
        "import sys\nfrom txrobot.cli import main\n"
        f"try:\n    main({argv!r})\nexcept SystemExit:\n    pass\n"
        f"print(sorted(set({_HEAVY!r}) & set(sys.modules)))"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, input="{}", cwd=tmp_path
    )
    assert result.stdout.strip().splitlines()[-1] == "[]", result.stderr
