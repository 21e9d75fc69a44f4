"""Packages whose exported names are imported on first use.

A package calls :func:`lazy_exports` with where each of its names lives, so
importing the package (or one light submodule of it) does not import the
heavy ones (MuJoCo, torch). The names stay the package's attributes:
``from package import Name`` and ``package.Name`` import ``Name``'s home then.
"""

from __future__ import annotations

import importlib
import sys
import types
from collections.abc import Iterable, Mapping
from typing import Any

__all__ = ["lazy_exports"]


def lazy_exports(package: str, homes: Mapping[str, Iterable[str]]) -> None:
    """Export from ``package`` the names of each home module (relative, e.g. ``".world"``), lazily."""
    module = sys.modules[package]
    module.__dict__["_lazy_homes"] = {name: home for home, names in homes.items() for name in names}
    module.__class__ = _LazyPackage


class _LazyPackage(types.ModuleType):
    """A package module whose missing exported names are imported from their homes."""

    def __getattr__(self, name: str) -> Any:
        home = self.__dict__["_lazy_homes"].get(name)
        if home is None:
            raise AttributeError(f"module {self.__name__!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(home, self.__name__), name)
        self.__dict__[name] = value
        return value

    def __setattr__(self, name: str, value: Any) -> None:
        # The import system sets a loaded submodule as its package's attribute; where an exported
        # name is the submodule's name (``twin.twin_map``), the name wins, as with eager imports.
        if (
            isinstance(value, types.ModuleType)
            and value.__name__ == f"{self.__name__}.{name}"
            and name in self.__dict__["_lazy_homes"]
        ):
            value = getattr(importlib.import_module(self.__dict__["_lazy_homes"][name], self.__name__), name)
        super().__setattr__(name, value)

    def __dir__(self) -> list[str]:
        return sorted({*self.__dict__, *self.__dict__["_lazy_homes"]})
