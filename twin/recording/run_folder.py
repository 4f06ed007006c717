"""Run folders: the sinks ``twin run`` writes, the folder's scenario copy and summary, and one
run into a folder (``execute``), for the CLI, sweeps that record their runs, and the dry-run.

A run folder is claimed before anything is written (``folder_claim``): a non-empty folder is
refused unless ``overwrite``, which replaces only a folder the same command wrote (its marker,
``.twin-outputs.json``, lists the files it wrote: those go, nothing else), and a lock file
keeps two runs out of one folder. Files are written whole: scenario.toml and summary.json go to
a temporary file first, then ``os.replace``; a disk error ends the run with ``status: "error"``
and a message naming the file.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import tomli_w

from twin.errors import RecordingError, RunFolderError
from twin.paths import LOGS_DIR
from twin.recording.csv_sink import CsvSink
from twin.recording.fleet_csv import robot_trace_name
from twin.recording.fleet_sinks import fleet_sink
from twin.recording.folder_claim import claim_folder, release_folder
from twin.recording.recorder_process import RecorderProcess, SinkSpec
from twin.scenario import Scenario, scenario_to_dict
from twin.trace.columns import TraceSink


def default_run_dir(name: str, root: Path = LOGS_DIR) -> Path:
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    candidate = root / f"{name}-{stamp}"
    suffix = 1
    while candidate.exists():
        suffix += 1
        candidate = root / f"{name}-{stamp}-{suffix}"
    return candidate


RECORDERS = ("process", "inline")
FIGURES = ("trajectory.png", "range_bearing_control.png", "diagnostics.png")
FLEET_FIGURES = ("fleet_trajectory.png", "fleet_range_distance.png")
"""``twin plot`` of a fleet folder (``plots_fleet``)."""
RUN_OUTPUTS = (
    "scenario.toml", "summary.json", "trace.csv", "run.rrd", "run.mcap", *FIGURES,
    "dryrun.json", "offline", "twin", "error.log", "scenario.toml.tmp", "summary.json.tmp",
    "robots", "fleet.csv", *FLEET_FIGURES,
)
"""Every entry a run (``twin run``, ``twin lab``, ``twin dryrun``) may write into its folder; what
``--overwrite`` removes is the part of it the folder's marker says the command wrote."""


RECORDINGS = ("trace.csv", "run.rrd", "run.mcap", "fleet.csv")
"""The files whose size and sha256 the folder's marker records when the command ends (a
fleet's ``robots/<name>/trace.csv`` too: ``recordings``)."""


def recordings(scenario: Scenario) -> tuple[str, ...]:
    """``RECORDINGS`` and, for a fleet, each robot's ``robots/<name>/trace.csv``."""
    fleet = getattr(scenario, "fleet", None)
    names = tuple(fleet.names) if fleet is not None else ()
    return RECORDINGS + tuple(robot_trace_name(n) for n in names)


def recording_sinks(out_dir: Path, *, background: bool = False) -> list[TraceSink]:
    """run.rrd and run.mcap sinks.

    background: write on worker threads. Right for a real-time loop that sleeps between ticks;
        wrong for an offline run, where a writer thread holding the GIL makes the loop wait for
        it after every ``mj_step`` (measured: 1.34 s against 1.15 s for the 150 s paper run).
    """
    from twin.recording.mcap_sink import McapSink
    from twin.recording.rerun_sink import RerunSink

    return [
        RerunSink(out_dir / "run.rrd", background=background),
        McapSink(out_dir / "run.mcap", background=background),
    ]


def run_sinks(out_dir: Path, record: bool, recorder: str = "process") -> list[TraceSink]:
    """The sinks of ``twin run``: trace.csv, and run.rrd and run.mcap when ``record``.

    recorder: ``"process"`` puts them all behind one ``RecorderProcess`` (a child process
        writes the files, the loop pays one pickle per block); ``"inline"`` writes them in the
        loop's thread, as the lab does with threads (``recording_sinks``).
    """
    if recorder == "process":
        specs = [SinkSpec("csv", out_dir / "trace.csv")]
        if record:
            specs += [SinkSpec("rerun", out_dir / "run.rrd"),
                      SinkSpec("mcap", out_dir / "run.mcap")]
        return [RecorderProcess(specs)]
    if recorder != "inline":
        raise ValueError(f"recorder = {recorder!r}: must be one of {', '.join(RECORDERS)}")
    sinks: list[TraceSink] = [CsvSink(out_dir / "trace.csv")]
    if record:
        sinks.extend(recording_sinks(out_dir))
    return [NamedSink(sink, name) for sink, name in
            zip(sinks, ("trace.csv", "run.rrd", "run.mcap"), strict=False)]


