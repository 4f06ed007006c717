"""What is wrong with a run folder, from its files alone: the checks ``twin inspect`` and
``twin plot`` make before trusting it.

- not a run: none of scenario.toml, summary.json, trace.csv;
- missing: scenario.toml, summary.json or trace.csv, or one recording without the other;
- summary.json: not JSON, not a JSON object, or without ``status``;
- trace.csv: header other than ``trace.COLUMN_NAMES``, a row with the wrong number of fields or
  a field that is not a number, a last row cut off (no newline), or fewer rows than the
  summary's ``ticks`` (the file was cut);
- run.rrd: the message framing (``RRF2`` header, then messages of a 16-byte header ``kind``,
  ``length`` and a payload, ending with an end-of-stream message and a footer) is walked: where
  it breaks with bytes left the file is *corrupt*; where the file ends inside it, *truncated*;
  A whole framing that rerun cannot decode (a damaged payload) is corrupt too;
- run.mcap: read with every chunk CRC checked: the data ending (``EndOfFile``) or no footer is
  *truncated*, any other error (CRC, zstd, a bad record) *corrupt*.

Each problem is one line naming the file and what is wrong.
"""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

from twin.trace.columns import COLUMN_NAMES

RUN_MARKERS = ("scenario.toml", "summary.json", "trace.csv")
RRD_MAGIC = b"RRF2"
RRD_STREAM_HEADER_BYTES = 12
"""FourCC ``RRF2``, the 4-byte encoder version and 4 bytes of options."""
RRD_MAX_KIND = 16
"""Message kinds are small integers (0 = end of stream); a larger one is a broken header."""
MCAP_MAGIC = b"\x89MCAP0\r\n"


def is_run_folder(run_dir: Path) -> bool:
    return any((run_dir / name).exists() for name in RUN_MARKERS)


def find_damage(run_dir: Path) -> list[str]:
    """Every problem found in ``run_dir`` (empty: nothing is wrong)."""
    if not is_run_folder(run_dir):
        return [f"{run_dir}: not a run folder (none of {', '.join(RUN_MARKERS)})"]
    problems = [f"{run_dir / name}: missing" for name in RUN_MARKERS
                if not (run_dir / name).exists()]
    ticks, problem = summary_ticks(run_dir / "summary.json")
    problems += [problem] if problem else []
    if (run_dir / "trace.csv").exists():
        problems += trace_damage(run_dir / "trace.csv", ticks)
    rrd, mcap = run_dir / "run.rrd", run_dir / "run.mcap"
    if rrd.exists() != mcap.exists():
        problems.append(f"{mcap if rrd.exists() else rrd}: missing (its twin recording exists)")
    if rrd.exists():
        problems += rrd_damage(rrd) or rrd_payload_damage(rrd)
    if mcap.exists():
        problems += mcap_damage(mcap)
    return problems


def summary_ticks(path: Path) -> tuple[int | None, str | None]:
    """(ticks the summary reports, a problem with summary.json or None)."""
    if not path.exists():
        return None, None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as error:
        return None, f"{path}: not readable JSON ({type(error).__name__}: {error})"
    if not isinstance(data, dict):
        return None, f"{path}: holds a JSON {type(data).__name__}, not a summary object"
    if "status" not in data:
        return None, f"{path}: no 'status' field: not a run summary"
    ticks = data.get("ticks")
    return (ticks if isinstance(ticks, int) and not isinstance(ticks, bool) else None), None


def trace_damage(path: Path, ticks: int | None = None) -> list[str]:
    """Header, field counts, numbers, a cut last row, and the row count against ``ticks``."""
    try:
        data = path.read_bytes()
    except OSError as error:
        return [f"{path}: cannot read: {error.strerror or error}"]
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as error:
        return [f"{path}: not UTF-8 text at byte {error.start}"]
    lines = text.split("\n")
    if not lines[0]:
        return [f"{path}: empty (no header)"]
    if lines[0].split(",") != list(COLUMN_NAMES):
        return [f"{path}: the header is not the trace's {len(COLUMN_NAMES)} columns"]
    problems = []
    if text.endswith("\n"):
        lines = lines[1:-1]
    else:
        problems.append(f"{path}: the last row is cut off (no newline after line {len(lines)})")
        lines = lines[1:-1]
    width = len(COLUMN_NAMES)
    for number, line in enumerate(lines, start=2):
        fields = line.split(",")
        if len(fields) != width:
            problems.append(f"{path}: line {number} has {len(fields)} fields, not {width}")
            break
        if not all(_number(f) for f in fields):
            problems.append(f"{path}: line {number} holds a field that is not a number")
            break
    if ticks is not None and len(lines) < ticks:
        problems.append(f"{path}: {len(lines)} rows, but summary.json reports {ticks} ticks "
                        "(the file was cut)")
    return problems


def _number(text: str) -> bool:
    try:
        value = float(text)
    except ValueError:
        return False
    return math.isfinite(value) or text.strip().lower() in ("nan", "inf", "-inf")


def rrd_damage(path: Path) -> list[str]:
    """Walk the .rrd framing: corrupt where it breaks with bytes left, truncated where it ends."""
    data = path.read_bytes()
    if not data.startswith(RRD_MAGIC):
        return [f"{path}: corrupt: not an RRD file (no RRF2 header)"]
    pos, size = RRD_STREAM_HEADER_BYTES, len(data)
    while True:
        if pos == size:
            return [f"{path}: truncated at {size} bytes (no end of stream: the writer never "
                    "closed it)"]
        if pos + 16 > size:
            return [f"{path}: truncated inside a message header at byte {pos}"]
        kind, length = struct.unpack_from("<QQ", data, pos)
        if kind > RRD_MAX_KIND:
            return [f"{path}: corrupt: a broken message header at byte {pos} of {size}"]
        if pos + 16 + length > size:
            return [f"{path}: truncated inside a message at byte {pos} of {size}"]
        pos += 16 + length
        if kind == 0:  # end of stream; a footer may follow
            return []


def mcap_damage(path: Path) -> list[str]:
    """Read the .mcap record by record with every CRC checked: corrupt on a bad record or CRC,
    truncated where the data ends or the footer is missing."""
    from mcap.records import Chunk, Footer
    from mcap.stream_reader import StreamReader, breakup_chunk

    with path.open("rb") as file:
        if file.read(8) != MCAP_MAGIC:
            return [f"{path}: corrupt: not an MCAP file (no magic)"]
        file.seek(0)
        footer = False
        try:
            for record in StreamReader(file, emit_chunks=True, validate_crcs=True).records:
                if isinstance(record, Chunk):
                    breakup_chunk(record, validate_crc=True)
                footer = footer or isinstance(record, Footer)
        except Exception as error:  # EndOfFile, CRCValidationError, zstd, struct, McapError
            if type(error).__name__ == "EndOfFile":
                return [f"{path}: truncated: the data ends mid-record (the writer never "
                        "closed it)"]
            return [f"{path}: corrupt: {type(error).__name__}: {error}"]
    return [] if footer else [f"{path}: truncated (no footer: the writer never closed it)"]


def rrd_payload_damage(path: Path) -> list[str]:
    """A .rrd whose framing is whole but which rerun cannot decode is corrupt."""
    from twin.recording.readback import read_rrd

    try:
        read_rrd(path)
    except Exception as error:  # rerun's decoder: a damaged message payload
        return [f"{path}: corrupt: rerun cannot decode it ({type(error).__name__}: {error})"]
    return []
