"""What is wrong with a run folder, from its files alone: the checks ``twin inspect`` and
``twin plot`` make before trusting it.

- not a run: none of scenario.toml, summary.json, trace.csv;
- missing: scenario.toml, summary.json or trace.csv, or one recording without the other;
- summary.json: not JSON, not a JSON object, or without ``status``;
- trace.csv: header other than ``trace.COLUMN_NAMES`` (then a law's ``law_<name>`` columns), a
  row with the wrong number of fields or a field that is not a number, a last row cut off (no
  newline), a time ``t_ns`` that does not strictly increase (rows shuffled or duplicated), or
  fewer rows than the summary's ``ticks`` (the file was cut);
- summary.json against trace.csv: the tick count equal to the rows, and the closest approach
  ``min_range_m`` not above the smallest ``range_m`` of the trace (it is the minimum over the
  rows and the segments between them);
- run.rrd: the message framing (``RRF2`` header, then messages of a 16-byte header ``kind``,
  ``length`` and a payload, ending with an end-of-stream message and a footer) is walked: where
  it breaks with bytes left the file is *corrupt*; where the file ends inside it, *truncated*,
  unless the message's length is beyond any message the twin writes (``RRD_MAX_MESSAGE``): that
  is a damaged header, *corrupt*;
  A whole framing that rerun cannot decode (a damaged payload) is corrupt too;
- run.mcap: read with every chunk CRC checked: the data ending (``EndOfFile``) or no footer is
  *truncated*, any other error (CRC, zstd, a bad record) *corrupt*; then every message is
  decoded through its channel's schema (``mcap_protobuf``): a schema or a message that does not
  decode is *corrupt*.

- checksums: a recording whose size or sha256 differs from the one the folder's marker
  (``.twin-outputs.json``) recorded when its command ended is *corrupt*.

Each problem is one line naming the file and what is wrong.
"""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path
from typing import Any

from twin.trace.columns import COLUMN_NAMES

RUN_MARKERS = ("scenario.toml", "summary.json", "trace.csv")
RRD_MAGIC = b"RRF2"
RRD_STREAM_HEADER_BYTES = 12
"""FourCC ``RRF2``, the 4-byte encoder version and 4 bytes of options."""
RRD_MAX_KIND = 16
"""Message kinds are small integers (0 = end of stream); a larger one is a broken header."""
RRD_MAX_MESSAGE = 1 << 32
"""Longest .rrd message [bytes]: 4 GiB; a longer length field is a damaged header."""
MCAP_MAGIC = b"\x89MCAP0\r\n"


def is_run_folder(run_dir: Path) -> bool:
    from twin.recording.damage_fleet import is_fleet_folder

    return any((run_dir / name).exists() for name in RUN_MARKERS) or is_fleet_folder(run_dir)


def find_damage(run_dir: Path) -> list[str]:
    """Every problem found in ``run_dir`` (empty: nothing is wrong); a fleet's folder is
    checked by ``damage_fleet.fleet_damage``."""
    from twin.recording.damage_fleet import fleet_damage, is_fleet_folder

    if is_fleet_folder(run_dir):
        return fleet_damage(run_dir)
    if not is_run_folder(run_dir):
        return [f"{run_dir}: not a run folder (none of {', '.join(RUN_MARKERS)})"]
    problems = [f"{run_dir / name}: missing" for name in RUN_MARKERS
                if not (run_dir / name).exists()]
    ticks, problem = summary_ticks(run_dir / "summary.json")
    problems += [problem] if problem else []
    if (run_dir / "trace.csv").exists():
        problems += trace_damage(run_dir / "trace.csv", ticks,  # a user law's law_* columns
                                 summary_min_range(run_dir / "summary.json"), law_columns=True)
    problems += recording_damage(run_dir)
    return problems + checksum_damage(run_dir, problems)


def recording_damage(run_dir: Path) -> list[str]:
    """run.rrd and run.mcap: one without the other, their framing, payloads and decoding."""
    problems: list[str] = []
    rrd, mcap = run_dir / "run.rrd", run_dir / "run.mcap"
    if rrd.exists() != mcap.exists():
        problems.append(f"{mcap if rrd.exists() else rrd}: missing (its twin recording exists)")
    if rrd.exists():
        problems += rrd_damage(rrd) or rrd_payload_damage(rrd)
    if mcap.exists():
        problems += mcap_damage(mcap)
    return problems


def checksum_damage(run_dir: Path, found: list[str]) -> list[str]:
    """A recording whose size or sha256 differs from the one the folder's marker recorded when
    its command ended is *corrupt* (the bytes changed since: a flip the framing and the decoders
    cannot see); a file the other checks already named is left to them."""
    from twin.recording.folder_claim import MARKER_NAME, file_digest, read_marker

    marker = read_marker(run_dir) if (run_dir / MARKER_NAME).exists() else None
    sums = marker.get("checksums") if marker and marker.get("state") == "done" else None
    if not isinstance(sums, dict):
        return []
    problems = []
    for name, recorded in sorted(sums.items()):
        path = run_dir / name
        if not path.is_file() or any(p.startswith(f"{path}:") for p in found):
            continue
        if file_digest(path) != recorded:
            problems.append(f"{path}: corrupt: its bytes differ from those `{marker['command']}` "
                            f"wrote (size and sha256 in {MARKER_NAME})")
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


def summary_min_range(path: Path) -> float | None:
    """The summary's ``min_range_m`` when it is a number (else None: nothing to compare)."""
    try:
        value = json.loads(path.read_text(encoding="utf-8")).get("min_range_m")
    except (OSError, ValueError, AttributeError):
        return None
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    return float(value) if ok and math.isfinite(value) else None


