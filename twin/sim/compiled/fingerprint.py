"""The drift guard's fingerprint: what the compiled loop mirrors, hashed without comments.

The C loop (``_loop.c``) re-implements Python code float for float. If that Python code changes
and the extension is not rebuilt (or ``_loop.c`` is edited and not rebuilt), the compiled loop
would silently run the old law. So the build embeds a fingerprint of every mirrored Python
function, class and constant (``MIRRORED``) and of ``_loop.c`` itself, and at run time the same
fingerprint is computed from the sources on disk; any difference names the changed items and the
Python loop runs instead (``twin.sim.engine``).

An item's hash is SHA-256 over ``ast.dump`` of its definition with every docstring removed, so
comments, docstrings and formatting do not count; any change to code, a default or a constant
does. ``_loop.c`` is hashed with its comments and blank space removed.

This module uses only the standard library: ``setup.py`` loads it by path at build time, in an
isolated build environment without numpy or MuJoCo.
"""

from __future__ import annotations

import ast
import hashlib
import re
from collections.abc import Iterable, Mapping
from pathlib import Path

C_SOURCE = "sim/compiled/_loop.c"
"""The extension's own source, relative to the package root."""

MIRRORED: tuple[tuple[str, str], ...] = (
    ("control/circles.py", "Circles"),
    ("control/phi.py", "Geometry"),
    ("control/phi.py", "geometry"),
    ("control/phi.py", "gain_k"),
    ("control/phi.py", "phi_from_parts"),
    ("control/phi.py", "phi_scalar"),
    ("control/phi.py", "eta_from_parts"),
    ("control/blf.py", "DEFAULT_BARRIER_FLOOR"),
    ("control/blf.py", "BLFParams"),
    ("control/blf.py", "blf_core_scalar"),
    ("control/blf.py", "blf_range_only_scalar"),
    ("law/builtin.py", "BLFLaw"),
    ("law/bound.py", "BoundLaw"),
    ("controller/estimator.py", "euler_rate"),
    ("controller/estimator.py", "RangeRateEstimator"),
    ("controller/range_pipeline.py", "make_estimator"),
    ("controller/controller.py", "CircumnavigationController"),
    ("robot/drive.py", "to_speed_units"),
    ("robot/drive.py", "wheel_command"),
    ("robot/drive.py", "unicycle_to_wheels"),
    ("robot/drive.py", "due_ns"),
    ("robot/drive.py", "CommandLink"),
    ("robot/hardware.py", "WHEEL_BASE_M"),
    ("robot/hardware.py", "SPEED_UNIT_MPS"),
    ("robot/hardware.py", "MAX_SPEED_UNITS"),
    ("robot/mocap.py", "MocapConfig"),
    ("robot/mocap.py", "MocapSensor"),
    ("robot/physics.py", "mj_step_address"),
    ("robot/physics.py", "KheperaPhysics.set_wheel_speeds"),
    ("robot/physics.py", "KheperaPhysics.step"),
    ("robot/physics.py", "KheperaPhysics.raw_handles"),
    ("robot/physics.py", "KheperaPhysics.pose"),
    ("robot/physics.py", "KheperaPhysics.wheel_speeds"),
    ("scenario/config.py", "ControllerConfig"),
    ("sim/closed_loop.py", "run_closed_loop"),
    ("sim/schedule.py", "loop_schedule"),
    ("sim/compiled/glue.py", "*"),
)
"""(file relative to the package root, name): what ``_loop.c`` mirrors. ``"*"`` is the whole
module: the glue that hands the C code its configuration; ``"Class.method"`` one method (the
physics calls the C code makes itself, without the rest of the class)."""

MISSING = "missing"


