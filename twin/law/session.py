"""Laws handed over as Python objects (a notebook cell's function or class), not by reference.

``controller.law`` is a string in every file the twin writes. A law object is turned into one:
``"module:qualname"`` when that names the very object (an importable module's law), otherwise
it is registered here under ``"__main__:<qualname>"`` (what a notebook or script defines). The
registry travels to sweep workers by value (``cloudpickle``): ``export_laws`` in the parent,
``install_laws`` in the worker, before the run resolves its law. A registered law is only as
reproducible as the session that defined it; ``scenario.toml`` names it, so a later
``twin run`` of that file says it cannot find ``__main__:<name>``.
"""

from __future__ import annotations

import importlib
import inspect
import pickle
from typing import Any

from twin.errors import ScenarioError

KEY = "controller.law"
_REGISTRY: dict[str, Any] = {}


def _named_object(module_name: str, qualname: str) -> Any:
    try:
        target: Any = importlib.import_module(module_name)
    except Exception:  # the module's own code may raise anything
        return None
    for part in qualname.split("."):
        target = getattr(target, part, None)
    return target


def law_reference(law: Any) -> str:
    """The ``controller.law`` string for ``law``: a string stays as it is; a function or class
    becomes ``module:qualname`` (registered here when its module is ``__main__``)."""
    if isinstance(law, str):
        return law
    if not (inspect.isfunction(law) or inspect.isclass(law)):
        raise ScenarioError(KEY, law, "must be a string, or a Python function or class defined "
                            "for the purpose (law(m) or Law(params, context))")
    module, qualname = getattr(law, "__module__", None), getattr(law, "__qualname__", "")
    if not module or "<" in qualname:
        raise ScenarioError(KEY, law, "a lambda or a function defined inside another one has "
                            "no name to record: define it at the top level of a cell or module")
    if module != "__main__" and _named_object(module, qualname) is law:
        return f"{module}:{qualname}"
    reference = f"__main__:{qualname}"
    _REGISTRY[reference] = law
    return reference


def registered_law(reference: str) -> Any:
    """The object registered under ``reference``, or None."""
    return _REGISTRY.get(reference)


def export_laws() -> bytes:
    """The registry by value (``cloudpickle``), for ``install_laws`` in another process."""
    import cloudpickle

    return cloudpickle.dumps(dict(_REGISTRY))


def install_laws(blob: bytes) -> None:
    """Register the laws ``export_laws`` packed (in a sweep worker, before its runs)."""
    _REGISTRY.update(pickle.loads(blob))
