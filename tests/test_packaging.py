"""Every package folder is part of the distribution, and the IDL ships with it."""

from __future__ import annotations

import tomllib
from pathlib import Path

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


def test_the_default_adapter_is_package_data():
    # regression: a non-editable install (the Docker image) shipped no adapter, so the image
    # silently served the untuned model while a source checkout served the fine-tuned one
    from fnmatch import fnmatch

    from txrobot.llm.backends._default_adapter import DEFAULT_ADAPTER

    patterns = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    training = ROOT / "llm" / "training"
    for file in ("adapter_config.json", "adapter_model.safetensors"):
        relative = (DEFAULT_ADAPTER / file).relative_to(training).as_posix()
        assert any(fnmatch(relative, p) for p in patterns["txrobot.llm.training"]), relative