def _strip_docstrings(node: ast.AST) -> ast.AST:
    for child in ast.walk(node):
        body = getattr(child, "body", None)
        if (isinstance(child, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
                and body and isinstance(body[0], ast.Expr)
                and isinstance(body[0].value, ast.Constant)
                and isinstance(body[0].value.value, str)):
            child.body = body[1:] or [ast.Pass()]
    return node


def _defined_name(node: ast.stmt) -> str | None:
    if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
        return node.name
    if isinstance(node, ast.Assign) and len(node.targets) == 1:
        target = node.targets[0]
        return target.id if isinstance(target, ast.Name) else None
    if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
        return node.target.id
    return None


def _digest(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def python_item_hash(source: str, name: str) -> str:
    """Hash of the module-level definition ``name`` in ``source`` (``"*"``: the whole module;
    ``"Class.method"``: one method of a module-level class), docstrings excluded; ``MISSING``
    when the name is not defined there."""
    tree = _strip_docstrings(ast.parse(source))
    if name == "*":
        return _digest(ast.dump(tree, include_attributes=False))
    body: list[ast.stmt] = tree.body
    *owners, name = name.split(".")
    for owner in owners:
        classes = [n for n in body if isinstance(n, ast.ClassDef) and n.name == owner]
        if not classes:
            return MISSING
        body = classes[0].body
    nodes = [node for node in body if _defined_name(node) == name]
    if not nodes:
        return MISSING
    return _digest("\n".join(ast.dump(node, include_attributes=False) for node in nodes))


_C_COMMENT = re.compile(r"/\*.*?\*/|//[^\n]*", re.S)


def c_source_hash(text: str) -> str:
    """Hash of C source with its comments and whitespace removed (string literals kept)."""
    return _digest("".join(_C_COMMENT.sub(" ", text).split()))


RAW = "#raw"
"""Suffix of the per-file hash of the raw bytes: a shortcut, not part of the comparison."""


def compute(package_root: Path, built: Mapping[str, str] | None = None) -> dict[str, str]:
    """``{"file:name": hash}`` for every mirrored item and the C source, read from disk, plus
    ``{"file#raw": hash}`` of each file's bytes.

    built: a fingerprint to take item hashes from for files whose bytes are unchanged, so the
        common case (nothing edited since the build) parses nothing.
    """
    out: dict[str, str] = {}
    trees: dict[str, str | None] = {}
    for relative, name in MIRRORED:
        if relative not in trees:
            path = package_root / relative
            data = path.read_bytes() if path.exists() else None
            out[relative + RAW] = MISSING if data is None else hashlib.sha256(data).hexdigest()
            trees[relative] = None if data is None else data.decode("utf-8")
        key, source = f"{relative}:{name}", trees[relative]
        unchanged = built is not None and built.get(relative + RAW) == out[relative + RAW]
        if source is None:
            out[key] = MISSING
        elif unchanged and key in built:
            out[key] = built[key]
        else:
            out[key] = python_item_hash(source, name)
    c_path = package_root / C_SOURCE
    out[C_SOURCE] = (c_source_hash(c_path.read_text(encoding="utf-8"))
                     if c_path.exists() else MISSING)
    return out


def encode(items: Mapping[str, str]) -> str:
    """``key=hash;key=hash`` (sorted): the form embedded in the extension."""
    return ";".join(f"{key}={value}" for key, value in sorted(items.items()))


def decode(text: str) -> dict[str, str]:
    """The inverse of ``encode``."""
    pairs = (part.partition("=") for part in text.split(";") if part)
    return {key: value for key, _, value in pairs}


def _items(fingerprint: Mapping[str, str]) -> dict[str, str]:
    return {key: value for key, value in fingerprint.items() if not key.endswith(RAW)}


def combined(items: Mapping[str, str]) -> str:
    """One short digest of the fingerprint's items (what ``summary.json`` records)."""
    return _digest(encode(_items(items)))


def changed(built: Mapping[str, str], current: Mapping[str, str]) -> list[str]:
    """The items whose hash differs between the build and the sources (sorted); a file whose
    bytes changed only in comments or docstrings has no changed item."""
    built, current = _items(built), _items(current)
    keys: Iterable[str] = set(built) | set(current)
    return sorted(key for key in keys if built.get(key) != current.get(key))
