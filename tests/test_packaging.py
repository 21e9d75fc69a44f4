"""Every package folder is part of the distribution, and the IDL ships with it."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def test_every_package_folder_is_listed_in_pyproject():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    mapping = {folder: name for name, folder in config["package-dir"].items()}
    listed = set(config["packages"])
    found = set()
    for init in ROOT.glob("*/**/__init__.py"):
        folder = init.parent.relative_to(ROOT)
        top = folder.parts[0]
        if top not in mapping and top != "txrobot":
            continue
        prefix = mapping.get(top, top)
        found.add(".".join([prefix, *folder.parts[1:]]))
    assert found <= listed, f"missing from pyproject packages: {sorted(found - listed)}"


def test_the_idl_is_package_data():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert "*.thrift" in config["package-data"]["txrobot.idl"]


@pytest.mark.parametrize(
    ("adapter", "files"),
    [
        pytest.param(
            "smollm2-135m-r8-5ep", ("adapter_config.json", "adapter_model.safetensors"), id="default"
        ),
        pytest.param(
            "gemma3-270m-r8-5ep",
            ("adapter_config.json", "adapter_model.safetensors", "LICENSE.md", "NOTICE", "GEMMA_TERMS.html"),
            id="gemma",
        ),
    ],
)
def test_the_committed_adapters_are_package_data(adapter, files):
    # regression: a non-editable install (the Docker image) shipped no adapter, so the image
    # silently served the untuned model while a source checkout served the fine-tuned one;
    # Gemma's adapter must also carry its terms and Notice wherever it goes (Gemma terms §3.1)
    from fnmatch import fnmatch

    from txrobot.llm.backends._named_models import ADAPTERS_DIR

    patterns = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    training = ROOT / "llm" / "training"
    for file in files:
        path = ADAPTERS_DIR / adapter / file
        assert path.is_file(), path
        relative = path.relative_to(training).as_posix()
        assert any(fnmatch(relative, p) for p in patterns["txrobot.llm.training"]), relative
