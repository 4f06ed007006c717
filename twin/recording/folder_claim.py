"""Claiming an output folder: never reused by accident, never written by two processes at once,
and ``--overwrite`` removes only what a twin command wrote there.

A folder is claimed by taking an exclusive ``flock`` on ``.twin.lock`` inside it (held until the
process releases it or exits, so a killed run frees it; a release removes the lock file). The
command leaves a marker, ``.twin-outputs.json``, naming the command and the files it wrote
(written ``"state": "writing"`` at the claim with the names it may write, rewritten
``"state": "done"`` with the files it did write when it releases the folder).

A folder that holds anything besides the lock file, the marker and the command's own inputs is
refused unless the caller passes ``overwrite``, and ``overwrite`` is refused too unless the
folder's marker names the same command. It then removes exactly the files the marker lists
(never an input of the command, never a file the marker does not list, so a user's
``runs/notes.txt`` stays), clears sub-folders that carry their own marker (a sweep's recorded
runs) the same way, and removes a folder the command created only when that leaves it empty.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import fcntl
import hashlib
import json
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twin.errors import RunFolderError

LOCK_NAME = ".twin.lock"
MARKER_NAME = ".twin-outputs.json"
MARKER_FORMAT = 1
_BOOKKEEPING = (LOCK_NAME, MARKER_NAME)
_LOCK_TRIES = 5


@dataclass(frozen=True)
class Inventory:
    """What lies under a folder's declared outputs: files and folders (relative POSIX paths,
    nested run folders, each with its own marker, not descended)."""

    files: frozenset[str] = frozenset()
    folders: frozenset[str] = frozenset()
    nested: frozenset[str] = frozenset()


@dataclass(frozen=True)
class _Claim:
    fd: int
    folder: Path
    command: str
    outputs: tuple[str, ...]
    before: Inventory  # what already lay under the outputs at the claim (not this command's)
    previous: Inventory  # what an earlier session of the same command wrote (--resume)
    marker_text: str  # the marker as written at the claim ("" when none was written)
    checksums: tuple[str, ...] = ()  # files whose sha256 the final marker records


_HELD: dict[Path, _Claim] = {}


def _why(error: OSError) -> str:
    return error.strerror or type(error).__name__


def claim_folder(out_dir: Path, outputs: Iterable[str], *, overwrite: bool = False,
                 option: str = "--out", resume: bool = False, command: str = "twin run",
                 inputs: Sequence[Path | str] = (), checksums: Sequence[str] = (),
                 hint: str = "pass --overwrite to replace the run in it, or choose another "
                 "folder") -> Path:
    """Create ``out_dir``, lock it, and check it is free to write; ``RunFolderError`` if not.

    outputs: names (files or folders) this command writes into the folder.
    overwrite: remove what the folder's marker says the same command wrote there (and only that).
    resume: the folder may hold a previous run of the same command (a sweep's ``--resume``).
    command: the command, as the marker names it (``"twin run"``).
    inputs: files the command reads: never counted as content, never removed; an input that
        sits where the command would write (``--out d`` for ``d/scenario.toml``) is refused.
    checksums: files (of ``outputs``) whose size and sha256 the final marker records, so that
        ``twin inspect`` can tell a file changed since (``damage``).
    hint: what the refusal of a non-empty folder tells the user to do.

    Nothing in the folder changes unless every check passes.
    """
    shown = str(out_dir)
    outputs = tuple(outputs)
    if out_dir.exists() and not out_dir.is_dir():
        raise RunFolderError(option, shown, "is a file, not a folder")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise RunFolderError(option, shown, f"cannot be created: {_why(error)}") from None
    fd = _lock(out_dir, option)
    try:
        claim = _check(out_dir, fd, outputs, overwrite=overwrite, resume=resume,
                       command=command, inputs=inputs, option=option, hint=hint)
    except BaseException:
        _unlock(out_dir, fd)
        raise
    _HELD[out_dir.resolve()] = dataclasses.replace(claim, checksums=tuple(checksums))
    return out_dir


def _check(out_dir: Path, fd: int, outputs: tuple[str, ...], *, overwrite: bool, resume: bool,
           command: str, inputs: Sequence[Path | str], option: str, hint: str) -> _Claim:
    shown = str(out_dir)
    input_names = _inputs_inside(out_dir, inputs)
    clash = sorted(set(input_names) & set(outputs))
    if clash:
        raise RunFolderError(option, shown, f"{clash[0]} in it is an input of this command; "
                             "the command would write over it: choose another folder")
    try:
        entries = sorted(p.name for p in out_dir.iterdir()
                         if p.name not in _BOOKKEEPING and p.name not in input_names)
    except OSError as error:
        raise RunFolderError(option, shown, f"cannot be listed: {_why(error)}") from None
    marker = read_marker(out_dir) if (out_dir / MARKER_NAME).exists() else None
    previous = Inventory()
    if entries and not (overwrite or resume):
        listed = ", ".join(entries[:4]) + (", ..." if len(entries) > 4 else "")
        raise RunFolderError(option, shown, f"is not empty ({listed}): {hint}")
    if entries and overwrite:
        _require_same_command(out_dir, marker, command, option)
        clear_outputs(out_dir, marker, outputs, inputs, option=option)
    elif resume and marker is not None and marker.get("command") == command:
        previous = marker_inventory(marker)
    before = inventory(out_dir, outputs)
    if resume:  # the outputs already there are the earlier session's (check_identity says so)
        previous = Inventory(previous.files | before.files, previous.folders | before.folders,
                             previous.nested | before.nested)
        before = Inventory()
    text = ""
    if not (resume and marker is not None):  # a refused --resume leaves the marker as it was
        text = _marker_text(command, "writing", outputs, Inventory(), planned=True)
        _write_text(out_dir / MARKER_NAME, text, option)
    return _Claim(fd, out_dir, command, outputs, before, previous, text)


def _require_same_command(out_dir: Path, marker: dict[str, Any] | None, command: str,
                          option: str) -> None:
    if marker is None:
        raise RunFolderError(option, str(out_dir), f"holds no {MARKER_NAME}, so no twin "
                             "command wrote it (or one older than the marker): --overwrite "
                             "replaces only a folder a twin command wrote; move its files "
                             "yourself or choose another folder")
    if marker.get("command") != command:
        raise RunFolderError(option, str(out_dir), f"was written by `{marker.get('command')}`, "
                             f"not `{command}`: --overwrite replaces only a folder the same "
                             "command wrote; choose another folder")


def _inputs_inside(out_dir: Path, inputs: Sequence[Path | str]) -> dict[str, Path]:
    """The command's inputs that lie directly in ``out_dir``, by name."""
    here = out_dir.resolve()
    found: dict[str, Path] = {}
    for item in inputs:
        path = Path(item)
        with contextlib.suppress(OSError):
            resolved = path.resolve()
            if resolved.parent == here and resolved.exists():
                found[resolved.name] = resolved
    return found


def _is_input(path: Path, inputs: Sequence[Path | str]) -> bool:
    for item in inputs:
        with contextlib.suppress(OSError):
            if Path(item).exists() and path.samefile(item):
                return True
    return False


def inventory(out_dir: Path, outputs: Iterable[str]) -> Inventory:
    """Every file and folder under the declared ``outputs`` of ``out_dir``; a folder with its
    own marker counts as one nested run folder (not descended)."""
    files: set[str] = set()
    folders: set[str] = set()
    nested: set[str] = set()
    for name in outputs:
        path = out_dir / name
        if path.is_symlink() or path.is_file():
            files.add(name)
        elif path.is_dir():
            _walk(out_dir, path, files, folders, nested)
    return Inventory(frozenset(files), frozenset(folders), frozenset(nested))


def _walk(root: Path, folder: Path, files: set[str], folders: set[str], nested: set[str]) -> None:
    relative = folder.relative_to(root).as_posix()
    if (folder / MARKER_NAME).exists():
        nested.add(relative)
        return
    folders.add(relative)
    with contextlib.suppress(OSError):
        for entry in os.scandir(folder):
            path = Path(entry.path)
            if entry.is_dir(follow_symlinks=False):
                _walk(root, path, files, folders, nested)
            elif entry.name != LOCK_NAME:
                files.add(path.relative_to(root).as_posix())


def read_marker(out_dir: Path) -> dict[str, Any] | None:
    """The folder's marker, or None when it is missing or unreadable (then nothing is removed)."""
    try:
        marker = json.loads((out_dir / MARKER_NAME).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(marker, dict) or not isinstance(marker.get("command"), str):
        return None
    return marker


def marker_inventory(marker: dict[str, Any]) -> Inventory:
    """The files, folders and nested run folders a marker says its command wrote."""
    def names(key: str) -> frozenset[str]:
        value = marker.get(key)
        return frozenset(v for v in value if isinstance(v, str)) if isinstance(value, list) \
            else frozenset()

    return Inventory(names("files"), names("folders"), names("nested"))


def _safe_relative(name: str) -> bool:
    parts = Path(name).parts
    return bool(parts) and not Path(name).is_absolute() and ".." not in parts


def clear_outputs(out_dir: Path, marker: dict[str, Any] | None, outputs: Iterable[str],
                  inputs: Sequence[Path | str] = (), *, option: str = "--out") -> None:
    """Remove what ``marker`` says its command wrote in ``out_dir``: its files (an input or a
    path outside the folder never), its nested run folders (by their own markers), then its
    folders when empty. A marker still ``"writing"`` (its command was killed) names only what
    the command planned: its top-level files go, files inside its folders stay."""
    if marker is None:
        return
    wrote = marker_inventory(marker)
    if marker.get("state") != "done":
        planned = [n for n in marker.get("outputs", []) if isinstance(n, str)
                   and n in set(outputs) and _safe_relative(n)]
        wrote = inventory(out_dir, planned)
        wrote = Inventory(frozenset(f for f in wrote.files if "/" not in f), wrote.folders,
                          wrote.nested)
    for name in sorted(wrote.files):
        path = out_dir / name
        if not _safe_relative(name) or _is_input(path, inputs):
            continue
        if path.is_symlink() or path.is_file():
            _remove(path.unlink, out_dir, name, option)
    for name in sorted(wrote.nested):
        path = out_dir / name
        if _safe_relative(name) and path.is_dir() and not path.is_symlink():
            clear_outputs(path, read_marker(path), _all_names(path), inputs, option=option)
            for leftover in _BOOKKEEPING:
                with contextlib.suppress(FileNotFoundError):
                    (path / leftover).unlink()
            _remove_if_empty(path)
    for name in sorted(wrote.folders, key=lambda n: n.count("/"), reverse=True):
        path = out_dir / name
        if _safe_relative(name) and path.is_dir() and not path.is_symlink():
            _remove_if_empty(path)
    with contextlib.suppress(FileNotFoundError):
        (out_dir / MARKER_NAME).unlink()


def _all_names(folder: Path) -> list[str]:
    with contextlib.suppress(OSError):
        return [p.name for p in folder.iterdir()]
    return []


def _remove(action: Any, out_dir: Path, name: str, option: str) -> None:
    try:
        action()
    except FileNotFoundError:
        pass
    except OSError as error:
        raise RunFolderError(option, str(out_dir),
                             f"cannot remove {name} for --overwrite: {_why(error)}") from None


def _remove_if_empty(path: Path) -> None:
    with contextlib.suppress(OSError):
        path.rmdir()  # ENOTEMPTY: it holds a user's file; it stays


def file_digest(path: Path) -> dict[str, Any]:
    """``{"bytes": size, "sha256": hex}`` of a file (read in 1 MiB blocks)."""
    digest = hashlib.sha256()
    size = 0
    with contextlib.suppress(OSError), path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
            size += len(block)
    return {"bytes": size, "sha256": digest.hexdigest()}


def _marker_text(command: str, state: str, outputs: Sequence[str], wrote: Inventory,
                 sums: dict[str, Any] | None = None, *, planned: bool = False) -> str:
    marker: dict[str, Any] = {
        "format": MARKER_FORMAT,
        "command": command,
        "state": state,
        "outputs": list(outputs),
        "files": sorted(wrote.files),
        "folders": sorted(wrote.folders),
        "nested": sorted(wrote.nested),
    }
    if sums:
        marker["checksums"] = dict(sorted(sums.items()))
    if planned:
        marker["note"] = "written at the claim; rewritten with the files written at the end"
    return json.dumps(marker, indent=1) + "\n"


def _write_text(path: Path, text: str, option: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    except OSError as error:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise RunFolderError(option, str(path.parent),
                             f"cannot write {MARKER_NAME}: {_why(error)}") from None


def _lock(out_dir: Path, option: str) -> int:
    """An exclusive lock on ``out_dir/.twin.lock``; the lock file is the one at that path after
    the lock is taken (a release removes it, so a lock on an unlinked file is retaken)."""
    key = out_dir.resolve()
    if key in _HELD:
        return _HELD.pop(key).fd
    path = out_dir / LOCK_NAME
    for _ in range(_LOCK_TRIES):
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as error:
            raise RunFolderError(option, str(out_dir), f"is not writable: {_why(error)}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as error:
            os.close(fd)
            if error.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise RunFolderError(option, str(out_dir), "is being written by another run "
                                     f"(it holds {LOCK_NAME})") from None
            raise RunFolderError(option, str(out_dir),
                                 f"cannot be locked: {_why(error)}") from None
        if _same_file(fd, path):
            return fd
        os.close(fd)  # the holder released (and removed) it between our open and our lock
    raise RunFolderError(option, str(out_dir), f"cannot be locked: {LOCK_NAME} keeps changing")


def _same_file(fd: int, path: Path) -> bool:
    try:
        here, there = os.fstat(fd), os.stat(path)
    except OSError:
        return False
    return (here.st_dev, here.st_ino) == (there.st_dev, there.st_ino)


def _unlock(out_dir: Path, fd: int) -> None:
    """Remove the lock file (while still holding it), then close it."""
    with contextlib.suppress(OSError):
        if _same_file(fd, out_dir / LOCK_NAME):
            (out_dir / LOCK_NAME).unlink()
    os.close(fd)


def release_folder(out_dir: Path) -> None:
    """Write the marker's final list (what this command wrote) and give up the lock on
    ``out_dir``, removing the lock file."""
    claim = _HELD.pop(out_dir.resolve(), None)
    if claim is None:
        return
    try:
        _finish_marker(claim)
    finally:
        _unlock(claim.folder, claim.fd)


def _finish_marker(claim: _Claim) -> None:
    now = inventory(claim.folder, claim.outputs)
    wrote = Inventory(  # an earlier session's entries stay listed (clearing skips a missing one)
        (now.files - claim.before.files) | claim.previous.files,
        (now.folders - claim.before.folders) | claim.previous.folders,
        (now.nested - claim.before.nested) | claim.previous.nested,
    )
    sums = {name: file_digest(claim.folder / name) for name in claim.checksums
            if name in wrote.files and (claim.folder / name).is_file()}
    text = _marker_text(claim.command, "done", claim.outputs, wrote, sums)
    path = claim.folder / MARKER_NAME
    with contextlib.suppress(OSError):
        if path.read_text(encoding="utf-8") == text:
            return  # unchanged (a refused --resume): leave the file as it was
    with contextlib.suppress(RunFolderError):  # a full disk: the lock still goes
        _write_text(path, text, "--out")


def held_folders() -> tuple[Path, ...]:
    """Folders this process holds, oldest first (where an internal error's log goes)."""
    return tuple(_HELD)  # resolved paths
