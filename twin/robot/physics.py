"""The one accessor over MjModel/MjData: no other module knows MuJoCo names or indices."""

from __future__ import annotations

import copy
import functools
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple, Protocol
from xml.etree import ElementTree

import mujoco
import numpy as np

from twin import paths
from twin.errors import PhysicsInputError, SimulationDivergedError
from twin.robot.hardware import WHEEL_RADIUS_M
from twin.robot.robot_model import (
    RobotModel,
    changed_keys,
    torque_limit_nm,
    velocity_gain,
    wheel_inertia_kgm2,
)


class TargetMotion(Protocol):
    """What ``follow_target`` needs of a path (``twin.scenario.target_motion.TargetPath``)."""

    def position(self, t_s: float) -> tuple[float, float]: ...


ROBOT_BODY = "khepera4"
WHEEL_JOINTS = ("left_wheel", "right_wheel")
"""Hinge joints and, by the Menagerie convention, their velocity actuators and wheel bodies."""
TYRE_GEOMS = ("left_tyre", "right_tyre")
WHEEL_VISUAL_GEOMS = ("left_wheel_visual", "right_wheel_visual")
SHELL_GEOM = "shell"
HOME_KEY = "home"
TARGET_BODY = "target"
"""The target H: a mocap body (kinematic, no contacts) holding the marker and circle sites."""
TARGET_SITE = "target"
CIRCLE_SITES = ("circle_desired", "circle_auxiliary", "circle_safety")
SOLREF_TIMESTEP_RATIO = 2.0
"""Contact time constant kept at >= this many physics steps (MuJoCo's stability rule)."""
SETTLE_S = 0.2
"""Time the robot is left to settle on its contacts at construction [s] (contact tau <= 0.02 s)."""
IDEAL_TYRE_FRICTION = 3.0
"""Tyre friction coefficient of the ideal actuation (``ideal = true``), with elliptic friction
cones and ``IDEAL_IMPRATIO``: the tyres keep the rolling constraint through a 3 rad/s step of the
turn rate (measured in tests/test_ideal.py; pyramidal cones at friction >= 10 stop the robot
turning, elliptic ones at 10-100 overshoot the heading by 0.01 rad)."""
IDEAL_IMPRATIO = 100.0
"""MuJoCo's frictional-to-normal impedance ratio of ideal actuation: hard friction, no creep."""
IDEAL_SERVO_STEPS = 1.0
"""The ideal wheel servo's time constant J / kv in physics steps (``ideal = true``): a step in
the set-point is reached within a few physics steps (implicitfast integrates the velocity
actuator implicitly, so kv this large is stable)."""

HOME_SPACING_M = 1.0
"""A fleet's home layout: robot i at (i x this, 0) [m], far enough apart (shell diameter 0.14 m)
that no two touch while they settle."""
NAME_RULE = "[A-Za-z][A-Za-z0-9_-]*, without '__'"
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_-]*")

__all__ = [
    "FleetPhysics", "KheperaPhysics", "PhysicsInputError", "RawHandles", "RobotBody",
    "SceneIndex", "apply_robot_model", "read_robot_model",
]


class RawHandles(NamedTuple):
    """``KheperaPhysics.raw_handles()``: what compiled code needs to step and read this model.

    ``mj_step`` is MuJoCo's public ``mujoco.mj_step(model, data, nstep)``, ``model`` and ``data``
    the bindings' objects it takes. The arrays are numpy views onto mjData (valid as long as
    the ``KheperaPhysics`` lives; a view keeps its buffer alive): ``qfree`` the free joint's qpos
    (x, y, z, qw, qx, qy, qz), ``warning_counts`` the int32 warning counters (strided),
    ``warnings_seen`` a copy of them when the handles were taken.
    """

    mj_step: Callable[..., None]
    model: mujoco.MjModel
    data: mujoco.MjData
    qfree: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray
    left_dof: int
    right_dof: int
    left_actuator: int
    right_actuator: int
    wheel_radius_m: float
    warning_counts: np.ndarray
    warnings_seen: np.ndarray


