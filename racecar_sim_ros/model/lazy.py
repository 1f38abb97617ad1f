"""Package exports loaded on first use (PEP 562), for the packages whose eager imports would load
numba and the kernels in every process that only needs a light submodule. No ROS imports."""
from __future__ import annotations

import importlib
import sys
import types
from typing import Callable, Mapping


class _LazyPackage(types.ModuleType):
    """A package whose submodule shares its name with one of its exports (``.screen`` and
    ``screen()``): importing the submodule leaves the export bound here, not the submodule (the
    import system sets a submodule as an attribute of its package on first import)."""

    _lazy_where: Mapping[str, str] = {}

    def __setattr__(self, name: str, value) -> None:
        if isinstance(value, types.ModuleType) and self._lazy_where.get(name) == value.__name__:
            value = getattr(value, name, value)
        super().__setattr__(name, value)


def lazy_exports(package: str, where: Mapping[str, str],
                 fallback: Callable[[str], object] | None = None) -> Callable[[str], object]:
    """Make ``package`` load each of its public names from its module (``where``: name -> module)
    on first use; returns the package's ``__getattr__`` (``fallback(name)`` for other names, else
    AttributeError)."""
    module = sys.modules[package]
    module.__class__ = _LazyPackage
    module._lazy_where = dict(where)

    def __getattr__(name: str):
        mod = where.get(name)
        if mod is None:
            if fallback is not None:
                return fallback(name)
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(mod), name)
        setattr(module, name, value)  # the next lookup is a plain attribute
        return value
    return __getattr__
