"""Every folder under models/ is a Menagerie-style model whose scenes step without warnings."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from twin import paths

REQUIRED_FILES = ("scene.xml", "README.md", "CHANGELOG.md", "LICENSE")
EXPECTED_MASS_KG = {"khepera4": 0.54}
"""Total robot mass per model [kg] (K-Team specification for the Khepera IV)."""
SMOKE_DURATION_S = 3.0
CONTROL_HOLD_S = 0.1
VISUAL_GROUP = 2
COLLISION_GROUP = 3

MODEL_DIRS = sorted(p for p in paths.MODELS_DIR.iterdir() if p.is_dir())
SCENES = sorted(scene for folder in MODEL_DIRS for scene in folder.glob("scene*.xml"))


def _load(scene: Path) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(scene))


def _reset_home(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    mujoco.mj_resetDataKeyframe(
        model, data, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
    )


def _name(model: mujoco.MjModel, kind: mujoco.mjtObj, index: int) -> str:
    return mujoco.mj_id2name(model, kind, index) or f"#{index}"


def test_models_exist() -> None:
    assert MODEL_DIRS, f"no model folders under {paths.MODELS_DIR}"
    assert SCENES


@pytest.mark.parametrize("folder", MODEL_DIRS, ids=lambda p: p.name)
def test_model_folder_has_menagerie_files(folder: Path) -> None:
    required = (f"{folder.name}.xml", *REQUIRED_FILES)
    missing = [name for name in required if not (folder / name).is_file()]
    assert not missing, f"{folder.name}: missing {missing}"


@pytest.mark.parametrize("scene", SCENES, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_scene_steps_without_warnings(scene: Path) -> None:
    """Random controls spread over each actuator's ctrlrange, held for 0.1 s, for 3 s."""
    model = _load(scene)
    data = mujoco.MjData(model)
    _reset_home(model, data)
    rng = np.random.default_rng(20240613)
    low, high = model.actuator_ctrlrange.T
    hold = max(1, round(CONTROL_HOLD_S / model.opt.timestep))
    for _ in range(round(SMOKE_DURATION_S / CONTROL_HOLD_S)):
        data.ctrl[:] = rng.uniform(low, high)
        mujoco.mj_step(model, data, hold)
        fired = [mujoco.mjtWarning(i).name for i in np.flatnonzero(data.warning.number)]
        assert not fired, f"{scene.name}: MuJoCo warnings {fired} at t = {data.time:.3f} s"
    assert np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()


@pytest.mark.parametrize("scene", SCENES, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_home_keyframe_exists(scene: Path) -> None:
    model = _load(scene)
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home") >= 0


@pytest.mark.parametrize("scene", SCENES, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_actuators_named_after_their_joints(scene: Path) -> None:
    model = _load(scene)
    assert model.nu > 0
    for a in range(model.nu):
        assert model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
        joint = _name(model, mujoco.mjtObj.mjOBJ_JOINT, model.actuator_trnid[a][0])
        assert _name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a) == joint


@pytest.mark.parametrize("folder", MODEL_DIRS, ids=lambda p: p.name)
def test_total_mass(folder: Path) -> None:
    model = _load(folder / "scene.xml")
    assert mujoco.mj_getTotalmass(model) == pytest.approx(EXPECTED_MASS_KG[folder.name], abs=1e-9)


@pytest.mark.parametrize("scene", SCENES, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_visual_geoms_do_not_collide(scene: Path) -> None:
    model = _load(scene)
    visual = np.flatnonzero(model.geom_group == VISUAL_GROUP)
    assert visual.size > 0
    for g in visual:
        name = _name(model, mujoco.mjtObj.mjOBJ_GEOM, g)
        assert model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0, name
    collision = np.flatnonzero(model.geom_group == COLLISION_GROUP)
    assert collision.size > 0
    assert all(model.geom_contype[g] or model.geom_conaffinity[g] for g in collision)


@pytest.mark.parametrize("scene", SCENES, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_only_collision_geoms_touch_the_floor(scene: Path) -> None:
    """After settling at home, every contact involves a collision-group geom of the robot."""
    model = _load(scene)
    data = mujoco.MjData(model)
    _reset_home(model, data)
    mujoco.mj_step(model, data, 200)
    assert data.ncon > 0
    for contact in data.contact[: data.ncon]:
        groups = {int(model.geom_group[g]) for g in contact.geom}
        assert COLLISION_GROUP in groups
        assert VISUAL_GROUP not in groups
