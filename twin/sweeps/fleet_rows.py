"""A fleet run (``[[robots]]`` or ``[fleet] count``, docs/fleet.md) as one row of results.csv.

The single-robot columns (``SUMMARY_COLUMNS``) of a fleet row are the fleet's where the fleet
summary has them: ``min_range_m`` (the closest approach of any robot to H), ``safe`` (every
robot safe), ``safety_breaches`` (summed over the robots), ``duration_s``; every other one
(``aux_entries``, ``final_range_m``, ``converged_at_s``, wheel speeds, loop statistics ...) is
the **worst robot's**: the robot with the smallest ``min_range_m`` (the first in file order on a
tie). The fleet's own figures are the ``FLEET_COLUMNS``:

- ``robot_count``; ``min_robot_distance_m``: closest centre distance of any two robots over the
  run [m], sampled at every MoCap capture instant; ``closest_pair`` ("a; b"); ``closest_time_s``;
- ``touched``: two centres came within ``contact_distance_m`` (default 0.14 m, two body radii)
  or MuJoCo reported a contact between two robots; ``contact_time_s``: the first such instant
  [s]; ``mujoco_contact``, ``mujoco_contact_time_s``: MuJoCo's own contact alone;
- ``all_converged``: every robot converged onto C_d; ``fleet_converged_at_s``: the last
  robot's ``converged_at_s`` [s] (empty unless all converged);
- ``final_range_min_m``, ``final_range_max_m``: the smallest and largest robot final range [m]
  (their difference is the final range spread).

The certificate columns of a fleet row (``combine_certificates``): certified when every robot's
own start is certified (a certificate of each robot alone: it says nothing about collisions),
in Theta when every robot starts in Theta, ``eta0`` the largest, the guaranteed range the
smallest, the kappa columns the first robot's.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

Row = dict[str, Any]

FLEET_COLUMNS = (
    "robot_count",
    "min_robot_distance_m",
    "closest_pair",
    "closest_time_s",
    "touched",
    "contact_time_s",
    "mujoco_contact",
    "mujoco_contact_time_s",
    "all_converged",
    "fleet_converged_at_s",
    "final_range_min_m",
    "final_range_max_m",
)
"""The columns a fleet sweep's table adds after the single-robot ones (module docstring)."""
FLEET_TOP_KEYS = ("scenario", "duration_s", "min_range_m", "safe", "safety_breaches", "status",
                  "error")
"""Top-level keys of a fleet summary that stand for the whole fleet in its row."""


def worst_robot(summary: Mapping[str, Any]) -> str:
    """The robot with the smallest ``min_range_m`` (file order breaks a tie; a robot without
    one counts last)."""
    robots = summary["robots"]

    def key(item: tuple[int, str]) -> tuple[float, int]:
        value = robots[item[1]].get("min_range_m")
        return (value if isinstance(value, (int, float)) else float("inf"), item[0])

    return min(enumerate(robots), key=key)[1]


def fleet_row_summary(summary: Mapping[str, Any]) -> dict[str, Any]:
    """A single-robot-shaped summary of a fleet run: the worst robot's fields under the fleet's
    ``FLEET_TOP_KEYS``."""
    worst = dict(summary["robots"][worst_robot(summary)]) if summary["robots"] else {}
    worst.update({key: summary.get(key) for key in FLEET_TOP_KEYS})
    worst["expectations"] = summary.get("expectations") or []
    return worst


def fleet_fields(summary: Mapping[str, Any]) -> Row:
    """The ``FLEET_COLUMNS`` of a fleet summary (module docstring)."""
    fleet, robots = summary["fleet"], list(summary["robots"].values())
    converged = [r.get("converged_at_s") for r in robots]
    everyone = bool(robots) and all(r.get("converged") is True for r in robots)
    finals = [r["final_range_m"] for r in robots if isinstance(r.get("final_range_m"), float)]
    pair = fleet.get("closest_pair")
    return {
        "robot_count": summary.get("robot_count", len(robots)),
        "min_robot_distance_m": fleet.get("min_robot_distance_m"),
        "closest_pair": list(pair) if pair else None,
        "closest_time_s": fleet.get("closest_time_s"),
        "touched": bool(fleet.get("touched")),
        "contact_time_s": fleet.get("contact_time_s"),
        "mujoco_contact": bool(fleet.get("mujoco_contact_pairs")),
        "mujoco_contact_time_s": fleet.get("mujoco_contact_time_s"),
        "all_converged": everyone,
        "fleet_converged_at_s": max(converged) if everyone and None not in converged else None,
        "final_range_min_m": min(finals) if finals else None,
        "final_range_max_m": max(finals) if finals else None,
    }


def combine_certificates(each: Mapping[str, Row]) -> Row:
    """The certificate columns of a fleet row from each robot's (name -> columns)."""
    rows = list(each.values())
    out = dict(rows[0])
    thetas = [r.get("in_theta") for r in rows]
    etas = [r["eta0"] for r in rows if r.get("eta0") is not None]
    bounds = [r["guaranteed_min_range_m"] for r in rows
              if r.get("guaranteed_min_range_m") is not None]
    out.update(
        certified=all(r.get("certified") is True for r in rows),
        certificate_reasons=[f"{name}: {reason}" for name, r in each.items()
                             for reason in r.get("certificate_reasons") or ()],
        in_theta=None if None in thetas else all(thetas),
        eta0=max(etas) if len(etas) == len(rows) else None,
        guaranteed_min_range_m=min(bounds) if len(bounds) == len(rows) else None,
    )
    return out