def _require_finite(key: str, value: Any) -> float:
    """Return ``value`` as a float, or raise ``PhysicsInputError`` unless it is a finite real."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise PhysicsInputError(key, value, "must be a real number") from None
    if not math.isfinite(number):
        raise PhysicsInputError(key, value, "must be finite")
    return number


def _require_positive(key: str, value: Any) -> float:
    number = _require_finite(key, value)
    if number <= 0.0:
        raise PhysicsInputError(key, value, "must be > 0")
    return number


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    index = mujoco.mj_name2id(model, kind, name)
    if index < 0:
        raise ValueError(f"scene has no {kind.name.removeprefix('mjOBJ_').lower()} named {name!r}")
    return index


@dataclass(frozen=True)
class SceneIndex:
    """The indices of every MJCF name the twin uses, looked up once in one compiled model
    (dm_control's ``Physics.named``): nothing else resolves a name.

    Pairs are (left, right). ``wheel_dofs`` are the wheel joints' dof addresses, ``free_qpos``
    and ``free_dof`` the robot's free joint's qpos and dof addresses.
    """

    robot_body: int
    wheel_bodies: tuple[int, int]
    wheel_dofs: tuple[int, int]
    actuators: tuple[int, int]
    tyres: tuple[int, int]
    wheel_visuals: tuple[int, int]
    shell: int
    home: int
    target: int
    target_body: int
    target_mocap: int
    circles: tuple[int, int, int]
    free_qpos: int
    free_dof: int

    @classmethod
    def of(cls, m: mujoco.MjModel, prefix: str = "") -> SceneIndex:
        """The indices in ``m``; the robot's names carry ``prefix`` (a fleet's ``"<name>/"``,
        ``FleetPhysics``), the scene's (target, circles, the ``home`` keyframe) none."""
        obj = mujoco.mjtObj
        pair = lambda kind, names: tuple(_id(m, kind, prefix + n) for n in names)  # noqa: E731
        scene = lambda kind, names: tuple(_id(m, kind, n) for n in names)  # noqa: E731
        joints = pair(obj.mjOBJ_JOINT, WHEEL_JOINTS)
        body = _id(m, obj.mjOBJ_BODY, prefix + ROBOT_BODY)
        free = m.body_jntadr[body]
        if free < 0 or m.jnt_type[free] != mujoco.mjtJoint.mjJNT_FREE:
            raise ValueError(f"body {prefix + ROBOT_BODY!r} must carry a free joint")
        target_body = _id(m, obj.mjOBJ_BODY, TARGET_BODY)
        if m.body_mocapid[target_body] < 0:
            raise ValueError(f"body {TARGET_BODY!r} must be a mocap body (mocap=\"true\")")
        return cls(
            robot_body=body,
            wheel_bodies=tuple(int(m.jnt_bodyid[j]) for j in joints),
            wheel_dofs=tuple(int(m.jnt_dofadr[j]) for j in joints),
            actuators=pair(obj.mjOBJ_ACTUATOR, WHEEL_JOINTS),
            tyres=pair(obj.mjOBJ_GEOM, TYRE_GEOMS),
            wheel_visuals=pair(obj.mjOBJ_GEOM, WHEEL_VISUAL_GEOMS),
            shell=_id(m, obj.mjOBJ_GEOM, prefix + SHELL_GEOM),
            home=_id(m, obj.mjOBJ_KEY, HOME_KEY),
            target=_id(m, obj.mjOBJ_SITE, TARGET_SITE),
            target_body=target_body,
            target_mocap=int(m.body_mocapid[target_body]),
            circles=scene(obj.mjOBJ_SITE, CIRCLE_SITES),
            free_qpos=int(m.jnt_qposadr[free]),
            free_dof=int(m.jnt_dofadr[free]),
        )


def _wheel_inertia(m: mujoco.MjModel, ix: SceneIndex, radius_m: float, mass_kg: float,
                   armature_kgm2: float) -> float:
    axle = float(m.body_inertia[ix.wheel_bodies[0]][1])
    return wheel_inertia_kgm2(mass_kg, radius_m, axle, armature_kgm2)


def read_robot_model(m: mujoco.MjModel, prefix: str = "") -> RobotModel:
    """The ``[robot_model]`` parameters a compiled MjModel carries (inverse of
    ``apply_robot_model``); ``prefix``: the robot's name prefix in a fleet (``"<name>/"``)."""
    ix = SceneIndex.of(m, prefix)
    left, right = ix.wheel_bodies
    actuator, dof = ix.actuators[0], ix.wheel_dofs[0]
    radius = float(m.geom_size[ix.tyres[0]][0])
    mass = float(m.body_subtreemass[ix.robot_body])
    armature = float(m.dof_armature[dof])
    inertia = _wheel_inertia(m, ix, radius, mass, armature)
    return RobotModel(
        wheel_radius_m=radius,
        axle_track_m=float(np.linalg.norm(m.body_pos[left] - m.body_pos[right])),
        motor_time_constant_s=inertia / float(m.actuator_gainprm[actuator][0]),
        wheel_armature_kgm2=armature,
        wheel_accel_limit_radps2=float(m.actuator_forcerange[actuator][1]) / inertia,
        tyre_friction=float(m.geom_friction[ix.tyres[0]][0]),
        mass_kg=mass,
    )


def apply_robot_model(m: mujoco.MjModel, params: RobotModel, prefix: str = "") -> dict[str, Any]:
    """Write every ``[robot_model]`` parameter that differs from the compiled model's into
    ``m`` (``robot_model.py`` states the maths); returns the changed keys with their (old, new)
    values. Recomputes MuJoCo's derived constants (``mj_setConst``) when anything changed.
    ``prefix``: the robot's name prefix in a fleet (``"<name>/"``): only its bodies change."""
    changed = changed_keys(read_robot_model(m, prefix), params)
    if not changed:
        return changed
    ix = SceneIndex.of(m, prefix)
    radius = params.wheel_radius_m
    if "wheel_radius_m" in changed:
        for tyre, visual in zip(ix.tyres, ix.wheel_visuals, strict=True):
            m.geom_size[tyre][0] = radius
            m.geom_rbound[tyre] = radius
            m.geom_aabb[tyre][3:] = radius
            m.geom_size[visual][0] = radius
    if changed.keys() & {"wheel_radius_m", "axle_track_m"}:
        for sign, wheel in zip((1.0, -1.0), ix.wheel_bodies, strict=True):
            m.body_pos[wheel][1] = sign * params.axle_track_m / 2.0
            m.body_pos[wheel][2] = radius
    if "mass_kg" in changed:
        wheel_mass = float(sum(m.body_mass[w] for w in ix.wheel_bodies))
        scale = (params.mass_kg - wheel_mass) / float(m.body_mass[ix.robot_body])
        m.body_mass[ix.robot_body] *= scale
        m.body_inertia[ix.robot_body] *= scale
    for dof in ix.wheel_dofs:
        m.dof_armature[dof] = params.wheel_armature_kgm2
    inertia = _wheel_inertia(m, ix, radius, params.mass_kg, params.wheel_armature_kgm2)
    inertia_changed = bool(changed.keys() & {"wheel_radius_m", "mass_kg", "wheel_armature_kgm2"})
    for actuator in ix.actuators:
        if inertia_changed or "motor_time_constant_s" in changed:
            kv = velocity_gain(inertia, params.motor_time_constant_s)
            m.actuator_gainprm[actuator][0] = kv
            m.actuator_biasprm[actuator][2] = -kv
        if inertia_changed or "wheel_accel_limit_radps2" in changed:
            torque = torque_limit_nm(params.wheel_accel_limit_radps2, inertia)
            m.actuator_forcerange[actuator] = (-torque, torque)
    for tyre in ix.tyres:
        m.geom_friction[tyre][0] = params.tyre_friction
    mujoco.mj_setConst(m, mujoco.MjData(m))
    return changed


