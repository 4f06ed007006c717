"""The drift guard's fingerprint: the closure of what the compiled loop mirrors, hashed. It is
one file because ``setup.py`` loads it by path at build time, in an isolated build environment
where the package itself cannot be imported (standard library only).

The C loop (``_loop.c``) re-implements Python code float for float. If that Python code, or
anything it uses, changes and the extension is not rebuilt (or ``_loop.c`` is edited and not
rebuilt), the compiled loop would silently run the old code. So the build embeds a fingerprint
and at run time the same fingerprint is computed from the sources on disk; any difference names
the changed items and the Python loop runs instead (``twin.sim.engine``).

What is hashed is a closure, not a list. Starting from ``ROOTS`` (what ``_loop.c`` re-implements,
and the glue that configures it), every name an item uses is followed, transitively, inside the
``twin`` package (``closure``):

- a global name (``Name`` anywhere in the item, annotations included: they name the types whose
  methods the item calls) that the module defines or imports from ``twin``: that definition;
- ``module.attr`` of an imported ``twin`` module: that definition;
- ``self.attr`` in a method: the class's member ``attr`` (a method, property or class-level
  field); an instance attribute is data, set by code of the class that is itself in the closure
  (a root method's class: read live by ``raw_handles``);
- a class reached by name: the whole class (every method, field and default), less the members
  ``SHARED`` lists;
- ``x.attr`` on any other object: ``attr`` must be a member (method, field, instance attribute)
  of a class in the closure, or on ``EXTERNAL_ATTRIBUTES`` (methods of numpy, MuJoCo and Python
  objects); otherwise it is *unresolved*, and ``tests/test_drift_guard.py`` fails.

Not seen: an attribute is matched by name against the closure's classes, not by the object's
type; ``getattr`` by a string is not followed. ``glue.covered`` checks the live objects' types
and the whole-run parity tests stand behind both.

Names outside ``twin`` (numpy, math, MuJoCo, builtins) are not followed: they are the same for
both loops. ``SHARED`` lists the names inside ``twin`` the closure stops at, each with the
reason it cannot change what the C loop computes differently from the Python loop.

An item's hash is SHA-256 over ``ast.dump`` of its definition with every docstring removed, so
comments, docstrings and formatting do not count; any change to code, a default or a constant
does. ``_loop.c`` is hashed with its comments and blank space removed. The fingerprint also
holds each closure file's raw hash: at run time, when no file of the closure changed, nothing is
parsed (the common case costs reading and hashing about thirty files).

This module uses only the standard library: ``setup.py`` loads it by path at build time, in an
isolated build environment without numpy or MuJoCo.
"""

from __future__ import annotations

import ast
import builtins
import hashlib
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

C_SOURCE = "sim/compiled/_loop.c"
"""The extension's own source, relative to the package root."""

PACKAGE = "twin"

ROOTS: tuple[str, ...] = (
    "sim/closed_loop.py:run_closed_loop",
    "controller/controller.py:CircumnavigationController",
    "controller/estimator.py:RangeRateEstimator",
    "control/blf.py:blf_range_only_scalar",
    "robot/drive.py:unicycle_to_wheels",
    "robot/mocap.py:MocapSensor.measure",
    "robot/physics.py:KheperaPhysics.pose",
    "robot/physics.py:KheperaPhysics.wheel_speeds",
    "robot/physics.py:KheperaPhysics.set_wheel_speeds",
    "robot/physics.py:KheperaPhysics.step",
    "robot/physics.py:KheperaPhysics.raw_handles",
    "trace/writer.py:TraceWriter.row",
    "sim/compiled/glue.py:*",
)
"""``file:name`` (relative to the package root) of what ``_loop.c`` re-implements, and the glue
that configures it (``"*"``: the whole module). ``"Class.method"`` is one method: the physics
calls the C code makes itself, without the rest of the accessor."""

