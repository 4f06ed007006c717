"""``ideal = true``: the exact limit of the paper's model, as scenario keys and as the reference.

Ideal sensing is the set of keys ``IDEAL_KEYS`` (filled in where the scenario does not give them):
a fine physics step, MoCap frames at the loop's ticks with no latency, noise or loss, no loop
jitter, no command latency, range from the MoCap poses and the range rate over frame stamps, a
robot rolling at V from the start. Ideal actuation is the plant's (``KheperaPhysics(ideal=True)``,
``drive.exact_wheels``): the wheels get V -+ Omega d_w / 2 exactly, with no speed clamp, no
acceleration limit, a one-step servo and tyres that do not slip; ``[robot_model]`` keys must
keep their nominal values (the controller converts with the nominal robot, and ideal actuation
replaces its acceleration limit, servo and tyre friction). The exact wheel speeds are the offline
loop's (``sim.closed_loop``); ``twin serve``'s plant gets the ideal physics but applies the
integer commands its robot endpoint receives, and the compiled loop refuses ``ideal = true``.

A key of ``IDEAL_KEYS`` (or of ``[robot_model]``) given with ``ideal = true`` and another value
is a ``ScenarioError`` naming both keys, before any work: nothing is silently overridden. The one
exception is ``--set ideal=true`` on a scenario file that does not say ``ideal`` itself: the
file's own ``IDEAL_KEYS`` are its setting, which the ideal limit replaces, and the replaced keys
are named (``Scenario.ideal_replaced``, ``replaced_note``, ``summary.json``'s ``ideal_replaced``).

``exact_unicycle(scenario)`` is the reference these runs are measured against: the exact-arc
unicycle of ``twin.control.unicycle`` under the scenario's own law, through the law interface
(``Measurement`` with the exact range and range rate at the scenario's ticks).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import fields
from typing import Any

from twin.control.unicycle import TickState, UnicycleRun, integrate_unicycle
from twin.errors import ScenarioError
from twin.law.binding import bind_law
from twin.law.record import Measurement
from twin.robot.robot_params import RobotModel
from twin.scenario.config import Scenario

IDEAL_KEY = "ideal"
IDEAL_KEYS: dict[str, Any] = {
    "physics.timestep_s": 0.001,
    "controller.rate_hz": 200.0,
    "controller.jitter_s": 0.0,
    "mocap.rate_hz": 200.0,  # a frame at every tick, so the law reads the range at its tick
    "mocap.latency_s": 0.0,
    "mocap.position_noise_m": 0.0,
    "mocap.yaw_noise_deg": 0.0,
    "mocap.z_noise_m": 0.0,
    "mocap.tilt_noise_deg": 0.0,
    "mocap.dropout_rate": 0.0,
    "mocap.blackouts_s": [],
    "link.latency_s": 0.0,
    "ranging.source": "mocap",
    "estimator.kind": "euler_stamp",
    "robot.start_from_rest": False,
}
"""The keys ``ideal = true`` sets, with their values (ideal sensing; see the module docstring)."""
ALSO_SAME = {"controller.range_rate_clock": "frame"}
"""Old-name keys that may accompany ``ideal = true`` only with this value."""
NOMINAL = {f.name: f.default for f in fields(RobotModel)}
"""``[robot_model]`` keys may accompany ``ideal = true`` only with these (the MJCF's) values."""


def _get(raw: Mapping[str, Any], dotted: str) -> tuple[bool, Any]:
    section, _, key = dotted.rpartition(".")
    table = raw.get(section, {}) if section else raw
    if isinstance(table, Mapping) and key in table:
        return True, table[key]
    return False, None


def _same(given: Any, ideal: Any) -> bool:
    if isinstance(ideal, float):
        return (not isinstance(given, bool) and isinstance(given, (int, float))
                and float(given) == ideal)
    return type(given) is type(ideal) and given == ideal


def _conflict(dotted: str, given: Any, ideal: Any) -> ScenarioError:
    return ScenarioError(dotted, given, f"contradicts {IDEAL_KEY} = true, which sets {dotted} = "
                         f"{ideal!r}; give one of the two keys, not both (--unset {dotted} "
                         "drops the file's)")


def with_ideal(raw: Mapping[str, Any]) -> dict[str, Any]:
    """``raw`` with the ``IDEAL_KEYS`` filled in (a copy of the touched tables), for a scenario
    whose top-level ``ideal`` is true. ``ScenarioError`` for a key given with another value."""
    for dotted, value in {**IDEAL_KEYS, **ALSO_SAME}.items():
        given, current = _get(raw, dotted)
        if given and not _same(current, value):
            raise _conflict(dotted, current, value)
    table = raw.get("robot_model", {})
    for key, value in table.items() if isinstance(table, Mapping) else ():
        nominal = NOMINAL.get(key)
        if nominal is not None and not _same(value, nominal):
            raise ScenarioError(f"robot_model.{key}", value, f"contradicts {IDEAL_KEY} = true "
                                f"(ideal actuation is the nominal robot, {key} = {nominal!r}, "
                                "without wheel limits); give one of the two, not both")
    out = dict(raw)
    for dotted, value in IDEAL_KEYS.items():
        section, _, key = dotted.rpartition(".")
        if dotted == "estimator.kind" and _get(raw, "controller.range_rate_clock")[0]:
            continue  # the old name gave it already ("frame", checked above)
        table = out.get(section, {})
        if not isinstance(table, Mapping):
            continue  # not a table: the section's own check says so
        out[section] = {**table, key: table.get(key, list(value) if isinstance(value, list)
                                                  else value)}
    return out


def is_ideal_value(dotted: str, value: Any) -> bool:
    """Whether ``value`` of ``dotted`` is what ``ideal = true`` sets (``Scenario.replace``)."""
    return dotted in IDEAL_KEYS and _same(value, IDEAL_KEYS[dotted])


def exact_unicycle(scenario: Scenario, ticks_s: Any = None) -> UnicycleRun:
    """The scenario's law on the exact unicycle (``control.unicycle.integrate_unicycle``) from
    its start pose at V, the law evaluated through the law interface at ``ticks_s`` [s] (default:
    the jitter-free ticks k / controller.rate_hz below duration_s) with the exact range [m] and
    range rate -V cos(theta) [m/s] (and the true bearing with ``bearing_source = "true"``), and
    its Omega held to the next tick; built and ``reset()`` once, as a run's controller does."""
    c, r = scenario.controller, scenario.robot
    if ticks_s is None:
        count = -(-scenario.duration_ns // c.period_ns)
        ticks_s = [k * c.period_ns / 1e9 for k in range(count)]
    law = bind_law(scenario)
    law.reset()
    use_bearing = c.bearing_source == "true"

    def turn_rate(state: TickState) -> float:
        m = Measurement(t_s=state.t_s, period_s=state.period_s, range_m=state.range_m,
                        range_rate_mps=state.range_rate_mps,
                        bearing_rad=state.bearing_rad if use_bearing else math.nan,
                        speed_mps=r.speed_mps, circles=scenario.circles, direction=c.direction,
                        params=law.params)
        return law.evaluate(m)[0]

    return integrate_unicycle(turn_rate, (r.x_m, r.y_m, r.heading_rad), r.speed_mps, ticks_s,
                              scenario.duration_s, (scenario.target.x_m, scenario.target.y_m))


def file_keys_ideal_replaces(file_raw: Mapping[str, Any],
                             overrides: Mapping[str, Any]) -> list[tuple[str, Any, Any]]:
    """The keys of a scenario *file* that ``ideal = true`` replaces: (dotted, the file's value,
    the ideal value) for every ``IDEAL_KEYS`` / ``ALSO_SAME`` key the file gives with another
    value and the overrides (``--set``/``--unset``) leave alone. A scenario file describes a
    setting; asking for its ideal limit replaces that setting's sensing keys (and says so), while
    a key given with ``ideal = true`` on the command line still contradicts it."""
    replaced = []
    for dotted, value in {**IDEAL_KEYS, **ALSO_SAME}.items():
        given, current = _get(file_raw, dotted)
        if given and dotted not in overrides and not _same(current, value):
            replaced.append((dotted, current, value))
    return replaced


def drop_keys(raw: dict[str, Any], dotted_keys: list[str]) -> dict[str, Any]:
    """``raw`` without ``dotted_keys`` (copies of the touched tables)."""
    out = dict(raw)
    for dotted in dotted_keys:
        section, _, key = dotted.rpartition(".")
        table = out.get(section)
        if isinstance(table, Mapping) and key in table:
            out[section] = {k: v for k, v in table.items() if k != key}
    return out


def replaced_note(scenario: Scenario) -> str | None:
    """One line naming the file's keys ``ideal = true`` replaced (None when it replaced none)."""
    if not scenario.ideal_replaced:
        return None
    items = ", ".join(f"{key} = {was!r} -> {now!r}" for key, was, now in scenario.ideal_replaced)
    return f"twin: note: ideal = true replaces the scenario file's {items}"
