"""One run of a sweep as one table row: load, certify, simulate; never raises.

``execute_run`` is the default run function the executors map over the runs; ``guarded`` is what
they call, turning anything a run function raises into a ``failed`` row.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from twin.control import certify
from twin.errors import TwinError
from twin.scenario import load_scenario
from twin.scenario.design import certificate_for, law_certificate
from twin.sim.fleet import run_fleet
from twin.sim.loop import run_scenario
from twin.sweeps.fleet_rows import combine_certificates, fleet_fields, fleet_row_summary
from twin.sweeps.model import RunSpec
from twin.sweeps.table import SUMMARY_COLUMNS

Row = dict[str, Any]
RunFunction = Callable[[RunSpec], Row]
"""Maps one run to its table row; must be a module-level function (it is pickled by name)."""


def describe(error: BaseException) -> str:
    """An exception as one line: ``TypeName: message``."""
    text = " | ".join(str(error).splitlines())
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


def base_row(run: RunSpec) -> Row:
    """The part of a row known before the run: index, seed, swept values; status ``failed``."""
    return {"run": run.index, "seed": run.seed, **dict(run.swept), "status": "failed"}


def prepare_row(row: Row, run: RunSpec) -> Any:
    """Load the run's scenario and fill what is known before simulating (initial condition,
    certificate) into ``row``; returns the scenario. Raises what the loader raises."""
    scenario = load_scenario(run.base, run.override_map())
    row["initial_range_m"] = scenario.initial_range_m
    row["initial_bearing_rad"] = scenario.initial_bearing_rad
    if scenario.fleet is not None:
        members = scenario.fleet.members
        row.update(combine_certificates({m.name: scenario_certificate_fields(m.scenario)
                                         for m in members}))
    else:
        row.update(scenario_certificate_fields(scenario))
    return scenario


def scenario_certificate_fields(scenario: Any) -> Row:
    """The certificate columns of one robot's scenario: the paper's for "blf" and "cao", the
    law module's verdict for any other law."""
    if scenario.controller.law in ("blf", "cao"):
        return certificate_fields(certificate_for(scenario))
    return law_certificate_fields(scenario)


def execute_run(run: RunSpec, record_dir: str | None = None) -> Row:
    """Load, certify and simulate one run; never raises (an exception becomes status ``failed``).

    Args:
        run: the run (base scenario, overrides including the derived seed).
        record_dir: when given, the run is written as ``twin run`` writes it (scenario.toml,
            summary.json, trace.csv, run.rrd, run.mcap) into ``record_dir/<index>/``.
    """
    row = base_row(run)
    try:
        scenario = prepare_row(row, run)
        row.update(summary_fields(_simulate(scenario, run, record_dir)))
    except Exception as error:  # a run that raises is recorded, never stops the sweep
        row["status"], row["error"] = "failed", describe(error)
    return row


def _simulate(scenario: Any, run: RunSpec, record_dir: str | None) -> dict[str, Any]:
    """The run's summary dict, with or without ``twin run``'s recordings (a fleet without
    recordings: ``run_fleet``, the Python loop)."""
    if record_dir is None:
        if scenario.fleet is not None:
            return run_fleet(scenario).summary
        return run_scenario(scenario).summary
    from twin.recording.execute import execute
    from twin.recording.run_folder import prepare_run_dir, release_run_dir

    # overwrite: a run folder left by an interrupted session (its run is not in the table)
    out_dir = prepare_run_dir(scenario, Path(record_dir) / f"run-{run.index:06d}", overwrite=True,
                              command="twin sweep")
    try:
        return execute(scenario, out_dir, record=True)
    finally:
        release_run_dir(out_dir)


def certificate_fields(certificate: Any) -> Row:
    """The table's certificate columns: verdict, reasons, Theta membership, kappa thresholds.

    ``kappa_ratio`` = kappa / (k V delta^2 e^(-2 W0)), Theorem 6's threshold as printed;
    ``single_entry_proven``: kappa >= k V delta^2, the threshold the proof supports (see
    ``control.certificate``).
    """
    threshold = _finite_or_none(certificate.kappa_threshold)
    kappa = _finite_or_none(certificate.kappa)
    return {
        "certified": bool(certificate.certified),
        "certificate_reasons": [str(reason) for reason in certificate.reasons],
        "in_theta": bool(certificate.in_theta),
        "eta0": _finite_or_none(certificate.eta0),
        "guaranteed_min_range_m": _finite_or_none(certificate.guaranteed_min_range_m),
        "kappa_threshold": threshold,
        "kappa_ratio": kappa / threshold if threshold and kappa is not None else None,
        "single_entry_proven": bool(certificate.single_entry_proven),
    }


def law_certificate_fields(scenario: Any) -> Row:
    """The certificate columns for a user's law: its module's ``certify(scenario)`` verdict and
    reasons (not certified without one); the paper's quantities are None."""
    try:
        cert = law_certificate(scenario)
    except TwinError as error:
        cert = {"certified": False, "reasons": [str(error)]}
    if cert is None:
        cert = {"certified": False,
                "reasons": [f"no certificate for law {scenario.controller.law!r}"]}
    row: Row = dict.fromkeys(("eta0", "guaranteed_min_range_m", "kappa_threshold",
                              "kappa_ratio"))
    return {**row, "certified": cert.get("certified") is True,
            "certificate_reasons": [str(r) for r in cert.get("reasons", ())],
            "in_theta": theta_membership(scenario), "single_entry_proven": False}


def theta_membership(scenario: Any) -> bool | None:
    """Whether the start lies in the paper's Theta (r0 >= r_a, theta0 in (0, pi), eta(0) <
    delta) for a law other than the paper's two: decided from the scenario's ``controller.delta``
    as for the BLF law; None (not defined) when the scenario sets no delta."""
    delta, kappa = scenario.controller.delta, scenario.controller.kappa
    if delta is None or not math.isfinite(delta) or delta <= 0:
        return None
    kappa = kappa if kappa is not None and math.isfinite(kappa) else None
    return bool(certify(scenario.circles, scenario.robot.speed_mps, delta,
                        kappa, scenario.initial_range_m,
                        scenario.initial_bearing_rad, direction=scenario.controller.direction,
                        law="blf").in_theta)


def summary_fields(summary: dict[str, Any]) -> Row:
    """The table's columns from a ``summary.json`` dict (status and error included); a fleet's
    summary also fills ``FLEET_COLUMNS`` (``fleet_fields``)."""
    if "fleet" in summary and "robots" in summary:
        return {**summary_fields(fleet_row_summary(summary)), **fleet_fields(summary)}
    out = {key: summary.get(key) for key in SUMMARY_COLUMNS if key in summary}
    expectations = summary.get("expectations") or []
    out["expectations_ok"] = all(bool(e.get("pass")) for e in expectations)
    out["status"] = "ok" if summary.get("status") == "ok" else "error"
    out["error"] = summary.get("error")
    return out


def _finite_or_none(value: Any) -> float | None:
    try:
        value = float(value)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def guarded(fn: RunFunction, run: RunSpec) -> Row:
    """``fn(run)``, turning anything it raises into a ``failed`` row (executors call this)."""
    try:
        row = fn(run)
    except Exception as error:
        row = {**base_row(run), "error": describe(error)}
    return row
