"""What a fleet sweep found about the robots and each other: the ``fleet`` block of sweep.json.

Over the finished rows (status ok) of each group (every grid point, and all rows):

- touched: ``touched`` true (two centres within ``contact_distance_m`` or a MuJoCo contact
  between two robots); MuJoCo contact: ``mujoco_contact`` true; breached: ``safe`` false (a
  robot closer to H than r_s). Each a count of the finished runs with its 95 % Wilson interval.
- where a touch happened: *in the transient* when its ``contact_time_s`` is before
  ``fleet_converged_at_s`` (the last robot's settling onto C_d) or some robot never converged;
  *on the circle* when at or after it. With three or more robots "the last robot" may not be one
  of the pair that touched, so "in the transient" is the wider of the two.
- ``min_robot_distance_m``: the smallest, the 5th percentile and the median over the finished
  runs (numpy's linear-interpolation percentile) [m].
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from twin.sweeps.intervals import Rate, wilson
from twin.sweeps.table import is_failed, is_number

Row = Mapping[str, Any]


def is_fleet_row(row: Row) -> bool:
    """The row is a fleet run's (it has a robot count)."""
    return isinstance(row.get("robot_count"), int)


def touch_phase(row: Row) -> str | None:
    """``"transient"``, ``"circle"`` or None (no touch), as the module docstring defines."""
    if row.get("touched") is not True:
        return None
    at, settled = row.get("contact_time_s"), row.get("fleet_converged_at_s")
    if not is_number(at) or not is_number(settled):
        return "transient"
    return "transient" if at < settled else "circle"


def distance_figures(rows: Sequence[Row]) -> dict[str, float | None]:
    """Smallest, 5th percentile and median ``min_robot_distance_m`` of ``rows`` [m]."""
    values = np.array([r["min_robot_distance_m"] for r in rows
                       if is_number(r.get("min_robot_distance_m"))], dtype=float)
    if not values.size:
        return {"min_m": None, "p5_m": None, "median_m": None}
    return {"min_m": float(values.min()), "p5_m": float(np.percentile(values, 5.0)),
            "median_m": float(np.median(values))}


def group_counts(name: str, rows: Sequence[Row]) -> dict[str, Any]:
    """One group's counts and rates (module docstring)."""
    done = [r for r in rows if not is_failed(r)]
    phases = [touch_phase(r) for r in done]
    counts = sorted({r["robot_count"] for r in done if is_fleet_row(r)})
    return {
        "group": name,
        "runs": len(rows),
        "finished": len(done),
        "robot_count": counts,
        "touched": wilson(sum(r.get("touched") is True for r in done), len(done)).as_dict(),
        "mujoco_contact": wilson(sum(r.get("mujoco_contact") is True for r in done),
                                 len(done)).as_dict(),
        "breached": wilson(sum(r.get("safe") is False for r in done), len(done)).as_dict(),
        "touched_in_transient": phases.count("transient"),
        "touched_on_circle": phases.count("circle"),
        "all_converged": wilson(sum(r.get("all_converged") is True for r in done),
                                len(done)).as_dict(),
        "min_robot_distance": distance_figures(done),
        "fleet_converged_at_s_median": _median(r.get("fleet_converged_at_s") for r in done),
        "final_range_spread_m_max": _max(_spread(r) for r in done),
    }


def fleet_counts(rows: Sequence[Row], groups: Mapping[str, Sequence[Row]]) -> dict[str, Any] | None:
    """The sweep.json ``fleet`` block: ``all`` and one entry per group (grid point); None when
    no row is a fleet run's."""
    if not any(is_fleet_row(r) for r in rows):
        return None
    return {"all": group_counts("all", rows),
            "groups": [group_counts(name, members) for name, members in groups.items()]}


def _spread(row: Row) -> float | None:
    low, high = row.get("final_range_min_m"), row.get("final_range_max_m")
    return high - low if is_number(low) and is_number(high) else None


def _median(values: Any) -> float | None:
    numbers = [v for v in values if is_number(v)]
    return float(np.median(numbers)) if numbers else None


def _max(values: Any) -> float | None:
    numbers = [v for v in values if is_number(v)]
    return max(numbers) if numbers else None


def rate_text(rate: Mapping[str, Any]) -> str:
    """``3/12 = 25 % (95 % CI 9-53 %)`` from a ``Rate.as_dict``."""
    low, high = rate["ci95"]
    return Rate(rate["count"], rate["runs"], low, high).text()


def fleet_sentence(block: Mapping[str, Any]) -> str:
    """One sentence for the finding: touches and the closest two robots came."""
    every = block["all"]
    d = every["min_robot_distance"]
    shown = "n/a" if d["median_m"] is None else (
        f"median {d['median_m']:.3f} m, 5th percentile {d['p5_m']:.3f} m, "
        f"smallest {d['min_m']:.3f} m")
    return (f"Two robots touched in {rate_text(every['touched'])} of the finished runs "
            f"({every['touched_in_transient']} in the transient, {every['touched_on_circle']} on "
            f"the circle); closest two robots came: {shown}.")


def fleet_markdown(block: Mapping[str, Any]) -> list[str]:
    """report.md's section on the robots: one table line per group."""
    lines = [
        "## Robots and each other",
        "",
        "Touched: two centres within contact_distance_m or a MuJoCo contact between robots; "
        "transient / circle: the first touch before / after the last robot settled onto C_d. "
        "Rates over finished runs, 95 % Wilson intervals.",
        "",
        "| group | robots | finished | touched (rate, 95 % CI) | transient / circle | MuJoCo "
        "contact | breached r_s | min robot distance: median / 5th pct / smallest [m] |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for group in [*block["groups"], block["all"]]:
        d = group["min_robot_distance"]
        dist = "n/a" if d["median_m"] is None else \
            f"{d['median_m']:.3f} / {d['p5_m']:.3f} / {d['min_m']:.3f}"
        robots = ", ".join(str(n) for n in group["robot_count"])
        lines.append(
            f"| {group['group']} | {robots} | {group['finished']} | "
            f"{rate_text(group['touched'])} | {group['touched_in_transient']} / "
            f"{group['touched_on_circle']} | {rate_text(group['mujoco_contact'])} | "
            f"{rate_text(group['breached'])} | {dist} |")
    return lines
