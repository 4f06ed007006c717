"""Function-by-function parity of the compiled loop with the Python it mirrors.

``tests/test_compiled_loop.py`` compares whole runs; whole runs rarely land on a rounding tie,
r exactly at r_a, |rdot| beyond V, a barrier at its floor or a non-finite input. Here each
piece of ``_loop.c`` is called alone through its ``probe_*`` function on generated inputs,
those edges included, and must give the Python function's result bit for bit (NaN for NaN), or
refuse exactly where the Python raises. As MJX tests itself against MuJoCo.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from twin.control.blf import blf_range_only_scalar
from twin.controller.controller import CircumnavigationController
from twin.controller.estimator import RangeRateEstimator
from twin.errors import ScenarioError
from twin.paths import DEFAULT_SCENARIO
from twin.robot.drive import unicycle_to_wheels
from twin.robot.mocap import TWO_PI, MocapConfig, MocapSensor
from twin.robot.physics import KheperaPhysics
from twin.scenario import apply_overrides, read_toml, validate
from twin.sim.compiled.glue import drive_constants, law_constants

from .conftest import requires_compiled_loop

pytestmark = requires_compiled_loop
EXAMPLES = settings(max_examples=300, deadline=None)


@pytest.fixture(scope="module")
def c_loop():
    from twin.sim.compiled import _loop

    return _loop


def same(a, b) -> bool:
    """Equal element by element and of the same type, bit for bit (the sign of a zero
    included), a NaN equal to a NaN."""
    if isinstance(a, tuple):
        return isinstance(b, tuple) and len(a) == len(b) and all(map(same, a, b))
    if type(a) is not type(b):
        return False
    if isinstance(a, float):
        return (math.isnan(a) and math.isnan(b)) or (
            a == b and math.copysign(1.0, a) == math.copysign(1.0, b))
    return a == b


RAW = read_toml(DEFAULT_SCENARIO)


@st.composite
def scenarios(draw):
    """Valid scenarios across the law's parameters (radii, speed, gains, direction)."""
    r_s = draw(st.floats(0.1, 0.6))
    r_a = draw(st.floats(r_s + 0.05, r_s + 0.6))
    r_d = draw(st.floats(r_a + 0.05, r_a + 1.0))
    items = {"circles.safety_m": r_s, "circles.auxiliary_m": r_a, "circles.desired_m": r_d,
             "robot.speed_mps": draw(st.floats(0.05, 0.8)),
             "controller.kappa": draw(st.floats(0.001, 0.5)),
             "controller.delta": draw(st.floats(0.05, 1.5)),
             "controller.direction": draw(st.sampled_from(["cw", "ccw"]))}
    try:
        return validate(apply_overrides(RAW, items))
    except ScenarioError:
        assume(False)


def ranges(scenario):
    r_a, r_d = scenario.circles.auxiliary_m, scenario.circles.desired_m
    edges = [r_a, math.nextafter(r_a, 0.0), math.nextafter(r_a, math.inf), r_d, 0.0, 1e-300]
    return st.one_of(st.floats(0.0, 20.0), st.sampled_from(edges),
                     st.sampled_from([math.nan, math.inf]))


def rates(scenario):
    V = scenario.robot.speed_mps
    edges = [V, -V, math.nextafter(V, math.inf), math.nextafter(-V, -math.inf), 0.0, -0.0]
    return st.one_of(st.floats(-2 * V, 2 * V), st.sampled_from(edges),
                     st.sampled_from([math.nan, -math.inf]))


def live_params(scenario):
    """The law's params as the controller the loops run holds them."""
    return CircumnavigationController(scenario).law.law.params


def python_law(r, rdot, params):
    try:
        return blf_range_only_scalar(r, rdot, params)
    except ValueError:  # NonFiniteInputError
        return None


@EXAMPLES
@given(st.data())
def test_the_law_matches_blf_range_only_scalar(c_loop, data):
    scenario = data.draw(scenarios())
    r, rdot = data.draw(ranges(scenario)), data.draw(rates(scenario))
    params = live_params(scenario)
    expected = python_law(r, rdot, params)
    got = c_loop.probe_law(law_constants(params), r, rdot)
    assert (got is None) == (expected is None), (r, rdot, got, expected)
    if got is not None:
        assert same(tuple(got), tuple(expected)), (r, rdot, got, expected)


