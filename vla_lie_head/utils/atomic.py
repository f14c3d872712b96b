"""Atomic writes: a directory replaced whole (the policy directory and the training checkpoints share this),
and a small JSON ledger updated as one locked read-modify-write (the closed loop's cost and curve ledgers,
the regenerated suite's metainfo).

A directory is written under a temporary name beside its final place and renamed into place only when
complete; an existing copy is first renamed away and deleted last, so a crash at any point leaves either
the old or the new directory under the final name (or, between the two renames, the old one under the
trash name, which the next write removes), never a half-written one.
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path


def swap_in_directory(tmp: Path, final: Path, trash: Path) -> None:
    """Make the finished directory ``tmp`` the directory ``final``; an older ``final`` goes via ``trash``."""
    if final.exists():
        shutil.rmtree(trash, ignore_errors=True)
        final.rename(trash)
        tmp.rename(final)
        shutil.rmtree(trash, ignore_errors=True)
    else:
        tmp.rename(final)


def respect_umask(root: Path) -> None:
    """``mkdtemp`` makes a private (0700) directory; give the tree the modes the umask allows."""
    mask = _umask()
    for path in [root, *root.rglob("*")]:
        path.chmod((0o777 if path.is_dir() else 0o666) & ~mask)


def write_directory_atomically(directory: str | Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a fresh temporary directory, then swap it in as ``directory``.

    Whatever ``write`` raises (or an interrupt) removes the temporary directory and leaves any older
    ``directory`` as it was.
    """
    directory = Path(directory)
    directory.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{directory.name}.tmp-", dir=directory.parent))
    try:
        write(tmp)
        respect_umask(tmp)
        swap_in_directory(tmp, directory, directory.with_name(f".{directory.name}.old"))
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return directory


def update_json_file(path: str | Path, update: Callable[[dict], dict], what: str, indent: int = 2) -> dict:
    """Read-modify-write a small JSON object file as one step: the new object is ``update(old)``.

    Several processes may keep one ledger (two blocks of a grid run side by side on a bigger machine): a
    blocking ``flock`` on ``.<name>.lock`` beside the file serializes them, so no process writes over
    another's entry, and the write goes through a private temporary file renamed into place, so a crash
    keeps the previous version whole. ``what`` names the file's role in the error for bad JSON.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_name(f".{path.name}.lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes, or when the process dies
        try:
            old = json.loads(path.read_text()) if path.is_file() else {}
        except json.JSONDecodeError as e:
            raise ValueError(f"{path}: not valid JSON ({e}); {what}") from e
        if not isinstance(old, dict):
            raise ValueError(f"{path}: expected a JSON object, got {type(old).__name__}; {what}")
        new = update(old)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "w") as fh:
                fh.write(json.dumps(new, indent=indent, sort_keys=True, default=str))
            os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes it private (0600)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    return new


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
