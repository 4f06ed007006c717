"""Shared fixtures: the paper scenarios and a fast variant for short physics runs."""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Iterator
from pathlib import Path

import mujoco
import pytest

from twin.paths import REPO_ROOT, SCENARIOS_DIR
from twin.robot import physics as physics_module
from twin.sim import closed_loop as closed_loop_module
from twin.sim.compiled import glue as compiled_loop

PAPER_MULTI = SCENARIOS_DIR / "paper_multi_entry.toml"
PAPER_SINGLE = SCENARIOS_DIR / "paper_single_entry.toml"
UNDER_CI = os.environ.get("CI") == "true"
requires_compiled_loop = pytest.mark.skipif(
    not compiled_loop.available() and not UNDER_CI,
    reason="the extension twin.sim.compiled._loop was not built (under CI=true this fails)",
)
"""Skips a test that needs the compiled loop where it was not built; under ``CI=true`` the test
runs anyway and fails, so a CI machine that lost its compiler cannot pass by skipping."""

ENGINES = ["python", pytest.param("compiled", marks=requires_compiled_loop)]
"""Both closed-loop engines, for tests that must hold for each."""


@pytest.fixture
def repo_root() -> Path:
    return REPO_ROOT


@pytest.fixture
def write_scenario(tmp_path: Path):
    """Write a scenario TOML from text and return its path."""

    def _write(text: str, name: str = "scenario.toml") -> Path:
        path = tmp_path / name
        path.write_text(text)
        return path

    return _write


@contextlib.contextmanager
def nan_in_physics_after(patch: pytest.MonkeyPatch, t_s: float) -> Iterator[None]:
    """Once a run's loop starts, a NaN goes into qvel at every MuJoCo step after ``t_s`` [s], so
    MuJoCo itself warns: a real divergence, whichever engine steps (armed when the Python loop
    builds its schedule or the compiled loop takes its handles, just before the loop; the model
    compiler's and the settling steps are spared)."""

    def control(model, data):
        if data.time > t_s:
            data.qvel[0] = math.nan

    def arming(real):
        def armed(*args):
            mujoco.set_mjcb_control(control)
            return real(*args)

        return armed

    cls = physics_module.KheperaPhysics
    patch.setattr(cls, "raw_handles", arming(cls.raw_handles))
    patch.setattr(closed_loop_module, "loop_schedule", arming(closed_loop_module.loop_schedule))
    try:
        yield
    finally:
        mujoco.set_mjcb_control(None)


@pytest.fixture(scope="session")
def c_robot_server() -> Path:
    """The robot's C server, host build (``make -C robot host``; .ci/run builds it first).

    Built here when missing so a fresh checkout's tests run it too; skipped only where the
    machine has no C compiler or make."""
    import shutil
    import subprocess

    from twin.standin.robot_server_c import C_SERVER

    if shutil.which("make") is None or shutil.which("cc") is None:
        if not C_SERVER.is_file():
            pytest.skip("no make/cc to build robot/ (make -C robot host)")
        return C_SERVER
    import fcntl

    lock_path = REPO_ROOT / "robot" / "build" / ".make.lock"  # build/ is ignored by git
    lock_path.parent.mkdir(parents=True, exist_ok=True)
    with open(lock_path, "w") as lock:  # one make at a time
        fcntl.flock(lock, fcntl.LOCK_EX)  # (pytest -n 2: each worker asks for the server)
        done = subprocess.run(["make", "-s", "-C", str(REPO_ROOT / "robot"), "host"],
                              capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    return C_SERVER


HEAVY_FIRST = (
    "test_fit_coverage.py", "test_calibrate.py", "test_run_folder_safety.py", "test_api.py",
    "test_fleet_recording.py",
    "test_reference.py", "test_sweep_dask.py", "test_plots.py", "test_sweep_cli.py",
    "test_view_screenshot.py", "test_law_interface.py", "test_drift_guard.py",
    "test_dryrun.py", "test_sweep_safety.py", "test_inspect_damage.py", "test_crash_safety.py",
    "test_recorder_process.py", "test_compiled_parity.py", "test_sweep_check_cost.py",
    "test_robot_c_dryrun.py",
)
"""The test files with the longest wall time (``pytest -n 2 --durations=0``), longest first.

Only the schedule depends on it: ``pytest -n 2 --dist loadfile`` hands whole files to the two
workers in collection order, so the long files start first and the short ones fill the tail
(longest-processing-time-first), instead of one long file running alone at the end. A file not
listed keeps its place after these; no test reads another's state, so any order passes."""


def pytest_configure(config: pytest.Config) -> None:
    """Keep the collection order for ``--dist loadfile``: xdist would otherwise sort the files
    by their number of tests, which puts the few-test long files last."""
    if hasattr(config.option, "loadscopereorder"):
        config.option.loadscopereorder = False


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Put the files of ``HEAVY_FIRST`` first, in its order (a stable sort: the tests of each
    file keep their order)."""
    rank = {name: index for index, name in enumerate(HEAVY_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))
