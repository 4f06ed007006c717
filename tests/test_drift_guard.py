"""The drift guard: a compiled loop built from other sources than those on disk never runs.

The fingerprint is the closure of what the C code mirrors (every name it uses, transitively,
inside ``twin``); it ignores docstrings, comments and layout and catches any change of code; a
checkout whose mirrored code (or ``_loop.c``) was edited after the build runs the Python loop
under ``engine = "auto"``, says why, and refuses ``--engine compiled``. What the C code reads
from the live objects (the law's params, the stop command, the clock's units) needs no rebuild:
edited in-process, both loops compute the edited answer.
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

from twin.paths import REPO_ROOT, SCENARIOS_DIR
from twin.robot.drive import WheelCommand
from twin.robot.hardware import SPEED_UNIT_MPS
from twin.scenario import load_scenario
from twin.sim.compiled import fingerprint
from twin.sim.compiled import glue as compiled_loop
from twin.sim.loop import run_scenario

from .conftest import PAPER_MULTI, UNDER_CI, requires_compiled_loop

LAW_FILE, LAW_FUNCTION = "control/blf.py", "blf_core_scalar"
KAPPA_TERM = "p.kappa * c / gap"
SHORT = "duration_s=10"
PACKAGE = REPO_ROOT / "twin"
LAB_NOISY = SCENARIOS_DIR / "lab_noisy.toml"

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


def test_the_closure_resolves_every_name_its_items_use():
    """Every name a mirrored item uses, transitively, is hashed or on SHARED with a reason;
    every attribute on an object the closure cannot name is a member of one of its classes or
    listed (``EXTERNAL_ATTRIBUTES``)."""
    found = fingerprint.closure(PACKAGE)
    assert found.unresolved == {}
    assert [key for key, value in found.items.items() if value == fingerprint.MISSING] == []
    assert set(fingerprint.ROOTS) <= set(found.items)


def test_the_closure_reaches_what_the_list_missed():
    """The three names of issue 20 that the hand-kept list did not hash, and the constants the
    C code takes from the objects, are in the closure; ``blf_params_for`` (no loop's path) is
    not."""
    items = fingerprint.closure(PACKAGE).items
    for key in ("robot/drive.py:STOP", "law/binding.py:law_params", "units.py:NS_PER_S",
                "control/bearing.py:TWO_PI", "control/blf.py:DEFAULT_BARRIER_FLOOR",
                "law/builtin.py:BLFLaw", "robot/hardware.py:SPEED_UNIT_MPS"):
        assert key in items, key
    assert not any(key.startswith("scenario/design.py:") for key in items)


def test_every_shared_name_exists_and_gives_its_reason():
    for key, reason in fingerprint.SHARED.items():
        relative, _, name = key.partition(":")
        source = (PACKAGE / relative).read_text()
        assert fingerprint.python_item_hash(source, name) != fingerprint.MISSING, key
        assert len(reason.split()) >= 5, key


def _package_copy(tmp_path: Path) -> Path:
    root = tmp_path / "twin"
    shutil.copytree(PACKAGE, root, ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    return root


def test_a_mirrored_item_that_starts_using_an_unknown_name_is_caught(tmp_path):
    """A new attribute on an object the closure cannot name is unresolved (the test above
    would fail); a new module constant is followed and hashed."""
    root = _package_copy(tmp_path)
    drive = root / "robot" / "drive.py"
    _edit_function(drive, "unicycle_to_wheels", "half = 0.5 * turn_rate_radps * WHEEL_BASE_M",
                   "half = 0.5 * turn_rate_radps.twin_gain * WHEEL_BASE_M * TRIM")
    drive.write_text(drive.read_text() + "\nTRIM = 1.0\n")
    found = fingerprint.closure(root)
    assert found.unresolved == {"twin_gain": {"robot/drive.py:unicycle_to_wheels"}}
    assert "robot/drive.py:TRIM" in found.items
    built = compiled_loop.source_fingerprint()
    assert fingerprint.changed(built, fingerprint.compute(root, built)) == [
        "robot/drive.py:TRIM", "robot/drive.py:unicycle_to_wheels"]


def test_a_name_reached_through_a_dotted_module_path_is_followed(tmp_path):
    """``import twin.robot.hardware`` inside a mirrored function, then
    ``twin.robot.hardware.NAME``: the constant is in the closure."""
    root = _package_copy(tmp_path)
    drive = root / "robot" / "drive.py"
    _edit_function(drive, "unicycle_to_wheels", "    half = 0.5 * turn_rate_radps * WHEEL_BASE_M",
                   "    import twin.robot.hardware\n\n"
                   "    half = 0.5 * turn_rate_radps * twin.robot.hardware.WHEEL_RADIUS_M")
    found = fingerprint.closure(root)
    assert "robot/hardware.py:WHEEL_RADIUS_M" in found.items and found.unresolved == {}


EDITS = {
    "STOP": ("robot/drive.py", None, "STOP = WheelCommand(0, 0, 0.0, 0.0, False)",
             "STOP = WheelCommand(40, 40, 40 * SPEED_UNIT_MPS, 40 * SPEED_UNIT_MPS, False)"),
    "barrier floor": ("scenario/design.py", "blf_params_for", "return law.params",
                      "return type(law.params)(law.params.circles, law.params.speed_mps, "
                      "law.params.delta, law.params.kappa, law.params.direction, 0.5)"),
    "kappa": ("law/binding.py", "law_params", '"kappa": c.kappa', '"kappa": 2.0 * c.kappa'),
}
"""Issue 20's three edits that the default run used to ignore: (file, function or None for
the module, old, new)."""


def test_the_issues_edits_change_the_fingerprint_exactly_where_a_loop_uses_them(tmp_path):
    built = compiled_loop.source_fingerprint()
    expected = {"STOP": ["robot/drive.py:STOP"], "barrier floor": [],
                "kappa": ["law/binding.py:law_params"]}
    for name, (relative, function, old, new) in EDITS.items():
        root = _package_copy(tmp_path / name.replace(" ", "_"))
        _apply(root / relative, function, old, new)
        assert fingerprint.changed(built, fingerprint.compute(root, built)) == expected[name]


def _apply(path: Path, function: str | None, old: str, new: str) -> None:
    if function is not None:
        _edit_function(path, function, old, new)
    else:
        text = path.read_text()
        assert text.count(old) == 1, old
        path.write_text(text.replace(old, new))


def _summary(root: Path, out: Path, scenario: Path, *args: str) -> dict:
    done = _twin(root, "run", str(scenario), "--no-record", "--no-expect", "--quiet", "--set",
                 "duration_s=30", *args, "--out", str(out))
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text())
    summary["stderr"] = done.stderr
    return summary


def _numbers(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in ("timing", "stderr")}


@requires_compiled_loop
@pytest.mark.parametrize("edit", EDITS)
def test_an_edit_of_the_issue_runs_as_python_runs_it(tmp_path, edit):
    """On a copy: the default run computes what ``--engine python`` computes with the edit
    (the compiled loop where the edit is in no loop's path, else the Python loop saying why),
    ``--engine compiled`` refuses a stale build before any folder, and the summary's law params
    are the params that ran."""
    relative, function, old, new = EDITS[edit]
    scenario = LAB_NOISY if edit == "STOP" else PAPER_MULTI
    root = _copy_checkout(tmp_path)
    original = _summary(root, tmp_path / "original", scenario)
    _apply(root / "twin" / relative, function, old, new)
    default = _summary(root, tmp_path / "default", scenario)
    python = _summary(root, tmp_path / "python", scenario, "--engine", "python")
    assert _numbers(default) == _numbers(python)
    kappa = load_scenario(scenario).controller.kappa
    assert default["law"]["params"]["kappa"] == (2.0 * kappa if edit == "kappa" else kappa)
    if edit == "barrier floor":  # no loop takes blf_params_for: nothing changes, nothing stale
        assert default["timing"]["engine"] == "compiled"
        assert _numbers(default) == _numbers(original)
        return
    assert default["timing"]["engine"] == "python"
    assert f"{relative}:" in default["stderr"] and "stale" in default["timing"]["engine_reason"]
    assert _numbers(default) != _numbers(original)  # the edit matters to the run
    refused = _twin(root, "run", str(scenario), "--no-record", "--engine", "compiled",
                    "--out", str(tmp_path / "refused"))
    assert refused.returncode == 2 and f"{relative}:" in refused.stderr, refused.stderr
    assert not (tmp_path / "refused").exists()


def _both(scenario):
    python = run_scenario(scenario, engine="python").summary
    compiled = run_scenario(scenario, engine="compiled").summary
    assert compiled["timing"]["engine"] == "compiled"
    return python, compiled


@requires_compiled_loop
def test_the_compiled_loop_takes_the_law_params_from_the_controller(monkeypatch):
    """kappa doubled where the controller's law gets its params (in-process: no source
    changed, the build is current): the compiled loop runs the doubled kappa, as the Python
    loop does, and the summary says so."""
    from twin.law import binding

    scenario = load_scenario(PAPER_MULTI, {"duration_s": 30.0})
    before = run_scenario(scenario, engine="compiled").summary
    real = binding.law_params
    monkeypatch.setattr(binding, "law_params",
                        lambda s: {**real(s), "kappa": 2.0 * real(s)["kappa"]})
    python, compiled = _both(scenario)
    assert _numbers(python) == _numbers(compiled)
    assert compiled["law"]["params"]["kappa"] == 2.0 * scenario.controller.kappa
    assert compiled["min_range_m"] != before["min_range_m"]


@requires_compiled_loop
def test_the_compiled_loop_takes_the_stop_command_and_barrier_floor_from_the_objects(
        monkeypatch):
    """The watchdog's stop command and the law's barrier floor, changed on the objects the
    Python loop runs: the compiled loop computes the same edited run."""
    import functools

    from twin.controller import controller as controller_module
    from twin.law import builtin

    scenario = load_scenario(LAB_NOISY, {"duration_s": 30.0})
    before = run_scenario(scenario, engine="compiled").summary
    assert before["events"]["watchdog_stop"] > 0
    stop = WheelCommand(40, -40, 40 * SPEED_UNIT_MPS, -40 * SPEED_UNIT_MPS, False)
    monkeypatch.setattr(controller_module, "STOP", stop)
    monkeypatch.setattr(builtin, "BLFParams",
                        functools.partial(builtin.BLFParams, barrier_floor=0.5))
    python, compiled = _both(scenario)
    assert _numbers(python) == _numbers(compiled)
    assert compiled["min_range_m"] != before["min_range_m"]
