"""What a sweep folder was started with, so ``--resume`` can refuse a different sweep.

``sweep-identity.json`` holds the whole resolved sweep: the base scenario's content (its parsed
TOML, so comments and spacing do not matter, nor where the file lives), ``[set]``, ``[grid]``,
``[random]``, the seed and the samples per grid point. ``--resume`` compares every field with
the sweep as it is now and names the first difference (``SweepError``, exit 2).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from twin.errors import SweepError
from twin.scenario import read_toml
from twin.sweeps.model import SweepSpec, toml_value

IDENTITY_NAME = "sweep-identity.json"
SWEEP_OUTPUTS = (
    "results.csv", "results.csv.tmp", "sweep.json", "sweep.json.tmp", "report.md", "sweep.toml",
    "runs", "plane.png", "closest_approach.png", "aux_entries.png", "by_grid.png", IDENTITY_NAME,
)
"""Every entry a sweep writes into its folder: what ``twin sweep --overwrite`` removes."""


def _flat(table: Mapping[str, Any], prefix: str = "") -> dict[str, str]:
    out: dict[str, str] = {}
    for key, value in table.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_flat(value, f"{dotted}."))
        else:
            out[dotted] = toml_value(value)
    return out


def sweep_identity(spec: SweepSpec) -> dict[str, Any]:
    """The resolved sweep as plain JSON (every value as its TOML text)."""
    return {
        "base": _flat(read_toml(spec.base)),
        "set": {k: toml_value(v) for k, v in spec.fixed},
        "grid": {k: [toml_value(v) for v in values] for k, values in spec.grid},
        "random": {k: [toml_value(low), toml_value(high)] for k, low, high in spec.random},
        "seed": spec.seed,
        "runs": spec.samples,
    }


def write_identity(out_dir: Path, spec: SweepSpec) -> Path:
    path = out_dir / IDENTITY_NAME
    path.write_text(json.dumps(sweep_identity(spec), indent=2) + "\n", encoding="utf-8")
    return path


def _difference(old: Any, new: Any, where: str) -> tuple[str, Any, Any] | None:
    if isinstance(old, Mapping) and isinstance(new, Mapping):
        for key in [*old, *(k for k in new if k not in old)]:
            found = _difference(old.get(key), new.get(key), f"{where}.{key}" if where else key)
            if found is not None:
                return found
        return None
    return None if old == new else (where, old, new)


def check_identity(out_dir: Path, spec: SweepSpec) -> str | None:
    """Refuse ``--resume`` of a sweep that differs from the one ``out_dir`` was started with.

    Returns a note when the folder predates identity files (only the table's own check, of run
    seeds and swept values, then applies). Writes nothing: the caller writes the identity once
    the table, too, is known to be this sweep's.
    """
    path = out_dir / IDENTITY_NAME
    if not path.exists():
        if (out_dir / "results.csv").exists():
            return (f"{out_dir} has no {IDENTITY_NAME} (an older sweep): only run seeds and "
                    "swept values are checked against it")
        return None
    try:
        old = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as error:
        raise SweepError("--resume", str(path), f"cannot be read: {error}") from None
    found = _difference(old, sweep_identity(spec), "")
    if found is None:
        return None
    where, was, now = found
    label = f"base scenario {where[len('base.'):]}" if where.startswith("base.") else where
    def shown(value: Any) -> str:
        return "absent" if value is None else str(value)

    raise SweepError("--resume", label, f"was {shown(was)} when {out_dir} was started, is "
                     f"{shown(now)} now: resume only the same sweep (or use another --out)")