SHARED: dict[str, str] = {
    "sim/compiled/fingerprint.py:*": "the drift guard itself: it chooses which loop runs, never "
    "what either computes",
    "sim/interrupts.py:DeferredInterrupt": "Ctrl-C: both engines check it in Python between "
    "blocks; it never changes a number",
    "trace/columns.py:TraceSink": "the recording sinks' protocol: what is recorded, never what "
    "is computed",
    "trace/writer.py:TraceWriter.flush": "run in Python by both engines (the C loop only fills "
    "the rows)",
    "trace/writer.py:TraceWriter.settle_filled": "run in Python by both engines",
    "trace/writer.py:TraceWriter.add_event": "run in Python by both engines",
    "trace/writer.py:TraceWriter._derive": "run in Python by both engines (derived columns and "
    "events, from the filled rows)",
    "trace/writer.py:TraceWriter._events": "run in Python by both engines",
    "trace/writer.py:TraceWriter._edge": "run in Python by both engines",
    "trace/writer.py:column_step": "run in Python by the compiled engine only to rebuild a "
    "row's ControlStep for the events, from the columns the C code filled",
    "sim/schedule.py:loop_schedule": "computed in Python by both engines: the C loop takes "
    "the arrays it returns",
    "sim/plant.py:Plant": "built in Python by both engines; the C code reads its physics and "
    "MoCap through raw_handles and the sensor's tables, live",
    "sim/range_events.py:with_range_captures": "radio ranging: covered() refuses the compiled "
    "loop for a plant with a radio (checked on the live object)",
    "controller/range_pipeline.py:RangeRatePipeline": "covered() refuses the compiled loop for "
    "any estimator but RangeRateEstimator (checked on the live object)",
    "robot/ranging.py:RangeFeed": "radio ranging: refused by covered() on the live objects",
    "robot/ranging.py:RadioRanging": "radio ranging: refused by covered() on the live objects",
    "robot/ranging.py:RangingConfig": "scenario data ([ranging]) both loops read through the "
    "same objects; a radio is refused by covered()",
    "law/builtin.py:CaoLaw": "covered() refuses the compiled loop for any law but BLFLaw "
    "(checked on the live object)",
    "law/reference.py:resolve_law": "which law class is built: covered() checks the built "
    "law's type on the live object",
    "law/record.py:Measurement": "the law interface's record, used only by laws the compiled "
    "loop does not run (covered() checks)",
    "control/blf.py:blf_turn_rate": "the true-bearing form: covered() refuses BLFLaw with "
    "use_bearing",
    "scenario/ablation.py:AblationConfig": "scenario data ([ablation]): supports() refuses the "
    "compiled loop for an ablated scenario, covered() for the wrapped estimator",
    "scenario/config.py:Scenario": "the validated scenario: data both loops read through the "
    "same objects (its values reach the C code through them, live)",
    "scenario/config.py:TargetConfig": "scenario data ([target]) both loops read through the "
    "same objects; supports() refuses the compiled loop for a target that is not still",
    "scenario/config.py:PhysicsConfig": "scenario data ([physics]) both loops read through the "
    "same objects (the C loop steps the same MjModel, whose timestep they set)",
    "errors.py:ScenarioError": "an error raised before a run: never a number of one",
    "errors.py:SimulationDivergedError": "raised in Python by both engines (diverged())",
    "errors.py:PhysicsInputError": "raised in Python, for input both engines check alike",
}
"""``file:name`` the closure stops at (not hashed, not followed; ``file:*``: every name of the
file), with the reason it cannot change what the C loop computes differently from the Python
loop. The members of a class listed here count as resolved (``x.attr`` on its instances)."""

_OUTSIDE = ("a method or attribute of numpy arrays, MuJoCo's bindings or Python's own types, "
            "outside twin")