def test_the_law_is_checked_at_its_barrier_floor(c_loop):
    """An input that drives eta to delta: the floored gap, the breach flag, in both."""
    scenario = validate(apply_overrides(RAW, {}))
    params = live_params(scenario)
    constants = law_constants(params)
    breaches = 0
    for r in np.linspace(scenario.circles.auxiliary_m, 3.0, 400):
        for rdot in np.linspace(-scenario.robot.speed_mps, scenario.robot.speed_mps, 41):
            expected = blf_range_only_scalar(float(r), float(rdot), params)
            got = c_loop.probe_law(constants, float(r), float(rdot))
            assert same(tuple(got), tuple(expected)), (r, rdot)
            breaches += expected[3]
    assert breaches > 0  # the grid reaches the floor, so the floored branch is compared too


def python_wheels(V, omega):
    try:
        return tuple(unicycle_to_wheels(V, omega))
    except (OverflowError, ValueError):  # round() of inf or nan
        return None


@EXAMPLES
@given(st.data())
def test_the_wheel_command_matches_unicycle_to_wheels(c_loop, data):
    scenario = data.draw(scenarios())
    constants = drive_constants(CircumnavigationController(scenario))
    unit, base, V = constants.unit_mps, constants.wheel_base, constants.speed
    tie = data.draw(st.integers(-2000, 2000)) + 0.5  # a left command of exactly k + 1/2 units
    omega = data.draw(st.one_of(
        st.floats(-100.0, 100.0), st.floats(-1e300, 1e300),
        st.just(2.0 * (V - tie * unit) / base),
        st.sampled_from([0.0, math.inf, -math.inf, math.nan])))
    expected, got = python_wheels(V, omega), c_loop.probe_wheels(constants, omega)
    assert (got is None) == (expected is None), (omega, got, expected)
    if got is not None:
        assert same(tuple(got), expected), (omega, got, expected)


@EXAMPLES
@given(st.one_of(st.floats(allow_nan=False, allow_infinity=False),
                 st.integers(-10**6, 10**6).map(lambda k: k + 0.5),
                 st.integers(-2**53, 2**53).map(float)))
def test_rounding_is_pythons_half_to_even(c_loop, x):
    assert c_loop.probe_round(x) == float(round(x))


unit_quaternions = st.tuples(*[st.floats(-1.0, 1.0)] * 4).filter(
    lambda q: sum(v * v for v in q) > 1e-3).map(
    lambda q: tuple(v / math.sqrt(sum(w * w for w in q)) for v in q))


@pytest.fixture(scope="module")
def physics():
    return KheperaPhysics()


@EXAMPLES
@given(xy=st.tuples(st.floats(-5, 5), st.floats(-5, 5)), q=unit_quaternions)
def test_the_pose_matches_khepera_physics_pose(c_loop, physics, xy, q):
    qfree = (*xy, 0.02, *q)
    physics._qfree[:] = qfree  # the free joint's qpos, as MuJoCo leaves it after a step
    assert same(c_loop.probe_pose(qfree), physics.pose())


@pytest.fixture(scope="module")
def sensor():
    config = MocapConfig(rate_hz=100.0, position_noise_m=0.003, yaw_noise_rad=0.03,
                         latency_s=0.01, dropout_rate=0.2, dropout_burst_s=0.05, blackouts_s=())
    return MocapSensor(config, 2 * 10**9, np.random.default_rng(1), np.random.default_rng(2))


@EXAMPLES
@given(data=st.data(), xy=st.tuples(st.floats(-5, 5), st.floats(-5, 5)), q=unit_quaternions)
def test_a_mocap_frame_matches_mocap_sensor_measure(c_loop, physics, sensor, data, xy, q):
    n = data.draw(st.integers(0, sensor.frame_count - 1))
    qfree = (*xy, 0.02, *q)
    physics._qfree[:] = qfree
    frame = sensor.measure(n, *physics.pose())
    valid, x, y, yaw = c_loop.probe_capture(qfree, tuple(sensor.noise_table[n]),
                                            bool(sensor.lost_mask[n]), TWO_PI)
    assert same((valid, x, y, yaw), (frame.valid, frame.x_m, frame.y_m, frame.yaw_rad))


@EXAMPLES
@given(st.lists(st.tuples(st.floats(0.0, 5.0), st.floats(0.0, 0.05), st.booleans()),
                min_size=1, max_size=30))
