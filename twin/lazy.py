"""A subpackage API whose names load their modules on first use (PEP 562).

``__getattr__ = lazy_attributes(__name__, {"Name": "module", ...})`` in a subpackage's
``__init__``: ``pkg.Name`` imports ``pkg.module`` then, not when ``pkg`` is imported, so that
importing a light part of the twin never loads MuJoCo, rerun or the simulator.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_attributes(package: str, modules: Mapping[str, str]) -> Callable[[str], Any]:
    """The module ``__getattr__`` of ``package``: a name of ``modules`` (public name -> the
    module of ``package`` defining it) is imported from there; any other raises
    ``AttributeError`` as a missing attribute does."""

    def attribute(name: str) -> Any:
        if name in modules:
            return getattr(importlib.import_module(f"{package}.{modules[name]}"), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return attribute
