"""Claiming an output folder: never reused by accident, never written by two processes at once.

A folder is claimed by taking an exclusive ``flock`` on ``.twin.lock`` inside it (held until the
process releases it or exits, so a killed run frees it). A folder that holds anything besides
that lock file is refused unless the caller passes ``overwrite``, which removes the entries a
run of that kind writes (``outputs``) and only those; other files stay.
"""

from __future__ import annotations

import errno
import fcntl
import os
import shutil
from collections.abc import Iterable
from pathlib import Path

from twin.errors import RunFolderError

LOCK_NAME = ".twin.lock"
_HELD: dict[Path, int] = {}


def _why(error: OSError) -> str:
    return error.strerror or type(error).__name__


def claim_folder(out_dir: Path, outputs: Iterable[str], *, overwrite: bool = False,
                 option: str = "--out", resume: bool = False,
                 hint: str = "pass --overwrite to replace the run in it, or choose another "
                 "folder") -> Path:
    """Create ``out_dir``, lock it, and check it is free to write; ``RunFolderError`` if not.

    outputs: names (files or folders) a run of this kind writes into the folder.
    overwrite: remove those entries first (and only those).
    resume: the folder may hold a previous run of the same kind (a sweep's ``--resume``).
    hint: what the refusal of a non-empty folder tells the user to do.
    """
    shown = str(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise RunFolderError(option, shown, "is a file, not a folder")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise RunFolderError(option, shown, f"cannot be created: {_why(error)}") from None
    _lock(out_dir, option)
    try:
        entries = sorted(p.name for p in out_dir.iterdir() if p.name != LOCK_NAME)
    except OSError as error:
        release_folder(out_dir)
        raise RunFolderError(option, shown, f"cannot be listed: {_why(error)}") from None
    if entries and not (overwrite or resume):
        release_folder(out_dir)
        listed = ", ".join(entries[:4]) + (", ..." if len(entries) > 4 else "")
        raise RunFolderError(option, shown, f"is not empty ({listed}): {hint}")
    if overwrite:
        _clear(out_dir, set(outputs) & set(entries), option)
    return out_dir


def _lock(out_dir: Path, option: str) -> None:
    key = out_dir.resolve()
    if key in _HELD:
        return
    try:
        fd = os.open(out_dir / LOCK_NAME, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    except OSError as error:
        raise RunFolderError(option, str(out_dir), f"is not writable: {_why(error)}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as error:
        os.close(fd)
        if error.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
            raise RunFolderError(option, str(out_dir), "is being written by another run "
                                 f"(it holds {LOCK_NAME})") from None
        raise RunFolderError(option, str(out_dir), f"cannot be locked: {_why(error)}") from None
    _HELD[key] = fd


def _clear(out_dir: Path, names: set[str], option: str) -> None:
    for name in sorted(names):
        path = out_dir / name
        try:
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            else:
                path.unlink()
        except OSError as error:
            raise RunFolderError(option, str(out_dir),
                                 f"cannot remove {name} for --overwrite: {_why(error)}") from None


def release_folder(out_dir: Path) -> None:
    """Give up the lock on ``out_dir`` (the lock file stays: removing it would race)."""
    fd = _HELD.pop(out_dir.resolve(), None)
    if fd is not None:
        os.close(fd)


def held_folders() -> tuple[Path, ...]:
    """Folders this process holds, oldest first (where an internal error's log goes)."""
    return tuple(_HELD)  # resolved paths