_LOOP = "a member of the extension's Loop: _loop.c is hashed whole"
EXTERNAL_ATTRIBUTES: dict[str, str] = {
    **{name: _OUTSIDE for name in (
        "tolist", "item", "tobytes", "copy", "view", "flags", "writeable", "dtype", "size",
        "shape", "strides", "sum", "append", "pop", "popleft", "get", "items", "values", "keys",
        "opt", "timestep", "time", "warning", "number", "qpos", "qvel", "ctrl", "type", "name",
        "startswith", "removeprefix", "removesuffix", "join", "split", "partition",
        "encode", "hexdigest", "parents", "resolve", "_fields", "__name__", "code",
        "astype", "spawn", "uniform",
    )},
    **{name: _LOOP for name in (
        "run_block", "rows", "done", "last_t_ns", "fail_nstep", "fail_r", "fail_rdot",
        "fail_omega",
    )},
}  # fmt: skip
"""Attribute names on objects outside ``twin`` that the closure's code uses, with the reason
(checked: an attribute on an object the closure cannot name must be a member of a class in the
closure or on ``SHARED``, or be listed here)."""

MISSING = "missing"
RAW = "#raw"
"""Suffix of the per-file hash of the raw bytes: a shortcut, not part of the comparison."""
_BUILTINS = frozenset(dir(builtins))


def _statements(body: list[ast.stmt]) -> Iterable[ast.stmt]:
    """Every statement in ``body``, nested blocks and definitions included (no expressions:
    cheaper than ``ast.walk``)."""
    for node in body:
        yield node
        for name in ("body", "orelse", "finalbody"):
            inner = getattr(node, name, None)
            if isinstance(inner, list):
                yield from _statements(inner)
        for handler in getattr(node, "handlers", ()):
            yield from _statements(handler.body)


