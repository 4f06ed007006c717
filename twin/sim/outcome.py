"""How a run ended: "ok", or the one line that says why it stopped (a run that fails always
ends with readable logs and a summary, never a traceback)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass

from twin.errors import SimulationDivergedError


@dataclass
class RunOutcome:
    """``status`` "ok" | "error", ``error`` the reason (None when ok), ``interrupted`` Ctrl-C."""

    status: str = "ok"
    error: str | None = None
    interrupted: bool = False


@contextlib.contextmanager
def run_outcome() -> Iterator[RunOutcome]:
    """Run the body; a divergence, a Ctrl-C or any other exception becomes the outcome's
    ``status = "error"`` with its reason instead of propagating."""
    outcome = RunOutcome()
    try:
        yield outcome
    except SimulationDivergedError as exc:
        outcome.status, outcome.error = "error", str(exc)
    except KeyboardInterrupt:
        outcome.status, outcome.error, outcome.interrupted = "error", "interrupted (Ctrl-C)", True
    except Exception as exc:  # a run must always end with readable logs and a summary
        outcome.status, outcome.error = "error", f"{type(exc).__name__}: {exc}"
