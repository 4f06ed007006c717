"""The offline closed loop on one simulation clock: the plant with the controller in the loop.

``loop`` (``run_scenario``: one scenario headless, its trace and summary), ``engine`` (which loop
runs: compiled or Python, and why), ``closed_loop`` (the Python loop, the reference the compiled
one must match), ``compiled`` (the same loop in C, its drift guard), ``plant`` (``Plant``: physics,
command link and simulated MoCap on the simulation clock; ``twin serve`` drives it too),
``schedule`` and ``range_events`` (every event of a run, known before it starts), ``interrupts``
(Ctrl-C held to the next tick), ``ablation`` (``[ablation]``: the law fed part of the plant's
truth).

Every name loads on first use (PEP 562): the plant and the loop load MuJoCo.
"""

from __future__ import annotations

from twin.lazy import lazy_attributes

_LAZY = {
    "run_scenario": "loop",
    "EngineChoice": "engine",
    "engine_choice": "engine",
    "run_closed_loop": "closed_loop",
    "Plant": "plant",
    "loop_schedule": "schedule",
    "DeferredInterrupt": "interrupts",
    "AblatedEstimator": "ablation",
    "TruthHistory": "ablation",
    "ablate": "ablation",
}
"""Public name -> its module, imported on first use (PEP 562)."""

__all__ = [*_LAZY]


__getattr__ = lazy_attributes(__name__, _LAZY)
