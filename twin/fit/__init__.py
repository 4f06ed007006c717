"""Twin versus lab: replay a lab run in the twin (``replay``) and fit the twin to lab runs
(``calibrate``).

``lab_run`` (a lab run folder read back, its scenario), ``replay_sim`` (the twin's predictions
over a lab run's segments), ``replay`` (their errors, replay.json), ``calibrate`` (least squares
over the fittable keys), ``uncertainty`` (their standard errors), ``fit_file`` (FIT.toml). Every
name loads on first use (PEP 562): they run the simulator. The functions named like their
modules (``calibrate.calibrate``, ``replay.replay``) are imported from those modules.
"""

from __future__ import annotations

from twin.lazy import lazy_attributes

_LAZY = {
    "FITTABLE": "calibrate",
    "FitResult": "calibrate",
    "parse_params": "calibrate",
    "format_fit": "fit_file",
    "write_fit": "fit_file",
    "LabRun": "lab_run",
    "lab_scenario": "lab_run",
    "load_lab_run": "lab_run",
    "REPLAY_JSON": "replay",
    "format_replay": "replay",
    "write_replay": "replay",
    "Predictions": "replay_sim",
    "predict": "replay_sim",
}
"""Public name -> its module, imported on first use (PEP 562)."""

__all__ = [*_LAZY]


__getattr__ = lazy_attributes(__name__, _LAZY)