def make_ideal(m: mujoco.MjModel, servo_time_constant_s: float, prefix: str = "") -> None:
    """Ideal actuation (``ideal = true``) written into ``m``: the wheel actuators lose their
    set-point clamp (``ctrllimited``: no 0.814 m/s rim limit) and their torque limit
    (``forcelimited``: no wheel acceleration limit), their velocity servo gets the time constant
    ``servo_time_constant_s`` [s] (kv = J / tau, ``robot_model.velocity_gain``), and the tyres
    the friction ``IDEAL_TYRE_FRICTION`` on elliptic cones of impedance ratio ``IDEAL_IMPRATIO``
    (no slip; the cone and ratio are the model's, for every robot). Recomputes MuJoCo's derived
    constants. ``prefix``: the robot's name prefix in a fleet (``"<name>/"``)."""
    ix = SceneIndex.of(m, prefix)
    params = read_robot_model(m, prefix)
    inertia = _wheel_inertia(m, ix, params.wheel_radius_m, params.mass_kg,
                             params.wheel_armature_kgm2)
    kv = velocity_gain(inertia, servo_time_constant_s)
    for actuator in ix.actuators:
        m.actuator_ctrllimited[actuator] = 0
        m.actuator_forcelimited[actuator] = 0
        m.actuator_gainprm[actuator][0] = kv
        m.actuator_biasprm[actuator][2] = -kv
    for tyre in ix.tyres:
        m.geom_friction[tyre][0] = IDEAL_TYRE_FRICTION
    m.opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    m.opt.impratio = IDEAL_IMPRATIO
    mujoco.mj_setConst(m, mujoco.MjData(m))


def _pose(qfree: np.ndarray) -> tuple[float, float, float]:
    """(x_m, y_m, yaw_rad) of a free joint's qpos (x, y, z, qw, qx, qy, qz);
    yaw = atan2(2(wz + xy), 1 - 2(y^2 + z^2))."""
    x, y, _, qw, qx, qy, qz = qfree.tolist()
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return x, y, yaw


def _rim_speeds(qvel: np.ndarray, left_dof: int, right_dof: int,
                radius_m: float) -> tuple[float, float]:
    """Rim speeds (left, right) [m/s]: the wheel joints' rates [rad/s] x ``radius_m`` [m]."""
    return qvel.item(left_dof) * radius_m, qvel.item(right_dof) * radius_m


def _set_rim_speeds(ctrl: np.ndarray, actuators: np.ndarray, left_mps: float, right_mps: float,
                    radius_m: float) -> None:
    """Velocity set-points [rad/s] = rim speeds [m/s] / ``radius_m`` [m]; finite or raise."""
    if not (math.isfinite(left_mps) and math.isfinite(right_mps)):
        raise PhysicsInputError("wheel_speeds_mps", (left_mps, right_mps), "must be finite")
    ctrl[actuators[0]] = left_mps / radius_m
    ctrl[actuators[1]] = right_mps / radius_m


def _stiffen_robot_contacts(m: mujoco.MjModel, robot_body: int, min_timeconst_s: float,
                            exact: bool) -> None:
    """Raise solref[0] of every colliding geom of the robot whose base body is ``robot_body``
    (the base and its children, the wheels) to ``min_timeconst_s`` [s]; ``exact``: set it to
    that (``KheperaPhysics._stiffen_contacts`` says why)."""
    for geom in range(m.ngeom):
        body = m.geom_bodyid[geom]
        on_robot = body == robot_body or m.body_parentid[body] == robot_body
        collides = m.geom_contype[geom] or m.geom_conaffinity[geom]
        if on_robot and collides and m.geom_solref[geom][0] > 0.0:
            low = min_timeconst_s if exact else m.geom_solref[geom][0]
            m.geom_solref[geom][0] = max(low, min_timeconst_s)


