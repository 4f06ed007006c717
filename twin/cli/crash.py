"""Where an internal error's traceback goes: a log file, never the terminal.

The file is ``error.log`` in the run folder this process holds (when it holds one), else
``logs/errors/twin-<UTC time>-<pid>.log``, else the system's temporary folder.
"""

from __future__ import annotations

import os
import sys
import tempfile
import traceback
from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path

from twin.paths import LOGS_DIR


def _candidates() -> list[Path]:
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    name = f"twin-{stamp}-{os.getpid()}.log"
    out: list[Path] = []
    claim = sys.modules.get("twin.recording.folder_claim")
    if claim is not None:
        out += [folder / "error.log" for folder in reversed(claim.held_folders())]
    return [*out, LOGS_DIR / "errors" / name, Path(tempfile.gettempdir()) / name]


def write_crash_log(error: BaseException, argv: Sequence[str]) -> str:
    """Write the traceback of ``error`` and the command line; return where it went."""
    text = (f"twin {' '.join(argv)}\n\n"
            + "".join(traceback.format_exception(type(error), error, error.__traceback__)))
    for path in _candidates():
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with open(path, "a", encoding="utf-8", errors="backslashreplace") as handle:
                handle.write(text)
            return str(path)
        except OSError:
            continue
    return "nowhere (no folder could be written)"
