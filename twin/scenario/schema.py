"""The scenario file's schema: every section, key, type and default.

Every key carries its unit in its name; angles typed by a user are in degrees (``*_deg``).
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any

from twin.robot.robot_params import RobotModel

# Section -> key -> (type, default). ``REQUIRED`` marks keys without a default; ``None`` marks keys
# that are optional with no default (one of a pair of alternative forms).
REQUIRED = object()
SCHEMA: dict[str, dict[str, tuple[type | tuple[type, ...], Any]]] = {
    "": {
        "name": (str, REQUIRED),
        "description": (str, ""),
        "duration_s": (float, REQUIRED),
        "seed": (int, 0),
        "ideal": (bool, False),  # ideal sensing and actuation (twin.scenario.ideal)
    },
    "target": {
        "x_m": (float, 0.0),
        "y_m": (float, 0.0),
        # how H moves (twin.scenario.target_motion): still | constant_velocity | waypoints |
        # random_walk, with that kind's keys only
        "motion": (str, "still"),
        "velocity_mps": (list, None),  # [vx, vy], constant_velocity
        "waypoints": (list, None),  # [[t_s, x_m, y_m], ...], waypoints
        "speed_mps": (float, None),  # random_walk, or constant_velocity with heading_deg
        "heading_deg": (float, None),  # random_walk: initial heading, anticlockwise from +x
        "turn_rate_max_radps": (float, None),  # random_walk
        "turn_interval_s": (float, None),  # random_walk: how often the turn rate is redrawn
    },
    "robot": {
        "x_m": (float, None),
        "y_m": (float, None),
        "range_m": (float, None),
        "angle_deg": (float, None),
        "bearing_deg": (float, None),
        "heading_deg": (float, None),
        "speed_mps": (float, REQUIRED),
        "start_from_rest": (bool, False),
    },
    "circles": {
        "desired_m": (float, REQUIRED),
        "auxiliary_m": (float, REQUIRED),
        "safety_m": (float, REQUIRED),
    },
    "controller": {
        "law": (str, "blf"),  # "blf" | "cao" | "package.module:attribute" (docs/laws.md)
        "params": (dict, {}),  # [controller.params]: handed to a user's law
        "delta": (float, None),
        "kappa": (float, None),
        "direction": (str, "cw"),
        "rate_hz": (float, 50.0),
        "jitter_s": (float, 0.002),
        "stale_after_s": (float, 0.1),
        "bearing_source": (str, "range_only"),
        "range_rate_clock": (str, None),  # the old name of estimator.kind (sensing.py)
        "barrier_floor": (float, None),  # BLFParams.barrier_floor; absent: the law's default
    },
    "mocap": {
        "rate_hz": (float, 100.0),
        "position_noise_m": (float, 0.0003),
        "yaw_noise_deg": (float, 0.1),
        # The 6D stream of twin serve only (twin.qtm.pose_noise): sub-mm static noise per the
        # facts (shared/facts/khepera4.md); tilt from the marker model over the cap's lever arms.
        "z_noise_m": (float, 0.0003),
        "tilt_noise_deg": (float, 0.2),
        "latency_s": (float, 0.006),
        "dropout_rate": (float, 0.0),
        "dropout_burst_s": (float, 0.05),
        "blackouts_s": (list, []),
    },
    "link": {"latency_s": (float, 0.010)},
    "physics": {"timestep_s": (float, 0.002)},
    # The robot's true properties (twin.robot.robot_params); defaults are the MJCF's values.
    "robot_model": {f.name: (float, f.default) for f in fields(RobotModel)},
    "lab": {"geofence_margin_m": (float, 0.02), "arena_radius_m": (float, 2.5)},
    "summary": {
        "final_window_s": (float, 10.0),
        "converged_range_tol_m": (float, 0.03),
        "converged_bearing_tol_deg": (float, 5.0),
    },
    # Range sensor and range-rate estimator; defaults and tuning rules in sensing.py.
    "ranging": {
        "source": (str, "mocap"),
        **dict.fromkeys(
            (
                "rate_hz",
                "latency_s",
                "noise_std_m",
                "bias_m",
                "scale_error",
                "outlier_probability",
                "outlier_mean_m",
                "loss_probability",
                "stale_after_s",
            ),
            (float, None),
        ),
    },
    "estimator": {
        "kind": (str, None),
        **dict.fromkeys(
            ("noise_std_m", "accel_std_mps2", "window_s", "gate_sigma"), (float, None)
        ),
    },
    # Offline ablations of the law's (r, rdot) (twin.scenario.ablation); off when absent.
    "ablation": {"mode": (str, None), "delay_s": (float, None)},
}
SECTIONS = tuple(s for s in SCHEMA if s)
POSITION_FORMS = (("x_m", "y_m"), ("range_m", "angle_deg"))
DIRECTION_FORMS = (("bearing_deg",), ("heading_deg",))

# Several robots (docs/fleet.md, ``twin.scenario.fleet``): the top-level array ``robots`` (one
# table per robot) and the section ``fleet``; neither is in ``SCHEMA``, so a one-robot scenario's
# sections, defaults and resolved dict are those of before.
FLEET_KEYS = ("robots", "fleet")
FLEET_SCHEMA: dict[str, tuple[type | tuple[type, ...], Any]] = {
    "neighbour_ranges": (bool, False),  # a law's m.neighbours is filled (docs/fleet.md)
    "contact_distance_m": (float, 0.14),  # centre distance counted as touching: 2 body radii
    # the generator form, instead of [[robots]]: count robots on one circle about H(0)
    "count": (int, None),
    "range_m": (float, None),
    "angle_deg": (float, None),  # robot i at angle_deg + i * spacing_deg (default 0)
    "spacing_deg": (float, None),  # default 360 / count
    "bearing_deg": (float, None),  # default 90, or heading_deg
    "heading_deg": (float, None),
}
GENERATOR_KEYS = ("count", "range_m", "angle_deg", "spacing_deg", "bearing_deg", "heading_deg")
MEMBER_SECTIONS = ("controller", "estimator", "robot_model", "ranging", "link")
"""The sections a member of ``[[robots]]`` may override (``[robots.controller]`` ...)."""
MEMBER_KEYS = ("name", "seed", *SCHEMA["robot"], *MEMBER_SECTIONS)
"""Every key a member of ``[[robots]]`` may hold: its name, seed, ``[robot]`` keys, sections."""
SHARED_KEYS = ("target", "circles", "mocap", "physics", "lab", "summary", "duration_s", "ideal",
               "expect")
"""Keys one for the whole run (one QTM system, one physics, one target): not per member."""
