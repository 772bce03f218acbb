"""Atomic output: a folder or file appears complete or not at all.

Every command writes its results into a temporary sibling of the final path and renames
it onto the final path only when everything succeeded, so that an interrupted or failed
run never leaves a half-written lens folder behind, and an existing folder is replaced
only at the very end (and only when the user asked for it with ``--force``).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path

from .errors import InputError

__all__ = ["atomic_folder", "atomic_file", "final_name"]


def final_name(path) -> str:
    """Return the name a folder will have once :func:`atomic_folder` renames it into place.

    Inside the ``with`` block the folder is a temporary sibling ``.NAME.tmp-XXXX``; this
    gives ``NAME`` for it (and any other path's own name unchanged).
    """
    name = Path(path).name
    if name.startswith(".") and ".tmp-" in name:
        return name[1:].rsplit(".tmp-", 1)[0]
    return name


def _missing_parents(path: Path) -> list[Path]:
    """Ancestors of ``path`` that do not exist yet, outermost first."""
    missing = []
    p = path.parent
    while not p.exists():
        missing.append(p)
        if p.parent == p:
            break
        p = p.parent
    return list(reversed(missing))


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _remove_created(created: list[Path]) -> None:
    """Remove the parent folders this run created, innermost first, if still empty."""
    for p in reversed(created):
        with contextlib.suppress(OSError):
            p.rmdir()


@contextlib.contextmanager
def atomic_folder(final_path, *, overwrite: bool = False):
    """Write a folder atomically.

    Parameters
    ----------
    final_path : str or Path
        Where the folder must appear.
    overwrite : bool
        Replace an existing folder at ``final_path`` (only once the new one is complete).

    Yields
    ------
    Path
        An empty temporary folder next to ``final_path`` (same file system, so the final
        rename is atomic); write everything into it.

    Raises
    ------
    InputError
        If ``final_path`` exists and ``overwrite`` is false (raised on entry, before any
        work), or if it is a file rather than a folder.

    Notes
    -----
    On any exception inside the ``with`` block the temporary folder is removed, an old
    folder at ``final_path`` is kept untouched, and parent folders created for the run are
    removed again if they are empty. On success an old folder is first renamed aside, the
    new one renamed into place, and the old one deleted.
    """
    final = Path(final_path).expanduser().absolute()
    if final.exists() and not final.is_dir():
        raise InputError(f"output path {final} exists and is a file; pick another -o folder")
    if final.exists() and not overwrite:
        raise InputError(
            f"output folder {final} already exists; pass --force to replace it or pick another -o"
        )
    created = _missing_parents(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.tmp-", dir=final.parent))
    os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes it private (0700); use the usual mode
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        _remove_created(created)
        raise
    old = None
    try:
        if final.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{final.name}.old-", dir=final.parent))
            old.rmdir()
            os.replace(final, old)
        os.replace(tmp, final)
    except BaseException:
        if old is not None and old.exists() and not final.exists():
            os.replace(old, final)
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def atomic_file(final_path):
    """Write one file atomically: yields a temporary path beside it, renamed on success.

    Parameters
    ----------
    final_path : str or Path
        The file to (re)write; an existing file is replaced only on success.

    Yields
    ------
    Path
        Temporary file path in the same folder (not yet created).
    """
    final = Path(final_path).expanduser().absolute()
    fd, name = tempfile.mkstemp(prefix=f".{final.name}.tmp-", dir=final.parent)
    os.close(fd)
    tmp = Path(name)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes it private (0600)
    try:
        yield tmp
        os.replace(tmp, final)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