def fleet_sinks(out_dir: Path, record: bool, names: Sequence[str],
                recorder: str = "process") -> list[TraceSink]:
    """The sinks of a fleet's run (docs/fleet.md): ``robots/<name>/trace.csv`` per robot and
    ``fleet.csv``, and with ``record`` one run.rrd and one run.mcap for the whole fleet.

    names: the robots, in the fleet's order (the blocks' ``TraceBlock.robot``; ``open`` takes
        them from ``RunInfo.robots``, which must name the same robots).
    recorder: as ``run_sinks``: ``"process"`` behind one ``RecorderProcess``, ``"inline"`` in
        the loop's thread.
    """
    if len(tuple(names)) < 2:
        raise ValueError(f"names = {tuple(names)!r}: a fleet has at least 2 robots")
    kinds = [("fleet_csv", out_dir, "robots/*/trace.csv and fleet.csv")]
    if record:
        kinds += [("fleet_rerun", out_dir / "run.rrd", "run.rrd"),
                  ("fleet_mcap", out_dir / "run.mcap", "run.mcap")]
    if recorder == "process":
        return [RecorderProcess([SinkSpec(kind, path) for kind, path, _ in kinds])]
    if recorder != "inline":
        raise ValueError(f"recorder = {recorder!r}: must be one of {', '.join(RECORDERS)}")
    return [NamedSink(fleet_sink(kind, path), label) for kind, path, label in kinds]


class NamedSink:
    """A sink whose disk errors name its file: ``OSError`` -> ``RecordingError("cannot write
    trace.csv: No space left on device")``."""

    def __init__(self, sink: TraceSink, name: str) -> None:
        self.sink = sink
        self.name = name

    def _call(self, method: str, arg: Any) -> None:
        try:
            getattr(self.sink, method)(arg)
        except OSError as error:
            raise RecordingError(f"cannot write {self.name}: {error.strerror or error}") from None

    def open(self, info: Any) -> None:
        self._call("open", info)

    def write(self, block: Any) -> None:
        self._call("write", block)

    def close(self, summary: Any) -> None:
        self._call("close", summary)


def prepare_run_dir(scenario: Scenario, out: Path | None, *, overwrite: bool = False,
                    command: str = "twin run", inputs: Sequence[Path | str] = ()) -> Path:
    """Claim the run folder and write the resolved scenario into it before anything runs.

    command: the command the folder's marker names (``--overwrite`` replaces only a folder the
        same command wrote).
    inputs: files the command reads besides the scenario file (which is always one): never
        removed; one where the run writes (``--out d`` for ``d/scenario.toml``) is refused.

    ``RunFolderError`` (exit 2) when the folder is not empty (without ``overwrite``), was not
    written by ``command`` (with it), is being written by another run, or cannot be created or
    written.
    """
    out_dir = out if out is not None else default_run_dir(scenario.name)
    sources = [scenario.source] if scenario.source else []
    claim_folder(out_dir, RUN_OUTPUTS, overwrite=overwrite, command=command,
                 inputs=[*sources, *inputs], checksums=recordings(scenario))
    try:
        write_whole(out_dir / "scenario.toml", tomli_w.dumps(scenario_to_dict(scenario)))
    except OSError as error:
        release_folder(out_dir)
        raise RunFolderError("--out", str(out_dir),
                             f"cannot write scenario.toml: {error.strerror or error}") from None
    return out_dir


def write_whole(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` whole or not at all (temporary file, fsync, ``os.replace``);
    an ``OSError`` leaves any previous file as it was and no temporary file behind."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    return path


def write_summary(out_dir: Path, summary: dict[str, Any]) -> Path:
    """summary.json, whole; on a disk error a short error summary is tried (it may fit), then
    ``RecordingError`` naming the file."""
    path = out_dir / "summary.json"
    text = json.dumps(summary, indent=2, allow_nan=False, default=_json_default) + "\n"
    try:
        return write_whole(path, text)
    except OSError as error:
        why = f"cannot write {path}: {error.strerror or error}"
        short = {"status": "error", "error": why, "scenario": summary.get("scenario"),
                 "seed": summary.get("seed")}
        with contextlib.suppress(OSError):
            write_whole(path, json.dumps(short) + "\n")
        first = summary.get("error")  # what failed before, e.g. the recordings on a full disk
        raise RecordingError(f"{first}; {why}" if first else why) from None


def disk_verdict(summary: dict[str, Any]) -> dict[str, Any]:
    """A run whose files could not all be written ends in ``status: "error"``, its error naming
    the file (from ``sink_errors``); the figures of the run stay as computed."""
    errors = summary.get("sink_errors") or []
    if errors and summary.get("status") == "ok":
        summary["status"] = "error"
        summary["error"] = "recording failed: " + "; ".join(errors)
    return summary


def _json_default(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    raise TypeError(f"not JSON serialisable: {value!r}")


def release_run_dir(out_dir: Path) -> None:
    """Give up the claim on a run folder (a sweep's recorded runs; a CLI run just exits)."""
    release_folder(out_dir)
