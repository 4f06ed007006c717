"""The layers of docs/architecture.md hold: import-linter's contracts, and the tree's shape."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "twin"


def test_import_linter_contracts_are_kept():
    lint = shutil.which("lint-imports") or str(Path(sys.executable).with_name("lint-imports"))
    done = subprocess.run([lint, "--no-cache"], cwd=ROOT, capture_output=True, text=True,
                          timeout=240)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "0 broken" in done.stdout


def test_every_subpackage_is_in_a_contract():
    text = (ROOT / "pyproject.toml").read_text()
    subpackages = sorted(p.name for p in PACKAGE.iterdir()
                         if p.is_dir() and (p / "__init__.py").exists())
    assert subpackages, "no subpackages found"
    missing = [name for name in subpackages if f'"twin.{name}' not in text]
    assert not missing, f"subpackages in no import-linter contract: {missing}"


def test_there_is_no_src_layout():
    assert not (ROOT / "src").exists()
    assert (PACKAGE / "__init__.py").exists()


def test_the_real_lab_runner_loads_neither_mujoco_nor_the_simulator():
    code = ("import sys, twin.lab.runner; "
            "bad = [m for m in sys.modules if m == 'mujoco' or m.startswith(('twin.sim', "
            "'twin.qtm', 'twin.standin'))]; print(bad); assert not bad, bad")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr


def test_only_the_physics_accessor_imports_mujoco():
    importers = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            if any(n == "mujoco" or n.startswith("mujoco.") for n in names):
                importers.append(str(path.relative_to(PACKAGE)))
    assert sorted(set(importers)) == ["robot/physics.py"]


def _is_private(name: str) -> bool:
    """A leading underscore, not a dunder (``__all__``, ``__version__`` are public)."""
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _twin_modules() -> dict[str, Path]:
    """Every module of the package by dotted name (a package by its ``__init__``)."""
    modules = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return modules


def private_name_uses(source: str, module: str, modules: set[str]) -> list[str]:
    """Where ``source`` (the module ``module``) reaches another twin module's private name:
    ``from twin.x import _name`` or ``x._name`` on a name bound to a twin module by an import
    (``import twin.x as x``, ``from twin import x``). A module's own names are its business."""
    tree = ast.parse(source)
    bound: dict[str, str] = {}  # local name -> the twin module it is bound to
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name in modules:
                    bound[alias.asname or alias.name.split(".")[0]] = (
                        alias.name if alias.asname else alias.name.split(".")[0])
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module in modules:
            for alias in node.names:
                full = f"{node.module}.{alias.name}"
                if full in modules:
                    bound[alias.asname or alias.name] = full
                elif _is_private(alias.name) and node.module != module:
                    found.append(f"line {node.lineno}: from {node.module} import {alias.name}")
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Attribute) and _is_private(node.attr)):
            continue
        target = bound.get(node.value.id) if isinstance(node.value, ast.Name) else None
        if target is None and isinstance(node.value, ast.Attribute):  # twin.x._name
            dotted = ast.unparse(node.value)
            target = dotted if dotted in modules and "twin" in bound else None
        if target is not None and target != module:
            found.append(f"line {node.lineno}: {ast.unparse(node)} ({target}.{node.attr})")
    return found


def test_no_module_imports_another_modules_private_names():
    modules = _twin_modules()
    offences = [f"{path.relative_to(ROOT)} {use}" for name, path in modules.items()
                for use in private_name_uses(path.read_text(), name, set(modules))]
    assert not offences, "private names used across modules:\n" + "\n".join(offences)


@pytest.mark.parametrize(("source", "expected"), [
    ("from twin.control.blf import _core\n", ["from twin.control.blf import _core"]),
    ("from twin.control import blf\nblf._core(1)\n", ["blf._core"]),
    ("import twin.control.blf as b\nb._core\n", ["b._core"]),
    ("import twin.control.blf\ntwin.control.blf._core\n", ["twin.control.blf._core"]),
    ("from twin.control.blf import __all__, core\nx._private\n", []),
    ("from twin.sim.loop import _own\n", []),  # the module's own name
])
def test_the_private_name_check_finds_each_form(source, expected):
    modules = {"twin", "twin.control", "twin.control.blf", "twin.sim", "twin.sim.loop"}
    found = private_name_uses(source, "twin.sim.loop", modules)
    assert len(found) == len(expected)
    assert all(e in f for e, f in zip(expected, found, strict=True))


SHADOWING = {"scenario": {"validate"}, "sweeps": {"expand"}}
"""Functions exported under the name of their own module, from before this check: callers import
the function (``from twin.scenario import validate``) and get it; ``import twin.scenario.validate
as m`` would too. Left as they are (renaming the modules would touch every importer)."""

API_PACKAGES = ("control", "controller", "law", "robot", "scenario", "trace", "sim", "recording",
                "sweeps", "fit", "lab", "qtm", "standin", "api")


@pytest.mark.parametrize("name", API_PACKAGES)
def test_a_subpackage_says_what_it_is_and_names_its_api(name):
    tree = ast.parse((PACKAGE / name / "__init__.py").read_text())
    assert ast.get_docstring(tree), f"twin.{name} has no docstring"
    declared = [node for node in tree.body if isinstance(node, ast.Assign)
                and any(isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets)]
    assert declared, f"twin.{name}/__init__.py declares no __all__"


def test_every_public_name_of_every_subpackage_resolves_and_robot_stays_light():
    """Each name of ``__all__`` resolves (the lazy ones load), and none is the name of one of
    the subpackage's own modules (``twin.x.m`` would then be that name, not the module)."""
    submodules = {name: sorted({p.stem for p in (PACKAGE / name).glob("*.py")}
                               | {p.name for p in (PACKAGE / name).iterdir()
                                  if (p / "__init__.py").exists()})
                  for name in API_PACKAGES}
    code = ("import importlib, sys\n"
            "import twin.robot\n"
            "assert 'mujoco' not in sys.modules, 'twin.robot loaded mujoco'\n"
            f"submodules, allowed = {submodules!r}, {SHADOWING!r}\n"
            f"for name in {API_PACKAGES!r}:\n"
            "    module = importlib.import_module('twin.' + name)\n"
            "    missing = [n for n in module.__all__ if not hasattr(module, n)]\n"
            "    assert not missing, (name, 'unresolved', missing)\n"
            "    hidden = set(module.__all__) & set(submodules[name]) - allowed.get(name, set())\n"
            "    assert not hidden, (name, 'exports the names of its own modules', hidden)\n"
            "assert 'mujoco' in sys.modules  # the lazy physics names did load it\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
