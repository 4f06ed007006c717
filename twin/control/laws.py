"""The paper's turn-rate laws under one import: phi/eta/W, the BLF law and Cao et al.'s baseline.

The maths lives in ``control.phi`` (phi, eta, W), ``control.blf`` (the BLF law) and
``control.cao`` (the baseline); this module re-exports their public names.
"""

from twin.control.blf import (
    DEFAULT_BARRIER_FLOOR,
    BLFParams,
    _blf_core_scalar,
    blf_range_only_scalar,
    blf_turn_rate,
    blf_turn_rate_range_only,
)
from twin.control.cao import cao_turn_rate, cao_turn_rate_from_bearing
from twin.control.inputs import (
    DIRECTIONS,
    ParameterError,
    _require_direction,
    _require_positive,
)
from twin.control.law_output import LawOutput
from twin.control.phi import Geometry, barrier_W, eta, gain_k, geometry, phi

_geometry = geometry  # the name the reference model and older callers use

__all__ = [
    "DEFAULT_BARRIER_FLOOR", "DIRECTIONS", "BLFParams", "Geometry", "LawOutput", "ParameterError",
    "_blf_core_scalar", "_geometry", "_require_direction", "_require_positive", "barrier_W",
    "blf_range_only_scalar", "blf_turn_rate", "blf_turn_rate_range_only", "cao_turn_rate",
    "cao_turn_rate_from_bearing", "eta", "gain_k", "geometry", "phi",
]
