"""Khepera IV digital twin for range-based safe circumnavigation of a hostile target.

Data flows one way: scenario -> twin (physics, sensor, loop) -> trace -> recorders and reports.
The paper's mathematics lives in :mod:`twin.control` and has no MuJoCo or I/O in it.
"""

__version__ = "0.1.0"