class RobotBody:
    """One Khepera IV of a compiled model, bound once by its ``SceneIndex``: its pose, wheels
    and numbers. ``KheperaPhysics`` binds its one robot with it, ``FleetPhysics.robot(i)``
    returns robot i's.

    Units as ``KheperaPhysics``: positions [m], yaw [rad], wheel speeds as rim speeds [m/s]
    (joint rate x the nominal radius ``hardware.WHEEL_RADIUS_M``, as the encoders count).
    ``true_wheel_radius_m`` is the tyre's radius in the model (the ground speed is joint rate x
    it), ``max_wheel_speed_mps`` the rim speed limit (inf when the set-point is not clamped),
    ``rest_height_m`` the settled height of the body origin [m] a reset places the robot at.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, index: SceneIndex,
                 name: str = "") -> None:
        m, d, ix = model, data, index
        self.name = name
        self.index = ix
        self._actuators = np.array(ix.actuators)
        self._wheel_dofs = np.array(ix.wheel_dofs)
        self._left_dof, self._right_dof = ix.wheel_dofs
        self._qvel = d.qvel
        self._ctrl = d.ctrl
        self._qfree = d.qpos[ix.free_qpos : ix.free_qpos + 7]
        self._vfree = d.qvel[ix.free_dof : ix.free_dof + 6]
        left, right = ix.wheel_bodies
        self.true_wheel_radius_m = float(m.geom_size[ix.tyres[0]][0])
        self.wheel_radius_m = WHEEL_RADIUS_M
        """Radius the set-points and the encoders convert with [m] (the robot's firmware)."""
        self._ground_per_rim = self.true_wheel_radius_m / self.wheel_radius_m
        self.wheel_base_m = float(np.linalg.norm(m.body_pos[left] - m.body_pos[right]))
        self.body_radius_m = float(m.geom_size[ix.shell][0])
        top_rate = float(m.actuator_ctrlrange[self._actuators[0]][1])
        limited = bool(m.actuator_ctrllimited[self._actuators[0]])
        self.max_wheel_speed_mps = top_rate * self.wheel_radius_m if limited else math.inf
        self.rest_height_m = float(self._qfree[2])

    def pose(self) -> tuple[float, float, float]:
        """(x_m, y_m, yaw_rad) of the tracked point (the base body's origin)."""
        return _pose(self._qfree)

    def wheel_speeds(self) -> tuple[float, float]:
        """Actual rim speeds (left, right) [m/s]: wheel joint rate [rad/s] x wheel radius [m]."""
        return _rim_speeds(self._qvel, self._left_dof, self._right_dof, self.wheel_radius_m)

    def set_wheel_speeds(self, left_mps: float, right_mps: float) -> None:
        """Velocity set-points as rim speeds [m/s]; MuJoCo clamps them to the ctrlrange."""
        _set_rim_speeds(self._ctrl, self._actuators, left_mps, right_mps, self.wheel_radius_m)

    def place(self, x_m: float, y_m: float, heading_rad: float, speed_mps: float) -> None:
        """Put the robot at (x_m, y_m) [m] at ``rest_height_m``, yaw heading_rad [rad] about
        world z, moving at speed_mps [m/s] along the heading: body velocity (speed x
        R_true / R_nominal), wheel rates and set-points (speed / R_nominal) all match. Writes
        mjData only (the caller runs ``mj_forward``); the values are the caller's to check."""
        self._qfree[:3] = (x_m, y_m, self.rest_height_m)
        self._qfree[3:] = (math.cos(heading_rad / 2.0), 0.0, 0.0, math.sin(heading_rad / 2.0))
        ground = speed_mps * self._ground_per_rim
        self._vfree[:] = (ground * math.cos(heading_rad), ground * math.sin(heading_rad), 0.0,
                          0.0, 0.0, 0.0)
        rate = speed_mps / self.wheel_radius_m
        self._qvel[self._wheel_dofs] = rate
        self._ctrl[self._actuators] = rate

    def roll(self, heading_rad: float, left_mps: float, right_mps: float) -> None:
        """Set the robot rolling without slip at the encoder rim speeds (left_mps, right_mps)
        [m/s] along heading_rad [rad]: wheel rates v / R_nominal (also the set-points), body
        speed (v_l + v_r) / 2 and yaw rate (v_r - v_l) / d_w at the true radius and axle track.
        Writes mjData only."""
        ground = 0.5 * (left_mps + right_mps) * self._ground_per_rim
        yaw_rate = (right_mps - left_mps) * self._ground_per_rim / self.wheel_base_m
        self._vfree[:] = (ground * math.cos(heading_rad), ground * math.sin(heading_rad), 0.0,
                          0.0, 0.0, yaw_rate)
        rates = (left_mps / self.wheel_radius_m, right_mps / self.wheel_radius_m)
        self._qvel[self._wheel_dofs] = rates
        self._ctrl[self._actuators] = rates


@functools.cache
def _compiled_scene(scene_xml: str) -> mujoco.MjModel:
    """The scene compiled once per process; every accessor works on its own copy
    (``mj_copyModel``, about 3 ms against about 15 ms for parsing and compiling the XML again:
    a sweep worker builds one accessor per run)."""
    return mujoco.MjModel.from_xml_path(scene_xml)


class KheperaPhysics:
    """The Khepera IV scene: load, place markers, reset, command wheels, step, read the pose.

    Units: positions [m], angles [rad]. Wheel speeds are rim speeds [m/s] as the robot's
    encoders and speed set-points count them: joint rate x the nominal radius
    (``hardware.WHEEL_RADIUS_M``), whatever the true radius; the ground speed is joint rate x
    ``robot_model.wheel_radius_m``. The two agree for the default model.
    The tracked point is the origin of the free body ``khepera4``: the axle midpoint, on the floor.

    timestep_s: physics time step [s], > 0. Every robot contact's solref time constant is raised
        to max(model value, 2 x timestep_s) so the soft contacts stay stable at long steps.
    scene_xml: MJCF scene that includes ``khepera4.xml`` and defines the mocap body ``target``
        with the marker sites.
    robot_model: the robot's true parameters (scenario ``[robot_model]``), written into the
        compiled model where they differ from the MJCF (``robot_model.apply_robot_model``).
    ideal: ideal actuation (``ideal = true``, ``make_ideal``): no set-point clamp, no torque
        limit, a servo of one physics step's time constant, tyres that do not slip.
    """

    def __init__(self, timestep_s: float = 0.002, scene_xml: Path = paths.SCENE_XML,
                 robot_model: RobotModel | None = None, ideal: bool = False) -> None:
        timestep_s = _require_positive("physics.timestep_s", timestep_s)
        self.model = copy.copy(_compiled_scene(str(scene_xml)))
        self.model.opt.timestep = timestep_s
        self.robot_model_changes = apply_robot_model(self.model, robot_model or RobotModel())
        self.ideal = bool(ideal)
        if self.ideal:
            make_ideal(self.model, IDEAL_SERVO_STEPS * timestep_s)
        self.data = mujoco.MjData(self.model)
        self._bind_names()
        self._stiffen_contacts(SOLREF_TIMESTEP_RATIO * timestep_s, exact=self.ideal)
        self._warnings_seen = self.data.warning.number.copy()
        self._warning_bytes = self._warnings_seen.tobytes()
        self._rest_height_m = self._settle()
        self.reset(0.0, 0.0, 0.0)

    def _bind_names(self) -> None:
        d = self.data
        ix = self.index = SceneIndex.of(self.model)
        robot = self._robot = RobotBody(self.model, d, ix)
        self._actuators = robot._actuators
        self._wheel_dofs = robot._wheel_dofs
        self._left_dof, self._right_dof = robot._left_dof, robot._right_dof
        self._qvel = d.qvel
        self._warning_counts = d.warning.number
        self._body = ix.robot_body
        self._qfree = robot._qfree
        self._vfree = robot._vfree
        self._home = ix.home
        self._target = ix.target
        self._target_pos = d.mocap_pos[ix.target_mocap]
        self._target_xy = (0.0, 0.0)
        self._target_path: TargetMotion | None = None
        self._circles = list(ix.circles)
        self.true_wheel_radius_m = robot.true_wheel_radius_m
        self.wheel_radius_m = robot.wheel_radius_m
        """Radius the set-points and the encoders convert with [m] (the robot's firmware)."""
        self._ground_per_rim = robot._ground_per_rim
        self.wheel_base_m = robot.wheel_base_m
        self.body_radius_m = robot.body_radius_m
        self.max_wheel_speed_mps = robot.max_wheel_speed_mps

    def _stiffen_contacts(self, min_timeconst_s: float, exact: bool = False) -> None:
        """Raise solref[0] of every colliding geom of the robot to ``min_timeconst_s`` [s]
        (``exact``: set it to that, the stiffest stable contact; ideal actuation, where the
        tyres' penetration, 1.5 um against 5.9 um, shortens the rolling radius 4 x less)."""
        _stiffen_robot_contacts(self.model, self._body, min_timeconst_s, exact)

    def _settle(self, duration_s: float = SETTLE_S) -> float:
        """Height [m] of the body origin once the robot rests on its soft contacts at this step.

        Resets use it so that a robot placed at any time step starts in equilibrium instead of
        dropping onto the floor (a few micrometres at 2 ms, tens at 10 ms).
        """
        mujoco.mj_resetDataKeyframe(self.model, self.data, self._home)
        self.step(max(1, round(duration_s / self.model.opt.timestep)))
        self._robot.rest_height_m = float(self._qfree[2])
        return self._robot.rest_height_m

    def place_markers(
        self,
        target_xy: tuple[float, float],
        desired_m: float,
        auxiliary_m: float,
        safety_m: float,
    ) -> None:
        """Move the target body to ``target_xy`` [m] (the circle discs are its children, centred
        on it) and size the discs.

        desired_m, auxiliary_m, safety_m: circle radii r_d, r_a, r_s [m], each > 0 (Assumption 1
        is the scenario's business, not checked here). Visual only: the target body is kinematic and
        its sites make no contacts.
        """
        x = _require_finite("target.x_m", target_xy[0])
        y = _require_finite("target.y_m", target_xy[1])
        radii = (
            _require_positive("circles.desired_m", desired_m),
            _require_positive("circles.auxiliary_m", auxiliary_m),
            _require_positive("circles.safety_m", safety_m),
        )
        m = self.model
        self._target_xy = (x, y)
        self._target_pos[:2] = (x, y)
        for site, radius in zip(self._circles, radii, strict=True):
            m.site_size[site][0] = radius
        mujoco.mj_kinematics(m, self.data)

    def follow_target(self, path: TargetMotion | None) -> None:
        """Move the target body along ``path`` on the simulation clock: after every ``step``
        its mocap position is ``path.position(time_s)`` [m] (held between steps; the body is
        kinematic and touches nothing, so where it is between two steps changes no dynamics).
        ``None`` stops following (the target stays where it is). Sets it to H(time_s) now."""
        self._target_path = path
        if path is not None:
            self._move_target()

    def _move_target(self) -> None:
        x, y = self._target_path.position(self.data.time)
        self._target_xy = (x, y)
        self._target_pos[0] = x
        self._target_pos[1] = y

    def target_position(self) -> tuple[float, float]:
        """Where the target body is now: (x, y) [m], its mocap position as ``place_markers``,
        ``follow_target``, ``reset`` and ``step`` last set it."""
        return self._target_xy

    def reset(self, x_m: float, y_m: float, heading_rad: float, speed_mps: float = 0.0) -> None:
        """Home keyframe, then the pose (x_m, y_m) [m], yaw heading_rad [rad] about world z.

        speed_mps [m/s]: initial speed along the heading; the body velocity, the wheel rates
        (speed / R) and the velocity set-points all match, so rolling starts without a transient.
        """
        x = _require_finite("reset.x_m", x_m)
        y = _require_finite("reset.y_m", y_m)
        heading = _require_finite("reset.heading_rad", heading_rad)
        speed = _require_finite("reset.speed_mps", speed_mps)
        m, d = self.model, self.data
        mujoco.mj_resetDataKeyframe(m, d, self._home)
        if self._target_path is not None:
            self._move_target()
        self._target_pos[:2] = self._target_xy  # the keyframe does not know where H is
        self._robot.place(x, y, heading, speed)
        mujoco.mj_forward(m, d)
        self._warnings_seen[:] = d.warning.number
        self._warning_bytes = self._warnings_seen.tobytes()

    def reset_rolling(self, x_m: float, y_m: float, heading_rad: float, left_mps: float,
                      right_mps: float) -> None:
        """``reset`` at the pose, rolling without slip at the encoder rim speeds (left_mps,
        right_mps) [m/s]: wheel rates v / R_nominal (also the set-points), body speed
        (v_l + v_r) / 2 and yaw rate (v_r - v_l) / d_w at the true radius and axle track."""
        left = _require_finite("reset.left_mps", left_mps)
        right = _require_finite("reset.right_mps", right_mps)
        self.reset(x_m, y_m, heading_rad, 0.0)
        self._robot.roll(float(heading_rad), left, right)
        mujoco.mj_forward(self.model, self.data)

    def set_wheel_speeds(self, left_mps: float, right_mps: float) -> None:
        """Velocity set-points as rim speeds [m/s]; MuJoCo clamps them to the ctrlrange."""
        _set_rim_speeds(self.data.ctrl, self._actuators, left_mps, right_mps, self.wheel_radius_m)

    def step(self, nstep: int = 1) -> None:
        """Advance ``nstep`` physics steps; raise ``SimulationDivergedError`` on any new MuJoCo
        warning or a non-finite qpos/qvel (MuJoCo may already have auto-reset the state).

        The check is cheap enough for every call: the warning counters' bytes are compared with
        those seen last; a NaN state always raises a warning (and MuJoCo's auto-reset rewinds
        time).
        """
        if nstep < 1:
            raise PhysicsInputError("nstep", nstep, "must be an integer >= 1")
        d = self.data
        start_s = d.time
        mujoco.mj_step(self.model, d, nstep)
        if self._target_path is not None:
            self._move_target()
        if self._warning_counts.tobytes() == self._warning_bytes and d.time > start_s:
            return
        self.diverged(start_s, nstep)

    def raw_handles(self) -> RawHandles:
        """What a compiled loop that steps itself takes (``sim.compiled``): MuJoCo's public
        ``mj_step`` with this model and data, and views onto mjData (no raw addresses)."""
        return RawHandles(
            mujoco.mj_step,
            self.model,
            self.data,
            self._qfree,
            self._qvel,
            self.data.ctrl,
            self._left_dof,
            self._right_dof,
            int(self._actuators[0]),
            int(self._actuators[1]),
            self.wheel_radius_m,
            self._warning_counts,
            self._warnings_seen.copy(),
        )

    def diverged(self, start_s: float, nstep: int) -> None:
        """Raise ``SimulationDivergedError`` for the ``nstep`` steps from ``start_s`` [s] that
        raised a MuJoCo warning, naming the warnings."""
        d = self.data
        warnings = d.warning.number
        finite = math.isfinite(d.qpos.sum() + d.qvel.sum())
        fired = tuple(
            mujoco.mjtWarning(i).name for i in np.flatnonzero(warnings > self._warnings_seen)
        )
        self._warnings_seen[:] = warnings
        self._warning_bytes = self._warnings_seen.tobytes()
        detail = f"during {nstep} step(s) of {self.model.opt.timestep:g} s from t = {start_s:.4f} s"
        if not finite:
            detail += "; qpos/qvel not finite"
        raise SimulationDivergedError(start_s, detail, fired)

    def pose(self) -> tuple[float, float, float]:
        """(x_m, y_m, yaw_rad) of the tracked point; yaw = atan2(2(wz + xy), 1 - 2(y^2 + z^2))."""
        return _pose(self._qfree)

    def wheel_speeds(self) -> tuple[float, float]:
        """Actual rim speeds (left, right) [m/s]: wheel joint rate [rad/s] x wheel radius [m]."""
        return _rim_speeds(self._qvel, self._left_dof, self._right_dof, self.wheel_radius_m)

    @property
    def time_s(self) -> float:
        """Simulation time [s]."""
        return float(self.data.time)

    @property
    def rest_height_m(self) -> float:
        """Settled height of the body origin at this time step [m] (``_settle``): where
        ``reset`` places it."""
        return self._rest_height_m


def _fleet_names(names: Sequence[str]) -> tuple[str, ...]:
    """``names`` as a tuple, or raise ``PhysicsInputError``: one or more, each matching
    ``NAME_RULE`` (an MJCF prefix ``<name>/``), no two alike."""
    if isinstance(names, str) or not isinstance(names, Sequence) or not names:
        raise PhysicsInputError("names", names, "must be a non-empty sequence of robot names")
    for name in names:
        if not isinstance(name, str) or not _NAME.fullmatch(name) or "__" in name:
            raise PhysicsInputError("names", name, f"must match {NAME_RULE}")
    if len(set(names)) != len(names):
        raise PhysicsInputError("names", tuple(names), "must be unique")
    return tuple(names)


def _robot_file(scene_xml: Path) -> Path:
    """The MJCF file the scene ``<include>``s (relative to the scene's folder) that defines
    the robot body ``ROBOT_BODY``."""
    for include in ElementTree.parse(scene_xml).getroot().iter("include"):
        path = scene_xml.parent / include.get("file", "")
        if path.is_file() and mujoco.MjSpec.from_file(str(path)).body(ROBOT_BODY) is not None:
            return path
    raise ValueError(f"scene {scene_xml} includes no file defining body {ROBOT_BODY!r}")


def _fleet_spec(scene_xml: Path, names: tuple[str, ...]) -> mujoco.MjSpec:
    """The scene's spec without its included robot (body, wheel actuators, keyframes), with
    the robot's file attached once per name under the prefix ``<name>/``."""
    scene = mujoco.MjSpec.from_file(str(scene_xml))
    robot_xml = _robot_file(scene_xml)
    scene.delete(scene.body(ROBOT_BODY))
    for actuator in [a for a in scene.actuators if a.target in WHEEL_JOINTS]:
        scene.delete(actuator)
    for key in list(scene.keys):
        scene.delete(key)
    for name in names:
        robot = mujoco.MjSpec.from_file(str(robot_xml))
        scene.attach(robot, prefix=f"{name}/", frame=scene.worldbody.add_frame())
    return scene


@functools.cache
def _compiled_fleet(scene_xml: str, names: tuple[str, ...]) -> mujoco.MjModel:
    """The fleet compiled once per process and (scene, names), as ``_compiled_scene``.

    Keyframes: the attached robots' ``<name>/home`` keys (each sets its own robot only, the
    others at the origin, overlapping) are replaced by one ``home``: robot i at
    (i x ``HOME_SPACING_M``, 0) at the height of its own file's ``home`` key, wheels at rest.
    """
    spec = _fleet_spec(Path(scene_xml), names)
    draft = spec.compile()
    qpos = draft.qpos0.copy()
    for i, name in enumerate(names):
        adr = int(draft.jnt_qposadr[_id(draft, mujoco.mjtObj.mjOBJ_JOINT, f"{name}/{ROBOT_BODY}")])
        key = _id(draft, mujoco.mjtObj.mjOBJ_KEY, f"{name}/{HOME_KEY}")
        qpos[adr : adr + 7] = draft.key_qpos[key][adr : adr + 7]
        qpos[adr] = i * HOME_SPACING_M
    for key in list(spec.keys):
        spec.delete(key)
    spec.add_key(name=HOME_KEY, qpos=qpos.tolist(), ctrl=[0.0] * draft.nu)
    return spec.compile()


def _fleet_models(robot_models: Sequence[RobotModel | None] | None,
                  count: int) -> tuple[RobotModel, ...]:
    """One ``RobotModel`` per robot (None: the defaults), or raise ``PhysicsInputError``."""
    if robot_models is None:
        return (RobotModel(),) * count
    if len(robot_models) != count:
        raise PhysicsInputError("robot_models", len(robot_models),
                                f"must give one model (or None) per robot, {count}")
    return tuple(p or RobotModel() for p in robot_models)


class FleetPhysics:
    """N Khepera IVs in one MuJoCo scene (docs/fleet.md, "Physics"): the scene's target and
    circles once, ``khepera4.xml`` attached once per name with the prefix ``<name>/``.

    Each robot is a ``RobotBody`` (``robot(i)``), with the units and maths of
    ``KheperaPhysics``; each robot's ``robot_models[i]`` is written into its own bodies, its
    contacts stiffened for the step, and its rest height measured at construction (all robots
    settle together at the home layout, ``HOME_SPACING_M`` apart). Robots collide with each
    other (shells, tyres, supports: contype = conaffinity = 1); ``robot_contacts`` names the
    pairs touching now. MuJoCo's constraint islands (on by default) solve robots that touch
    nothing but the floor apart from each other.

    timestep_s: physics step [s], > 0. names: the robots' names (``NAME_RULE``, unique), one or
    more (a run of one robot uses ``KheperaPhysics``; a fleet of one is for comparisons).
    robot_models: one ``RobotModel`` (or None: the defaults) per robot. ideal: ideal actuation
    (``make_ideal``) for every robot.
    """

    # The scene-level methods are KheperaPhysics's own, shared (not copied): they use only the
    # model, data, target and warning attributes this class binds under the same names.
    place_markers = KheperaPhysics.place_markers
    follow_target = KheperaPhysics.follow_target
    _move_target = KheperaPhysics._move_target
    target_position = KheperaPhysics.target_position
    step = KheperaPhysics.step
    diverged = KheperaPhysics.diverged
    time_s = KheperaPhysics.time_s

    def __init__(self, timestep_s: float, names: Sequence[str],
                 robot_models: Sequence[RobotModel | None] | None = None,
                 scene_xml: Path = paths.SCENE_XML, ideal: bool = False) -> None:
        timestep_s = _require_positive("physics.timestep_s", timestep_s)
        self.names = _fleet_names(names)
        models = _fleet_models(robot_models, len(self.names))
        self.model = copy.copy(_compiled_fleet(str(scene_xml), self.names))
        self.model.opt.timestep = timestep_s
        prefixes = tuple(f"{name}/" for name in self.names)
        self.robot_model_changes = tuple(
            apply_robot_model(self.model, params, prefix)
            for params, prefix in zip(models, prefixes, strict=True)
        )
        self.ideal = bool(ideal)
        if self.ideal:
            for prefix in prefixes:
                make_ideal(self.model, IDEAL_SERVO_STEPS * timestep_s, prefix)
        self.data = mujoco.MjData(self.model)
        self._bind_names(prefixes)
        for robot in self._robots:
            _stiffen_robot_contacts(self.model, robot.index.robot_body,
                                    SOLREF_TIMESTEP_RATIO * timestep_s, self.ideal)
        self._warnings_seen = self.data.warning.number.copy()
        self._warning_bytes = self._warnings_seen.tobytes()
        self._settle()
        self.reset(self.home_starts)

    def _bind_names(self, prefixes: tuple[str, ...]) -> None:
        m, d = self.model, self.data
        self._robots = tuple(
            RobotBody(m, d, SceneIndex.of(m, prefix), name)
            for prefix, name in zip(prefixes, self.names, strict=True)
        )
        ix = self._robots[0].index
        self._warning_counts = d.warning.number
        self._home = ix.home
        self._target_pos = d.mocap_pos[ix.target_mocap]
        self._target_xy = (0.0, 0.0)
        self._target_path: TargetMotion | None = None
        self._circles = list(ix.circles)
        roots = {robot.index.robot_body: i for i, robot in enumerate(self._robots)}
        self._geom_robot = np.array(
            [roots.get(int(m.body_rootid[m.geom_bodyid[g]]), -1) for g in range(m.ngeom)],
            dtype=np.int64,
        )
        """Robot index of each geom (-1: not on a robot, e.g. the floor)."""

    def _settle(self, duration_s: float = SETTLE_S) -> None:
        """Each robot's ``rest_height_m``: its base's height after ``duration_s`` [s] resting
        on its soft contacts (``KheperaPhysics._settle``), measured where a lone robot settles:
        robot i at the origin, robot 0 in its home place, the others at theirs. Each robot is
        its own constraint island, so the height is the lone robot's bit for bit (a robot
        settled 2 m out lands 1.7e-17 m off it). Costs N x 0.2 s of fleet steps."""
        m, d = self.model, self.data
        nstep = max(1, round(duration_s / m.opt.timestep))
        first = self._robots[0]
        for robot in self._robots:
            mujoco.mj_resetDataKeyframe(m, d, self._home)
            first._qfree[0], robot._qfree[0] = robot._qfree[0], first._qfree[0]
            self.step(nstep)
            robot.rest_height_m = float(robot._qfree[2])

    @property
    def home_starts(self) -> tuple[tuple[float, float, float, float], ...]:
        """The home layout as ``reset`` starts: robot i at (i x ``HOME_SPACING_M``, 0) [m],
        heading 0, at rest."""
        return tuple((i * HOME_SPACING_M, 0.0, 0.0, 0.0) for i in range(len(self.names)))

    def robot(self, i: int) -> RobotBody:
        """Robot i's handle (in ``names`` order)."""
        return self._robots[i]

    def reset(self, starts: Sequence[Sequence[float]]) -> None:
        """Every robot at once: the ``home`` keyframe, then robot i at ``starts[i]`` = (x_m,
        y_m, heading_rad, speed_mps) [m, m, rad, m/s] rolling as ``KheperaPhysics.reset``
        (speed_mps may be left out: 0). Overlapping starts are not refused: MuJoCo pushes the
        shells apart."""
        checked = self._checked_starts(starts)
        m, d = self.model, self.data
        mujoco.mj_resetDataKeyframe(m, d, self._home)
        if self._target_path is not None:
            self._move_target()
        self._target_pos[:2] = self._target_xy  # the keyframe does not know where H is
        for robot, start in zip(self._robots, checked, strict=True):
            robot.place(*start)
        mujoco.mj_forward(m, d)
        self._warnings_seen[:] = d.warning.number
        self._warning_bytes = self._warnings_seen.tobytes()

    def _checked_starts(self, starts: Sequence[Sequence[float]]) -> list[tuple[float, ...]]:
        if len(starts) != len(self._robots):
            raise PhysicsInputError("reset.starts", len(starts),
                                    f"must give one start per robot, {len(self._robots)}")
        checked = []
        for i, start in enumerate(starts):
            if len(start) not in (3, 4):
                raise PhysicsInputError(f"reset.starts[{i}]", tuple(start),
                                        "must be (x_m, y_m, heading_rad[, speed_mps])")
            keys = ("x_m", "y_m", "heading_rad", "speed_mps")
            values = (*start, 0.0)[:4]
            checked.append(tuple(_require_finite(f"reset.starts[{i}].{key}", value)
                                 for key, value in zip(keys, values, strict=True)))
        return checked

    def robot_contacts(self) -> tuple[tuple[int, int], ...]:
        """Robot pairs (i, j), i < j, sorted, with at least one MuJoCo contact between their
        geoms in the current mjData (``d.contact``, as the last step or reset left it)."""
        d = self.data
        if d.ncon == 0:
            return ()
        owners = self._geom_robot[d.contact.geom[: d.ncon]]
        a, b = owners[:, 0], owners[:, 1]
        touching = (a >= 0) & (b >= 0) & (a != b)
        pairs = {(min(i, j), max(i, j)) for i, j in zip(a[touching].tolist(),
                                                          b[touching].tolist(), strict=True)}
        return tuple(sorted(pairs))
