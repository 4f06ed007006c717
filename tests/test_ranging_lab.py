"""The lab runner with ``ranging.source = "radio"``: the radio model on the measured MoCap range,
over real loopback sockets in virtual time (the synthetic robot of ``test_lab_runner`` circles
at r = 1 m)."""

from __future__ import annotations

import numpy as np

from twin.robot.ranging import RadioRanging
from twin.scenario.streams import RunGenerators

from .test_lab_runner import lab_run, scenario


def test_lab_run_takes_its_range_from_the_emulated_radio():
    extra = ("ranging.source=radio", "ranging.rate_hz=50", "ranging.noise_std_m=0.05",
             "estimator.kind=kalman")
    sc = scenario(2.0, *extra)
    result = lab_run(2.0, scenario_extra=extra)
    assert result.summary["status"] == "ok", result.summary["error"]
    cols = result.runner.trace.view()
    readings = cols["range_meas_m"][np.isfinite(cols["range_meas_m"])]
    distinct = np.unique(readings)
    assert 70 <= distinct.size <= 101  # 50 readings per second, 2 s
    # Each reading is the radio's draw on the measured 1 m range: 1 + noise_n of reading n.
    radio = RadioRanging(sc.ranging, sc.duration_ns, RunGenerators.from_seed(sc.seed).ranging)
    draws = np.array([radio.measure(n, 1.0).range_m for n in range(radio.count)])
    nearest = np.abs(distinct[:, None] - draws[None, :]).min(axis=1)
    assert nearest.max() < 1e-4  # QTM positions are float32 millimetres
    assert 0.03 < np.std(readings - cols["range_m"][np.isfinite(cols["range_meas_m"])]) < 0.07
    assert result.summary["range_error_rms_m"] > 0.03
