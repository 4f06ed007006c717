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
MAX_LINES = 300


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


def _first_paragraph(path: Path) -> str:
    doc = ast.get_docstring(ast.parse(path.read_text())) or ""
    return doc.split("\n\n")[0]


MODULES = sorted(PACKAGE.rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_modules_stay_small_or_say_why(path):
    lines = path.read_text().count("\n")
    if lines <= MAX_LINES:
        return
    why = _first_paragraph(path).lower()
    assert "one file" in why, (f"{path.relative_to(ROOT)} has {lines} lines (> {MAX_LINES}); its "
                               "docstring's first paragraph does not say why it must be one file")
