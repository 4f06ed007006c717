"""The layers of docs/architecture.md hold: import-linter's contracts, and the tree's shape."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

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
