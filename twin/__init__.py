"""Khepera IV digital twin for range-based safe circumnavigation of a hostile target.

Data flows one way, one subpackage per layer: scenario -> robot (plant) and controller -> sim
(the loop) -> trace -> recording (and sweep, lab) -> cli. The paper's mathematics lives in
:mod:`twin.control` and has no MuJoCo or I/O in it. ``docs/architecture.md`` draws the layers;
``pyproject.toml`` holds them as import-linter contracts.
"""

__version__ = "0.1.0"