def trace_damage(path: Path, ticks: int | None = None,
                 min_range_m: float | None = None, *, law_columns: bool = False) -> list[str]:
    """Header, field counts, numbers, a cut last row, time increasing, and the row count
    against ``ticks`` and the smallest range against ``min_range_m`` (the summary's).
    law_columns: the header may go on with a law's columns ``law_<name>`` (a fleet's robot)."""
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
    header = lines[0].split(",")
    extra = header[len(COLUMN_NAMES):] if law_columns else []
    if header[:len(COLUMN_NAMES)] != list(COLUMN_NAMES) or len(header) != len(
            COLUMN_NAMES) + len(extra) or not all(n.startswith("law_") and n[4:] for n in extra):
        return [f"{path}: the header is not the trace's {len(COLUMN_NAMES)} columns"
                + (" and law_ columns" if law_columns else "")]
    problems = []
    if text.endswith("\n"):
        lines = lines[1:-1]
    else:
        problems.append(f"{path}: the last row is cut off (no newline after line {len(lines)})")
        lines = lines[1:-1]
    width = len(header)
    time_at, range_at = COLUMN_NAMES.index("t_ns"), COLUMN_NAMES.index("range_m")
    previous, closest, whole = None, math.inf, True
    for number, line in enumerate(lines, start=2):
        fields = line.split(",")
        if len(fields) != width:
            problems.append(f"{path}: line {number} has {len(fields)} fields, not {width}")
            whole = False
            break
        if not all(_number(f) for f in fields):
            problems.append(f"{path}: line {number} holds a field that is not a number")
            whole = False
            break
        t_ns = float(fields[time_at])
        if previous is not None and not t_ns > previous:
            problems.append(f"{path}: line {number}: t_ns = {fields[time_at]} does not exceed the "
                            "line before's: the time must strictly increase (rows shuffled or "
                            "duplicated)")
            whole = False
            break
        previous, closest = t_ns, min(closest, float(fields[range_at]))
    if ticks is not None and len(lines) < ticks:
        problems.append(f"{path}: {len(lines)} rows, but summary.json reports {ticks} ticks "
                        "(the file was cut)")
    elif ticks is not None and len(lines) > ticks:
        problems.append(f"{path}: {len(lines)} rows, but summary.json reports {ticks} ticks: "
                        "they disagree")
    if whole and min_range_m is not None and closest < min_range_m - MIN_RANGE_TOL_M:
        problems.append(f"{path}: its smallest range_m {closest!r} m is below summary.json's "
                        f"min_range_m = {min_range_m!r} m: they disagree")
    return problems


MIN_RANGE_TOL_M = 1e-9
"""Round-off allowed between the trace's range and the summary's closest approach [m]."""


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
        if length > RRD_MAX_MESSAGE:
            return [f"{path}: corrupt: a message header at byte {pos} of {size} gives a length "
                    f"of {length} bytes"]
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
    if not footer:
        return [f"{path}: truncated (no footer: the writer never closed it)"]
    return mcap_decode_damage(path)


def mcap_decode_damage(path: Path) -> list[str]:
    """Every message of a whole .mcap decoded through its channel's schema: *corrupt* at the
    first schema or message that does not decode."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    factory = DecoderFactory()
    decoders: dict[int, Any] = {}
    where = "a record"
    with path.open("rb") as file:
        try:
            for schema, channel, message in make_reader(file).iter_messages():
                decoder = decoders.get(channel.id)
                if decoder is None:
                    where = f"the schema {schema.name if schema else None!r} of {channel.topic}"
                    decoder = factory.decoder_for(channel.message_encoding, schema)
                    if decoder is None:
                        return [f"{path}: corrupt: no decoder for {where}"]
                    decoders[channel.id] = decoder
                where = f"a message on {channel.topic} at log time {message.log_time} ns"
                decoder(message.data)
        except Exception as error:  # protobuf DecodeError, a bad descriptor, a bad record
            text = " ".join(str(error).split())[:160]
            return [f"{path}: corrupt: {where} does not "
                    f"decode ({type(error).__name__}: {text})"]
    return []


def rrd_payload_damage(path: Path) -> list[str]:
    """A .rrd whose framing is whole but which rerun cannot decode is corrupt. rerun's reader is
    run in a child process: on some damaged payloads its Arrow decoder panics and aborts the
    process it runs in (measured: a flipped byte in an IPC schema, "Type <UNKNOWN 72> not
    supported", SIGABRT), which must not take ``twin inspect`` with it."""
    import os
    import signal
    import subprocess
    import sys

    from twin.paths import REPO_ROOT

    code = ("import sys\nfrom twin.recording.readback import read_rrd\ntry:\n"
            "    read_rrd(sys.argv[1])\nexcept Exception as error:\n"
            "    print(f'{type(error).__name__}: {error}'[:300]); sys.exit(1)\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        p for p in (str(REPO_ROOT), os.environ.get("PYTHONPATH", "")) if p),
        "RUST_BACKTRACE": "0"}
    try:
        done = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True,
                              text=True, env=env, timeout=RRD_DECODE_TIMEOUT_S, check=False)
    except subprocess.TimeoutExpired:
        return [f"{path}: corrupt: rerun's reader did not finish in {RRD_DECODE_TIMEOUT_S:g} s"]
    if done.returncode < 0:
        name = signal.Signals(-done.returncode).name
        return [f"{path}: corrupt: rerun's reader crashed on it ({name})"]
    if done.returncode != 0:
        why = " ".join((done.stdout.strip() or done.stderr.strip()).split())[:300]
        return [f"{path}: corrupt: rerun cannot decode it ({why})"]
    return []


RRD_DECODE_TIMEOUT_S = 120.0
"""Longest the child decoding a .rrd may take [s] (a 150 s paper run takes about 1 s)."""
