"""The drift guard: a compiled loop built from other sources than those on disk never runs.

The fingerprint ignores docstrings, comments and layout and catches any change of code; a
checkout whose BLF law (or ``_loop.c``) was edited after the build runs the Python loop under
``engine = "auto"``, says why, and refuses ``--engine compiled``.
"""

from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from twin.paths import REPO_ROOT
from twin.scenario import load_scenario
from twin.sim.compiled import fingerprint
from twin.sim.compiled import glue as compiled_loop
from twin.sim.loop import run_scenario

from .conftest import PAPER_MULTI, UNDER_CI, requires_compiled_loop

LAW_FILE, LAW_FUNCTION = "control/blf.py", "blf_core_scalar"
KAPPA_TERM = "p.kappa * c / gap"
SHORT = "duration_s=10"

FUNCTION = '''
def f(x):
    """Docstring."""
    return x + 1  # a comment
'''


def test_docstrings_comments_and_layout_do_not_count():
    reworded = FUNCTION.replace('"""Docstring."""', '"""Another docstring, longer."""')
    relaid = reworded.replace("# a comment", "").replace("x + 1", "x  +  1")
    assert fingerprint.python_item_hash(relaid, "f") == fingerprint.python_item_hash(FUNCTION, "f")


def test_any_change_of_code_counts():
    edited = FUNCTION.replace("x + 1", "x + 2")
    assert fingerprint.python_item_hash(edited, "f") != fingerprint.python_item_hash(FUNCTION, "f")
    assert fingerprint.python_item_hash(FUNCTION, "g") == fingerprint.MISSING


def test_c_comments_do_not_count_and_c_code_does():
    code = "int f(int x) { return x + 1; } /* why */\n"
    assert fingerprint.c_source_hash(code) == fingerprint.c_source_hash(
        "// a new comment\nint f(int x) {\n    return x + 1;\n}\n")
    assert fingerprint.c_source_hash(code) != fingerprint.c_source_hash(code.replace("1", "2"))


def test_every_mirrored_item_exists():
    current = compiled_loop.source_fingerprint()
    missing = [key for key, value in current.items() if value == fingerprint.MISSING]
    assert missing == []


@requires_compiled_loop
def test_this_checkout_runs_a_current_compiled_loop():
    assert compiled_loop.available()
    assert compiled_loop.drift() == []
    timing = run_scenario(load_scenario(PAPER_MULTI, ["duration_s=2"])).summary["timing"]
    assert timing["engine"] == "compiled"
    assert timing["fingerprint"]["sources"] == timing["fingerprint"]["built"]


def test_the_extension_is_built_under_ci():
    if not UNDER_CI:
        pytest.skip("only CI=true requires the extension")
    assert compiled_loop.available(), "CI must build the compiled loop"


def _copy_checkout(tmp_path: Path) -> Path:
    """The package (with its built extension), models and scenarios, as a second checkout."""
    root = tmp_path / "checkout"
    shutil.copytree(REPO_ROOT / "twin", root / "twin",
                    ignore=shutil.ignore_patterns("__pycache__"))
    for folder in ("models", "scenarios"):
        shutil.copytree(REPO_ROOT / folder, root / folder)
    (root / "logs").mkdir()
    return root


def _twin(root: Path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(root)}
    return subprocess.run([sys.executable, "-m", "twin.cli", *args], cwd=root, env=env,
                          capture_output=True, text=True, timeout=120)


def _edit_function(path: Path, function: str, old: str, new: str) -> None:
    """Replace ``old`` by ``new`` inside the module-level function ``function`` only."""
    text = path.read_text()
    node = next(n for n in ast.parse(text).body
                if isinstance(n, ast.FunctionDef) and n.name == function)
    lines = text.splitlines(keepends=True)
    body = "".join(lines[node.lineno - 1:node.end_lineno])
    assert body.count(old) == 1, f"{old!r} should occur once in {function}"
    lines[node.lineno - 1:node.end_lineno] = [body.replace(old, new)]
    path.write_text("".join(lines))


@requires_compiled_loop
def test_an_edited_law_runs_as_edited_and_the_summary_says_why(tmp_path):
    root = _copy_checkout(tmp_path)
    _edit_function(root / "twin" / LAW_FILE, LAW_FUNCTION, KAPPA_TERM, "2.0 * " + KAPPA_TERM)
    done = _twin(root, "run", "--no-record", "--no-expect", "--quiet", "--set", SHORT,
                 "--out", str(tmp_path / "edited"))
    assert done.returncode == 0, done.stderr
    notes = [line for line in done.stderr.splitlines() if line.startswith("twin: note:")]
    assert len(notes) == 1 and f"{LAW_FILE}:{LAW_FUNCTION}" in notes[0], done.stderr
    summary = json.loads((tmp_path / "edited" / "summary.json").read_text())
    assert summary["timing"]["engine"] == "python"
    assert f"{LAW_FILE}:{LAW_FUNCTION}" in summary["timing"]["changed_since_build"]
    assert "stale" in summary["timing"]["engine_reason"]
    original = run_scenario(load_scenario(PAPER_MULTI, [SHORT]), engine="python").summary
    edited_python = _twin(root, "run", "--no-record", "--no-expect", "--quiet", "--set", SHORT,
                          "--engine", "python", "--out", str(tmp_path / "python"))
    assert edited_python.returncode == 0, edited_python.stderr
    by_python = json.loads((tmp_path / "python" / "summary.json").read_text())
    assert summary["min_range_m"] == by_python["min_range_m"] != original["min_range_m"]


@requires_compiled_loop
def test_a_stale_build_refuses_engine_compiled_before_any_folder(tmp_path):
    root = _copy_checkout(tmp_path)
    c_source = root / "twin" / fingerprint.C_SOURCE
    c_source.write_text(c_source.read_text().replace("enum { CAPTURE = 0,", "enum {CAPTURE=0,", 1)
                        + "\nstatic int twin_unused_edit(void) { return 1; }\n")
    out = tmp_path / "refused"
    done = _twin(root, "run", "--no-record", "--set", SHORT, "--engine", "compiled",
                 "--out", str(out))
    assert done.returncode == 2, done.stderr
    assert "engine = 'compiled'" in done.stderr and fingerprint.C_SOURCE in done.stderr
    assert "Traceback" not in done.stderr
    assert not out.exists()


def test_a_docstring_edit_of_the_law_keeps_the_build_current(tmp_path):
    root = _copy_checkout(tmp_path)
    law = root / "twin" / LAW_FILE
    text = law.read_text()
    law.write_text(text.replace('"""', '"""Reworded. ', 1) + "\n# a trailing comment\n")
    built = compiled_loop.source_fingerprint()
    current = fingerprint.compute(root / "twin", built)
    assert current[LAW_FILE + fingerprint.RAW] != built[LAW_FILE + fingerprint.RAW]
    assert fingerprint.changed(built, current) == []
    _edit_function(law, LAW_FUNCTION, KAPPA_TERM, "2.0 * " + KAPPA_TERM)
    assert fingerprint.changed(built, fingerprint.compute(root / "twin", built)) == [
        f"{LAW_FILE}:{LAW_FUNCTION}"]
