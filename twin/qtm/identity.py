"""What the stand-in says it is: the QTM version and build it reports, as QTM words it.

``QTMVersion`` is answered ``QTM Version is <major>.<minor> (build <n>)``, the form qualisys-js-rt
parses with ``/QTM (\\d+)\\.(\\d+)(?: (?:Beta)|(?:Alpha))? \\(build (\\d+)\\)/`` (anything else
crashes it) and the discovery reply carries ``QTM <major>.<minor> (build <n>)``. The numbers are a
plausible QTM 2024.2 build, not a real QTM's; the twin's own name is in the parameter XML
(a comment) and the discovery reply's host name, never in these strings.
"""

from __future__ import annotations

QTM_MAJOR, QTM_MINOR, QTM_BUILD = 2024, 2, 21400
"""QTM version and build the stand-in reports."""

QTM_NAME = f"QTM {QTM_MAJOR}.{QTM_MINOR} (build {QTM_BUILD})"
QTM_VERSION_REPLY = f"QTM Version is {QTM_MAJOR}.{QTM_MINOR} (build {QTM_BUILD})"
"""The ``QTMVersion`` reply text."""
