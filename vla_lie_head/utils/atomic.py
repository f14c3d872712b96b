"""Replacing a directory atomically: the policy directory and the training checkpoints share this.

A directory is written under a temporary name beside its final place and renamed into place only when
complete; an existing copy is first renamed away and deleted last, so a crash at any point leaves either
the old or the new directory under the final name (or, between the two renames, the old one under the
trash name, which the next write removes), never a half-written one.
"""

from __future__ import annotations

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
    mask = os.umask(0)
    os.umask(mask)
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