def _strip_docstrings(node: ast.Module) -> ast.Module:
    for child in [node, *_statements(node.body)]:
        body = getattr(child, "body", None)
        if (isinstance(child, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
                and body and isinstance(body[0], ast.Expr)
                and isinstance(body[0].value, ast.Constant)
                and isinstance(body[0].value.value, str)):
            child.body = body[1:] or [ast.Pass()]
    return node


def _defined_names(node: ast.stmt) -> list[str]:
    if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
        return [node.name]
    targets: list[ast.expr] = []
    if isinstance(node, ast.Assign):
        targets = node.targets
    elif isinstance(node, (ast.AnnAssign, ast.AugAssign)):
        targets = [node.target]
    names = []
    for target in targets:
        for sub in ast.walk(target):
            if isinstance(sub, ast.Name):
                names.append(sub.id)
    return names


def _dotted(node: ast.expr) -> list[str] | None:
    """``["a", "b", "c"]`` for the expression ``a.b.c``; None unless it is names and dots."""
    parts: list[str] = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if not isinstance(node, ast.Name):
        return None
    return [node.id, *reversed(parts)]


def _dotted_module(relative: str) -> str:
    """``twin.robot.drive`` of ``robot/drive.py`` (``twin.robot`` of ``robot/__init__.py``)."""
    dotted = f"{PACKAGE}.{relative.removesuffix('.py').replace('/', '.')}"
    return dotted.removesuffix(".__init__")


def _digest(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _dump(nodes: Iterable[ast.AST]) -> str:
    return _digest("\n".join(ast.dump(node, include_attributes=False) for node in nodes))


def python_item_hash(source: str, name: str) -> str:
    """Hash of the module-level definition ``name`` in ``source`` (``"*"``: the whole module;
    ``"Class.method"``: one member of a module-level class), docstrings excluded; ``MISSING``
    when the name is not defined there."""
    module = _Module.parse("<source>", source)
    nodes = module.nodes(name, ())
    return MISSING if nodes is None else _dump(nodes)


def c_source_hash(text: str) -> str:
    """Hash of C source with its comments and whitespace removed (string literals kept)."""
    return _digest("".join(_C_COMMENT.sub(" ", text).split()))


_C_COMMENT = re.compile(r"/\*.*?\*/|//[^\n]*", re.S)


@dataclass
class _Module:
    """One parsed module: its top-level definitions and what its imports bind."""

    relative: str
    tree: ast.Module
    defs: dict[str, list[ast.stmt]] = field(default_factory=dict)
    imports: dict[str, tuple[str, str | None]] = field(default_factory=dict)
    """local name -> (module dotted name, attribute or None for the module itself)."""
    _members: dict[str, set[str]] = field(default_factory=dict)

    @classmethod
    def parse(cls, relative: str, source: str) -> _Module:
        tree = _strip_docstrings(ast.parse(source))
        module = cls(relative, tree)
        package = relative.removesuffix(".py").replace("/", ".")
        package = f"{PACKAGE}.{package}".removesuffix(".__init__")
        base = package if relative.endswith("__init__.py") else package.rpartition(".")[0]
        for node in _statements(tree.body):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.asname:
                        module.imports[alias.asname] = (alias.name, None)
                    else:
                        top = alias.name.partition(".")[0]
                        module.imports[top] = (top, None)
            elif isinstance(node, ast.ImportFrom):
                origin = node.module or ""
                if node.level:
                    parts = base.split(".")
                    parts = parts[: len(parts) - node.level + 1]
                    origin = ".".join([*parts, origin] if origin else parts)
                for alias in node.names:
                    module.imports[alias.asname or alias.name] = (origin, alias.name)
        for node in tree.body:
            for name in _defined_names(node):
                module.defs.setdefault(name, []).append(node)
        return module

    def nodes(self, name: str, excluded: Iterable[str]) -> list[ast.AST] | None:
        """The definition of ``name`` (``"*"``, ``"X"`` or ``"Class.member"``) with the members
        ``excluded`` (``"Class.member"``) left out; None when it is not defined here."""
        if name == "*":
            return [self.tree]
        owner, _, member = name.partition(".")
        found = self.defs.get(owner)
        if not found:
            return None
        if member:
            classes = [n for n in found if isinstance(n, ast.ClassDef)]
            members = [n for c in classes for n in c.body if member in _defined_names(n)]
            return members or None
        drop = {e.partition(".")[2] for e in excluded if e.partition(".")[0] == owner}
        if not drop:
            return list(found)
        out: list[ast.AST] = []
        for node in found:
            if isinstance(node, ast.ClassDef):
                body = [n for n in node.body if not set(_defined_names(n)) & drop]
                node = ast.ClassDef(node.name, node.bases, node.keywords, body,
                                    node.decorator_list)
            out.append(node)
        return out

    def members(self, owner: str) -> set[str]:
        """Every member of the class ``owner``: class-level names and ``self.x`` targets."""
        if owner in self._members:
            return self._members[owner]
        names: set[str] = self._members.setdefault(owner, set())
        for node in self.defs.get(owner, []):
            if not isinstance(node, ast.ClassDef):
                continue
            for child in node.body:
                names.update(_defined_names(child))
            for sub in ast.walk(node):
                if (isinstance(sub, ast.Attribute) and isinstance(sub.ctx, ast.Store)
                        and isinstance(sub.value, ast.Name) and sub.value.id == "self"):
                    names.add(sub.attr)
        return names


@dataclass
class Closure:
    """What ``closure`` found: the hashed items, the files they are in, the shared names it
    stopped at, and the attribute names it could not resolve (must be empty)."""

    items: dict[str, str] = field(default_factory=dict)
    files: set[str] = field(default_factory=set)
    """Every file read: the items' and those read to resolve a name (re-exports)."""
    shared: set[str] = field(default_factory=set)
    unresolved: dict[str, set[str]] = field(default_factory=dict)
    """``attribute name -> {items using it}``: on no class of the closure, nor listed."""


class _Walker:
    """The fixpoint of the module docstring over the sources under ``package_root``."""

    def __init__(self, package_root: Path) -> None:
        self.root = package_root
        self.modules: dict[str, _Module | None] = {}
        self.out = Closure()
        self.loose: dict[str, set[str]] = {}
        self.classes: set[tuple[str, str]] = set()

    def module(self, relative: str) -> _Module | None:
        if relative not in self.modules:
            self.out.files.add(relative)  # read to resolve a name: its bytes count too
            path = self.root / relative
            self.modules[relative] = (_Module.parse(relative, path.read_text(encoding="utf-8"))
                                      if path.is_file() else None)
        return self.modules[relative]

    def file_of(self, dotted: str) -> str | None:
        """The package-relative file of module ``twin.x.y``, or None outside the package."""
        if dotted != PACKAGE and not dotted.startswith(PACKAGE + "."):
            return None
        parts = dotted.split(".")[1:]
        for candidate in ("/".join(parts) + ".py", "/".join([*parts, "__init__.py"])):
            if candidate != ".py" and (self.root / candidate).is_file():
                return candidate
        return None

    def resolve(self, relative: str, name: str, depth: int = 0) -> tuple[str, str | None]:
        """Where ``name`` of a module comes from: (file, name) of a definition, (file, None)
        for a module, ("", None) outside the package or not found."""
        module = self.module(relative)
        if module is None or depth > 20:
            return "", None
        if name in module.defs:
            return relative, name
        if name in module.imports:
            origin, attribute = module.imports[name]
            if attribute is None:
                file = self.file_of(origin)
                return (file, None) if file else ("", None)
            submodule = self.file_of(f"{origin}.{attribute}")
            if submodule:
                return submodule, None
            file = self.file_of(origin)
            return self.resolve(file, attribute, depth + 1) if file else ("", None)
        return "", None

    def run(self, roots: Iterable[str]) -> Closure:
        queue = list(roots)
        while queue:
            key = queue.pop()
            if key in self.out.items or key in self.out.shared:
                continue
            shared = key if key in SHARED else key.partition(":")[0] + ":*"
            if shared in SHARED:
                self.out.shared.add(key)
                continue
            queue.extend(self.visit(key))
        self.check_loose()
        return self.out

    def visit(self, key: str) -> list[str]:
        relative, _, name = key.partition(":")
        module = self.module(relative)
        self.out.files.add(relative)
        excluded = [k.partition(":")[2] for k in SHARED if k.startswith(relative + ":")]
        nodes = None if module is None else module.nodes(name, excluded)
        if nodes is None:
            self.out.items[key] = MISSING
            return []
        self.out.items[key] = _dump(nodes)
        owner = name.partition(".")[0]
        if name != "*" and any(isinstance(n, ast.ClassDef) for n in nodes):
            self.classes.add((relative, owner))
        in_class = owner if "." in name or (relative, owner) in self.classes else None
        return self.uses(module, relative, nodes, in_class, key)

    def uses(self, module: _Module, relative: str, nodes: list[ast.AST], owner: str | None,
             key: str) -> list[str]:
        found: list[str] = []
        for node in nodes:
            for sub in ast.walk(node):
                if isinstance(sub, ast.Name):
                    found += self.global_name(relative, sub.id)
                elif isinstance(sub, ast.Attribute):
                    found += self.attribute(module, relative, sub, owner, key)
        return found

    def global_name(self, relative: str, name: str) -> list[str]:
        file, definition = self.resolve(relative, name)
        if file and definition:
            return [f"{file}:{definition}"]
        return []

    def attribute(self, module: _Module, relative: str, node: ast.Attribute, owner: str | None,
                  key: str) -> list[str]:
        value = node.value
        if isinstance(value, ast.Name) and value.id in ("self", "cls") and owner is not None:
            if (relative, owner) in self.classes:
                return []  # the class is followed whole
            if node.attr in module.members(owner) and not self.is_instance_data(
                    module, owner, node.attr):
                return [f"{relative}:{owner}.{node.attr}"]
            return []
        parts = _dotted(node)
        if parts is not None and parts[0] not in ("self", "cls"):
            file, definition = self.resolve(relative, parts[0])
            if file and definition is None:  # rooted at a twin module: twin.x.y.NAME
                return self.module_path(file, parts[1:])
            if file or parts[0] in module.imports or parts[0] in _BUILTINS:
                return []  # a twin class's member (the class is followed whole) or external
        self.loose.setdefault(node.attr, set()).add(key)
        return []

    def module_path(self, file: str, names: list[str]) -> list[str]:
        """The item ``names`` reach from the twin module ``file`` (submodules on the way);
        nothing when they name a module."""
        for name in names:
            submodule = self.file_of(f"{_dotted_module(file)}.{name}")
            if submodule:
                file = submodule
                continue
            target, definition = self.resolve(file, name)
            if target and definition is None:
                file = target
                continue
            return [f"{target}:{definition}"] if target and definition else []
        return []

    def is_instance_data(self, module: _Module, owner: str, attr: str) -> bool:
        """Whether ``attr`` of the class is only set on instances (not a class-level name)."""
        for node in module.defs.get(owner, []):
            if isinstance(node, ast.ClassDef) and any(
                    attr in _defined_names(child) for child in node.body):
                return False
        return True

    def check_loose(self) -> None:
        members: set[str] = set()
        for relative, owner in self.classes:
            module = self.module(relative)
            if module is not None:
                members |= module.members(owner)
        for key in self.out.items:
            relative, _, name = key.partition(":")
            module = self.module(relative)
            if "." in name and module is not None:
                members |= module.members(name.partition(".")[0])
        for key in SHARED:
            relative, _, name = key.partition(":")
            module = self.module(relative)
            if module is not None and name != "*":
                members |= module.members(name.partition(".")[0])
        for attr, users in self.loose.items():
            if attr not in members and attr not in EXTERNAL_ATTRIBUTES:
                self.out.unresolved[attr] = users


def closure(package_root: Path, roots: Iterable[str] = ROOTS) -> Closure:
    """The closure of ``roots`` over the sources under ``package_root`` (the module docstring)."""
    return _Walker(package_root).run(roots)


def _raw(package_root: Path, relative: str) -> str:
    path = package_root / relative
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else MISSING


def compute(package_root: Path, built: Mapping[str, str] | None = None) -> dict[str, str]:
    """``{"file:name": hash}`` for every item of the closure and the C source, read from disk,
    plus ``{"file#raw": hash}`` of each closure file's bytes.

    built: a fingerprint to take everything from when every closure file it names has the same
        bytes now, so the common case (nothing edited since the build) parses nothing.
    """
    if built:
        files = [key.removesuffix(RAW) for key in built if key.endswith(RAW)]
        raws = {f + RAW: _raw(package_root, f) for f in files}
        if files and all(built[key] == value for key, value in raws.items()):
            out = {key: value for key, value in built.items() if not key.endswith(RAW)}
            out[C_SOURCE] = _c_hash(package_root)
            return out | raws
    found = closure(package_root)
    out = dict(found.items)
    out[C_SOURCE] = _c_hash(package_root)
    out |= {relative + RAW: _raw(package_root, relative) for relative in sorted(found.files)}
    return out


def _c_hash(package_root: Path) -> str:
    c_path = package_root / C_SOURCE
    return c_source_hash(c_path.read_text(encoding="utf-8")) if c_path.exists() else MISSING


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
    """The items whose hash differs between the build and the sources (sorted; an item new
    to the closure or gone from it counts); a file whose bytes changed only in comments or
    docstrings has no changed item."""
    built, current = _items(built), _items(current)
    keys: Iterable[str] = set(built) | set(current)
    return sorted(key for key in keys if built.get(key) != current.get(key))
