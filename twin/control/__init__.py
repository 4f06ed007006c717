"""The seed paper's mathematics: control laws, design certificate, ideal reference model.

Pure functions and small frozen dataclasses over numpy; no MuJoCo, no I/O. Where each concept
lives: ``circles`` (the three radii, Assumption 1), ``phi`` (phi, eta, W), ``bearing`` (the
bearing theta and its wrap to [0, 2 pi)), ``blf`` (the BLF law), ``blf_robust`` (the BLF law
with a chord guard, docs/robust-law.md), ``cao`` (Cao et al.'s baseline), ``law_output`` (what a
law returns), ``inputs`` (input checks), ``certificate`` and ``certificate_record`` (the design
certificate), ``certificate_robust`` (blf_robust's certificate), ``reference`` and
``reference_crossing`` (the ideal closed loop by RK4 with exact crossings of the auxiliary
circle), ``unicycle`` (the exact-arc unicycle under any sampled law, the reference of ``ideal =
true``), ``kappa_bisection`` (the least kappa for at most one entry into C_a, by bisection on
the reference model). The function ``phi`` is imported from ``twin.control.phi`` (a package
attribute of that name would hide the module).
"""

from twin.control.bearing import TWO_PI, bearing_rad, wrap_bearing
from twin.control.blf import (
    DEFAULT_BARRIER_FLOOR,
    BLFParams,
    blf_core_scalar,
    blf_range_only_scalar,
    blf_turn_rate,
    blf_turn_rate_range_only,
)
from twin.control.blf_robust import (
    GuardState,
    RobustBLFParams,
    RobustOutput,
    robust_range_only_scalar,
    robust_true_bearing_scalar,
)
from twin.control.cao import cao_turn_rate, cao_turn_rate_from_bearing
from twin.control.certificate import LAWS, certify
from twin.control.certificate_record import Certificate
from twin.control.certificate_robust import (
    ErrorPrediction,
    RobustCertificate,
    SensorModel,
    certify_robust,
    predict_errors,
)
from twin.control.circles import Circles, Condition
from twin.control.inputs import DIRECTIONS, ParameterError
from twin.control.kappa_bisection import (
    EntryCount,
    KappaBracket,
    count_entries,
    least_single_entry_kappa,
    scan_entries,
    single_entry_is_upward_closed,
    theta_grid,
)
from twin.control.law_output import LawOutput
from twin.control.phi import Geometry, barrier_W, eta, eta_from_parts, gain_k, geometry
from twin.control.reference import ReferenceTrajectory, simulate_reference
from twin.control.unicycle import (
    TickState,
    UnicycleRun,
    arc_min_range,
    arc_step,
    integrate_unicycle,
)

__all__ = [
    "DEFAULT_BARRIER_FLOOR", "DIRECTIONS", "LAWS", "TWO_PI", "BLFParams", "Certificate", "Circles",
    "Condition", "EntryCount", "ErrorPrediction", "Geometry", "GuardState", "KappaBracket",
    "LawOutput", "ParameterError", "ReferenceTrajectory", "RobustBLFParams", "RobustCertificate",
    "RobustOutput", "SensorModel", "TickState", "UnicycleRun", "arc_min_range", "arc_step",
    "barrier_W", "bearing_rad", "blf_core_scalar", "blf_range_only_scalar", "blf_turn_rate",
    "blf_turn_rate_range_only", "cao_turn_rate", "cao_turn_rate_from_bearing", "certify",
    "certify_robust", "count_entries", "eta", "eta_from_parts", "gain_k", "geometry",
    "integrate_unicycle", "least_single_entry_kappa", "predict_errors", "robust_range_only_scalar",
    "robust_true_bearing_scalar", "scan_entries", "simulate_reference",
    "single_entry_is_upward_closed", "theta_grid", "wrap_bearing",
]