def test_the_range_rate_matches_range_rate_estimator(c_loop, steps):
    """Frames at increasing controller times (a zero step included: T = 0 holds the rate);
    ``restart``: a watchdog stop came before the frame, which resets the estimator."""
    t, frames = 0.0, []
    for r, dt, restart in steps:
        t += dt
        frames.append((r, t, restart))
    python = RangeRateEstimator((0.0, 0.0))
    expected = []
    for r, now_s, restart in frames:
        if restart:
            python.reset()
        _, rdot, period = python.update(r, 0.0, now_s)
        expected.append((rdot, period))
    got = c_loop.probe_euler(frames)
    assert same(tuple(got), tuple(expected))


# ------------------------------------------------------- the C interface owns what it reads


@pytest.fixture(scope="module")
def loop_arguments():
    """The seven groups a real run hands the C ``Loop`` (paper scenario, 2 s)."""
    from twin.scenario import load_scenario
    from twin.sim.compiled import glue
    from twin.sim.loop import run_scenario

    from .conftest import PAPER_MULTI

    captured, real = [], glue.Loop
    patch = pytest.MonkeyPatch()
    patch.setattr(glue, "Loop", lambda *groups: captured.append(groups) or real(*groups))
    try:
        run_scenario(load_scenario(PAPER_MULTI, {"duration_s": 2.0}), engine="compiled")
    finally:
        patch.undo()
    return captured[0]


def test_the_layout_is_the_glue_named_tuples(c_loop):
    from twin.sim.compiled.layout import GROUPS

    assert {name: group._fields for name, group in GROUPS.items()} == c_loop.LAYOUT
    assert list(GROUPS) == ["schedule", "mocap", "physics", "controller", "law", "drive", "trace"]


def _with(groups, group: str, **fields):
    index = ["schedule", "mocap", "physics", "controller", "law", "drive", "trace"].index(group)
    out = list(groups)
    out[index] = out[index]._replace(**fields)
    return out


def test_the_loop_checks_element_types_lengths_and_writability(c_loop, loop_arguments):
    groups = loop_arguments
    times = groups[0].times
    with pytest.raises(TypeError, match="schedule.times must hold int64"):
        c_loop.Loop(*_with(groups, "schedule", times=times.astype(np.float64)))
    with pytest.raises(ValueError, match="trace columns of unequal lengths"):
        c_loop.Loop(*_with(groups, "trace", x=groups[6].x[:-1]))
    read_only = groups[6].t_ns.view()
    read_only.flags.writeable = False
    with pytest.raises(TypeError, match="trace.t_ns must be a C-contiguous writeable array"):
        c_loop.Loop(*_with(groups, "trace", t_ns=read_only))
    with pytest.raises(ValueError, match="qfree must be the free joint's 7 qpos"):
        c_loop.Loop(*_with(groups, "physics", qfree=groups[2].qfree[:6]))
    with pytest.raises(ValueError, match="wheel actuator outside ctrl"):
        c_loop.Loop(*_with(groups, "physics", act_left=len(groups[2].ctrl)))
    with pytest.raises(TypeError, match="Loop takes 7 groups"):
        c_loop.Loop(*groups[:6])
    with pytest.raises(TypeError, match="law must be a tuple of 14 fields"):
        c_loop.Loop(*_with(groups, "law")[:4], tuple(groups[4])[:-1], *groups[5:])


def test_the_loop_checks_every_index_it_reads(c_loop, loop_arguments):
    groups = loop_arguments
    schedule = groups[0]
    for kind, what in ((2, "tick"), (0, "capture of frame"), (1, "command of tick")):
        indices, kinds = schedule.indices.copy(), schedule.kinds.copy()
        indices[0], kinds[0] = 10**9, kind
        loop = c_loop.Loop(*_with(groups, "schedule", indices=indices, kinds=kinds))
        with pytest.raises(IndexError, match=f"event 0: {what} 1000000000 out of range"):
            loop.run_block(0)
    frames = schedule.frame_for_tick.copy()
    frames[:] = groups[1].lost.size
    loop = c_loop.Loop(*_with(groups, "schedule", frame_for_tick=frames))
    with pytest.raises(IndexError, match="frame .* out of range"):
        loop.run_block(10**18)


def test_the_loop_holds_its_buffers_until_it_is_freed(c_loop, loop_arguments):
    import sys

    groups = loop_arguments
    column = groups[6].x
    before = sys.getrefcount(column)
    loop = c_loop.Loop(*groups)
    assert sys.getrefcount(column) == before + 1  # the Loop's Py_buffer holds the array
    del loop
    assert sys.getrefcount(column) == before
