"""The controller a lab script runs each tick: MoCap frame -> range, range-rate -> law -> wheels.

``controller`` (``CircumnavigationController``, its per-tick ``ControlStep``), ``protocols``
(``Estimator`` and ``RangeFilter``: what an estimator and a range filter must offer),
``estimator`` (the paper's Euler difference), ``range_pipeline`` (every estimator kind and range
source), ``kalman``, ``alpha_beta``, ``line_fit`` (the range filters). The offline twin and the
real lab runner share it; it knows nothing of the simulator.
"""

from twin.controller.alpha_beta import AlphaBetaFilter, kalata_gains
from twin.controller.controller import CircumnavigationController, ControlStep
from twin.controller.estimator import RangeRateEstimator, euler_rate
from twin.controller.kalman import MAX_REJECTS, ConstantVelocityKalman
from twin.controller.line_fit import SlidingLineFit
from twin.controller.protocols import Estimator, RangeFilter
from twin.controller.range_pipeline import (
    EULER_KINDS,
    RangeRatePipeline,
    make_estimator,
    make_filter,
)

__all__ = [
    "EULER_KINDS", "MAX_REJECTS", "AlphaBetaFilter", "CircumnavigationController",
    "ConstantVelocityKalman", "ControlStep", "Estimator", "RangeFilter", "RangeRateEstimator",
    "RangeRatePipeline", "SlidingLineFit", "euler_rate", "kalata_gains", "make_estimator",
    "make_filter",
]
