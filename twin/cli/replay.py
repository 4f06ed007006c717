"""``twin replay LAB_RUN``: the twin's H-second prediction errors against a lab run."""

from __future__ import annotations

import argparse
from pathlib import Path

from twin.cli import EXIT_OK
from twin.cli.common import add_override_arguments
from twin.errors import ScenarioError
from twin.fit.lab_run import (
    FRAMES_CSV,
    SCENARIO_TOML,
    TICKS_CSV,
    WHEELS_CSV,
    lab_scenario,
    load_lab_run,
)
from twin.fit.replay import REPLAY_JSON, REPLAY_PNG, format_replay, replay, write_replay
from twin.fit.replay_sim import SAMPLE_MARGIN_S

MAX_HORIZON_S = 60.0


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "replay", help="replay a lab run's commands in the twin; H-second prediction errors",
        description="Feed the recorded wheel commands of a `twin lab` run (at their send "
        "times) into the twin, restarted from the measured pose and wheel speeds every H "
        "seconds, and compare with the lab's MoCap frames and E readings. Writes replay.json "
        "and replay.png. The scenario is the run's scenario.toml, with --overrides / --set.",
    )
    parser.add_argument("lab_run", type=Path, metavar="LAB_RUN", help="a twin lab run folder")
    add_override_arguments(parser)
    parser.add_argument("--horizons", default="1,2,5", metavar="H,H,...",
                        help="restart intervals [s] (default 1,2,5; a horizon the run holds "
                        "no segment for is skipped and the report says so)")
    parser.add_argument("--out", type=Path, help="output folder (default: LAB_RUN/replay)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace the replay.json and replay.png of an earlier replay")
    parser.add_argument("--quiet", action="store_true", help="print nothing on success")
    parser.set_defaults(func=run)


MIN_HORIZON_S = 0.2
"""Shortest restart interval [s]: a segment compares samples from ``SAMPLE_MARGIN_S`` (0.05 s)
after its restart on, so a shorter one holds almost nothing (0.05 s holds nothing at all)."""


def parse_horizons(text: str) -> tuple[float, ...]:
    """``"1,2,5"`` -> (1.0, 2.0, 5.0); each in [MIN_HORIZON_S, 60] s, none twice."""
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise ScenarioError("--horizons", text, "must be numbers separated by commas") from None
    if not values or any(not MIN_HORIZON_S <= v <= MAX_HORIZON_S for v in values):
        raise ScenarioError("--horizons", text, f"each must be in [{MIN_HORIZON_S:g}, "
                            f"{MAX_HORIZON_S:g}] s (a segment compares samples from "
                            f"{SAMPLE_MARGIN_S:g} s after its restart on)")
    if len(set(values)) != len(values):
        raise ScenarioError("--horizons", text, "lists a horizon twice")
    return values


LAB_FILES = (SCENARIO_TOML, TICKS_CSV, WHEELS_CSV, FRAMES_CSV)


def check_outputs(out: Path, overwrite: bool, inputs: list[Path]) -> None:
    """replay.json and replay.png in ``out``, checked before any work: never an input (even
    with --overwrite), never an earlier replay unless --overwrite."""
    if out.exists() and not out.is_dir():
        raise ScenarioError("--out", str(out), "is a file: give a folder")
    for name in (REPLAY_JSON, REPLAY_PNG):
        path = out / name
        if any(path.resolve() == p.resolve() for p in inputs):
            raise ScenarioError("--out", str(out), f"would write {path}, an input of this "
                                "command: choose another --out")
        if path.exists() and not overwrite:
            raise ScenarioError("--out", str(out), f"holds an earlier replay ({name}); give "
                                "--overwrite or another --out")


def run(args: argparse.Namespace) -> int:
    horizons = parse_horizons(args.horizons)
    lab_run = load_lab_run(args.lab_run)
    scenario = lab_scenario(lab_run, args.overrides)
    out = args.out or args.lab_run / "replay"
    check_outputs(out, args.overwrite, [args.lab_run / name for name in LAB_FILES])
    report, preds = replay(lab_run, scenario, horizons)
    write_replay(out, report, preds)
    if not args.quiet:
        print(format_replay(report))
        print(f"  -> {out / REPLAY_JSON}")
    return EXIT_OK
