"""Atomic output: a folder or file appears complete or not at all, and nothing else is lost.

Every command writes its results into a temporary sibling of the final path and renames
it onto the final path only when everything succeeded, so that an interrupted or failed
run never leaves a half-written lens folder behind, and an existing folder is replaced
only at the very end (and only when the user asked for it with ``--force``).

What may be replaced (the rules of ``docs/cli.md``):

* a new folder is put in place with Linux's ``renameat2(RENAME_NOREPLACE)``, so that a
  folder that appeared at the path while the run was working (a second run into the same
  folder, say) is never replaced: this run then fails with :class:`~.errors.InputError`.
  Where the system call is missing, an empty folder created with ``mkdir`` (which fails
  if anything is there) reserves the path and the result is renamed onto it;
* an existing folder is replaced only with ``overwrite`` (``--force``), only if this tool
  wrote it (:func:`written_by_this_tool`: it holds a ``lens.json`` of this format or a
  ``run.json``, ``sweep.json`` or ``metrics.json`` naming this package), never if it is the
  working directory, a folder above it or a folder holding one of the run's inputs, and
  only if nothing in it changed while the run was working: its listing (names, sizes,
  modification times) is recorded at the start and compared again, together with the
  marker, just before the swap (``renameat2(RENAME_EXCHANGE)``, or a rename aside where
  that is missing);
* temporary folders are named ``.NAME.tmp-PID-XXXX`` and have a small owner file beside
  them, ``.NAME.tmp-PID-XXXX.owner`` (host, process id), so that the temporary folders of
  a run that was killed (``kill -9``, a power cut) are recognised and removed by the next
  run into the same parent folder once their process is gone.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import json
import os
import re
import shutil
import socket
import tempfile
import time
from pathlib import Path

from .errors import InputError

__all__ = [
    "atomic_folder",
    "atomic_file",
    "final_name",
    "written_by_this_tool",
    "check_writable",
    "PACKAGE_NAME",
    "OWNER_SUFFIX",
]

#: The package name that this tool's run records carry (``run.json``'s ``"package"``).
PACKAGE_NAME = "anaglyph-caustics"
#: ``lens.json``'s ``format.name`` (the same string as ``exchange.lens_json.FORMAT_NAME``).
_LENS_FORMAT_NAME = "anaglyph-caustics lens"
#: Suffix of the owner file beside a temporary folder ``.NAME.tmp-PID-XXXX`` while it is
#: being written (host, process id; removed with the folder).
OWNER_SUFFIX = ".owner"

_RENAME_NOREPLACE = 1
_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def final_name(path) -> str:
    """Return the name a folder will have once :func:`atomic_folder` renames it into place.

    Inside the ``with`` block the folder is a temporary sibling ``.NAME.tmp-PID-XXXX``;
    this gives ``NAME`` for it (and any other path's own name unchanged).
    """
    name = Path(path).name
    if name.startswith(".") and ".tmp-" in name:
        return name[1:].rsplit(".tmp-", 1)[0]
    return name


# --------------------------------------------------------------------------- renameat2


def _libc_renameat2():
    """``renameat2`` of the C library, or None where there is none (not Linux, old glibc)."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                   ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn


_RENAMEAT2 = _libc_renameat2()


def _renameat2(src: Path, dst: Path, flags: int) -> bool:
    """``renameat2(src, dst, flags)``; False where the call or the flag is unsupported.

    Raises
    ------
    OSError
        Any other failure (``EEXIST`` for ``RENAME_NOREPLACE`` onto an existing path).
    """
    if _RENAMEAT2 is None:
        return False
    rc = _RENAMEAT2(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst), flags)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False  # the kernel or the file system does not support it
    raise OSError(err, os.strerror(err), str(dst))


def _rename_noreplace(src: Path, dst: Path) -> None:
    """Rename ``src`` onto ``dst`` only if nothing is at ``dst``; else ``FileExistsError``.

    Without ``renameat2``, ``mkdir(dst)`` reserves the path (it fails if anything is
    there) and ``src`` is renamed onto that empty folder, which a rename replaces only
    while it is still empty.
    """
    if _renameat2(src, dst, _RENAME_NOREPLACE):
        return
    os.mkdir(dst)  # FileExistsError if anything is there
    try:
        os.rename(src, dst)  # replaces dst only while it is an empty folder
    except OSError:
        with contextlib.suppress(OSError):
            os.rmdir(dst)
        raise


# --------------------------------------------------------------------------- markers


def _json_head(path: Path, limit: int = 1 << 16):
    """Return the first ``limit`` bytes of a file as text, or None if it cannot be read."""
    try:
        with open(path, "rb") as f:
            return f.read(limit).decode("utf-8", errors="replace")
    except OSError:
        return None


def written_by_this_tool(folder) -> bool:
    """Whether ``folder`` holds this tool's marker, so that ``--force`` may replace it.

    The marker is a ``lens.json`` whose ``format.name`` is this tool's lens format, or a
    ``run.json``, ``sweep.json`` or ``metrics.json`` whose ``"package"`` is this package
    (a simulation or sweep folder written before those files named the package counts
    when it lies in a lens folder of this tool). Of ``lens.json`` only the beginning is
    read.
    """
    p = Path(folder)
    if not p.is_dir():
        return False
    head = _json_head(p / "lens.json", 4096)
    if head is not None and re.match(
        r'\s*\{\s*"format"\s*:\s*\{\s*"name"\s*:\s*"' + re.escape(_LENS_FORMAT_NAME) + '"',
        head,
    ):
        return True
    for name in ("run.json", "sweep.json", "metrics.json"):
        f = p / name
        if not f.is_file():
            continue
        try:
            if f.stat().st_size > 16 << 20:
                continue
            d = json.loads(f.read_text(encoding="utf-8"))
        except (OSError, ValueError, RecursionError):
            continue
        if not isinstance(d, dict):
            continue
        pkg = d.get("package")
        if isinstance(pkg, dict):
            pkg = pkg.get("name")
        if pkg == PACKAGE_NAME:
            return True
        # folders written before these files named the package: a simulation/ or sweep/
        # folder with its usual keys inside a lens folder of this tool
        legacy_key = {"metrics.json": "photons", "sweep.json": "runs"}.get(name)
        if pkg is None and legacy_key in d and written_by_this_tool(p.parent):
            return True
    return False


def _listing(folder: Path) -> dict:
    """Relative path → (kind, size, mtime in ns) of everything under ``folder``."""
    out = {}
    for root, dirs, files in os.walk(folder):
        for name in dirs + files:
            full = os.path.join(root, name)
            try:
                st = os.lstat(full)
            except OSError:
                continue
            kind = "d" if name in dirs and not os.path.islink(full) else "f"
            out[os.path.relpath(full, folder)] = (kind, 0 if kind == "d" else st.st_size,
                                                  st.st_mtime_ns)
    return out


def _changes(before: dict, after: dict) -> list[str]:
    """Names that appeared, vanished or changed between two :func:`_listing` results.

    Files compare by kind, size and modification time; folders by their presence only (a
    folder's own time changes whenever an entry in it does, which shows as that entry).
    """

    def key(entry):
        if entry is None:
            return None
        return entry[:1] if entry[0] == "d" else entry

    return sorted(n for n in set(before) | set(after)
                  if key(before.get(n)) != key(after.get(n)))


# --------------------------------------------------------------------------- checks


def _real(p) -> str:
    return os.path.realpath(os.fspath(p))


def _is_within(inner: str, outer: str) -> bool:
    """Whether real path ``inner`` is ``outer`` or lies inside it."""
    return inner == outer or inner.startswith(outer.rstrip(os.sep) + os.sep)


def _check_replaceable(final: Path, inputs) -> None:
    """Refuse a path that must never be replaced: cwd, a folder above it, or an input's."""
    real = _real(final)
    if _is_within(_real(os.getcwd()), real):
        raise InputError(
            f"output folder {final} is the working directory or a folder above it, which is "
            "never replaced; give a new folder with -o, e.g. -o my-lens"
        )
    for inp in inputs or ():
        if inp is None or str(inp) == "":
            continue
        if _is_within(_real(inp), real):
            raise InputError(
                f"output folder {final} holds the input {inp}, which would be lost; "
                "give another -o folder"
            )


def check_writable(folder) -> None:
    """Raise :class:`InputError` unless a file can be created in ``folder`` (a probe).

    Used before long work whose results go into an existing folder (``simulate``,
    ``report``), so that a read-only folder is reported before the work, not after.
    """
    p = Path(folder)
    try:
        fd, name = tempfile.mkstemp(prefix=".anaglyph-caustics-probe-", dir=p)
    except OSError as exc:
        raise InputError(
            f"cannot write into {p} ({exc.strerror or exc}); make it writable or copy the "
            "folder somewhere you can write"
        ) from exc
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(name)


def _os_error(exc: OSError, what: Path) -> InputError:
    return InputError(
        f"cannot create {what} ({exc.strerror or exc}); make its folder writable or write "
        "somewhere else"
    )


def _missing_parents(path: Path) -> list[Path]:
    """Ancestors of ``path`` that do not exist yet, outermost first."""
    missing = []
    p = path.parent
    while not os.path.lexists(p):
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


def _remove(path: Path) -> None:
    """Remove a folder of this run, or a symbolic link in its place (never its target)."""
    if os.path.islink(path):
        with contextlib.suppress(OSError):
            os.unlink(path)
    else:
        shutil.rmtree(path, ignore_errors=True)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # EPERM: it exists, owned by someone else
        return True
    return True


_TMP_NAME = re.compile(r"^\..+\.tmp-(\d+)-[^/]+$")


def _clean_stale(parent: Path, started: float) -> None:
    """Remove temporary folders that killed runs of this tool left in ``parent``.

    Only folders named ``.NAME.tmp-PID-XXXX`` whose owner file beside them names this
    package, this host and that process id, whose process is gone, and that are older
    than this run are removed.
    """
    host = socket.gethostname()
    try:
        entries = list(os.scandir(parent))
    except OSError:
        return
    for e in entries:
        m = _TMP_NAME.match(e.name)
        if not m or not e.is_dir(follow_symlinks=False):
            continue
        try:
            owner = json.loads(Path(e.path + OWNER_SUFFIX).read_text(encoding="utf-8"))
            pid = int(owner["pid"])
            if owner.get("package") != PACKAGE_NAME or owner.get("host") != host:
                continue
            if pid != int(m.group(1)) or pid == os.getpid() or _pid_alive(pid):
                continue
            if e.stat(follow_symlinks=False).st_mtime >= started:
                continue
        except (OSError, ValueError, KeyError, TypeError):
            continue
        shutil.rmtree(e.path, ignore_errors=True)
        with contextlib.suppress(OSError):
            os.unlink(e.path + OWNER_SUFFIX)


# --------------------------------------------------------------------------- folders


def _normalised(final_path) -> Path:
    text = os.fspath(final_path)
    if text == "":
        raise InputError("the output folder is empty; give a folder name with -o, e.g. -o lens")
    final = Path(os.path.abspath(os.path.expanduser(text)))  # resolves "..", keeps links
    if final.name in ("", ".", ".."):
        raise InputError(f"output folder {text!r} names no folder; give a new folder with -o")
    return final


@contextlib.contextmanager
def atomic_folder(final_path, *, overwrite: bool = False, inputs=()):
    """Write a folder atomically, replacing only what was checked (module notes).

    Parameters
    ----------
    final_path : str or Path
        Where the folder must appear.
    overwrite : bool
        Replace an existing folder at ``final_path`` (only once the new one is complete,
        and only a folder that :func:`written_by_this_tool` recognises).
    inputs : sequence of str or Path, optional
        The run's input files and folders: a folder holding one of them is never
        replaced.

    Yields
    ------
    Path
        An empty temporary folder next to ``final_path`` (same file system, so the final
        rename is atomic); write everything into it.

    Raises
    ------
    InputError
        On entry, before any work: ``final_path`` exists and ``overwrite`` is false, or it
        is a file, or it was not written by this tool, or it is the working directory, a
        folder above it or a folder holding an input, or it cannot be created. At the
        end: a folder appeared at ``final_path`` during the run, or the folder to replace
        changed during the run (then nothing is replaced and the new result is
        discarded).

    Notes
    -----
    On any exception inside the ``with`` block the temporary folder is removed, an old
    folder at ``final_path`` is kept untouched, and parent folders created for the run are
    removed again if they are empty.
    """
    started = time.time()
    final = _normalised(final_path)
    _check_replaceable(final, inputs)
    existed = os.path.lexists(final)
    before = None
    if existed:
        if os.path.exists(final) and not final.is_dir():
            raise InputError(f"output path {final} exists and is a file; pick another -o folder")
        if not overwrite:
            raise InputError(
                f"output folder {final} already exists; pass --force to replace it or pick "
                "another -o"
            )
        if not written_by_this_tool(final):
            raise InputError(
                f"output folder {final} was not written by anaglyph-caustics (it holds no "
                "lens.json or run.json of this tool), and --force replaces only such folders; "
                "pick another -o or move it away yourself"
            )
        before = _listing(final)
    created = _missing_parents(final)
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        _clean_stale(final.parent, started)
        tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.tmp-{os.getpid()}-",
                                    dir=final.parent))
    except OSError as exc:
        _remove_created(created)
        raise _os_error(exc, final) from exc
    owner = Path(str(tmp) + OWNER_SUFFIX)
    try:
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes it private (0700)
        owner.write_text(json.dumps(
            {"package": PACKAGE_NAME, "host": socket.gethostname(), "pid": os.getpid(),
             "started": started}), encoding="utf-8")
        yield tmp
        if before is None:
            _put_new(tmp, final)
        else:
            _swap(tmp, final, before)
    except BaseException:
        _remove(tmp)
        with contextlib.suppress(OSError):
            owner.unlink()
        _remove_created(created)
        raise
    with contextlib.suppress(OSError):
        owner.unlink()


def _appeared(final: Path) -> InputError:
    return InputError(
        f"output folder {final} appeared while this run was working (another run into the "
        "same folder?); it was left as it is and this run's result was discarded; run again "
        "with another -o"
    )


def _put_new(tmp: Path, final: Path) -> None:
    """Rename ``tmp`` onto ``final``, which was absent when the run began."""
    try:
        _rename_noreplace(tmp, final)
    except FileExistsError as exc:
        raise _appeared(final) from exc
    except OSError as exc:
        if exc.errno in (errno.EEXIST, errno.ENOTEMPTY):
            raise _appeared(final) from exc
        raise _os_error(exc, final) from exc


def _changed(final: Path, before: dict) -> InputError | None:
    """Why the folder to replace may no longer be replaced, or None."""
    if not os.path.lexists(final):
        return None
    if not written_by_this_tool(final):
        return InputError(
            f"output folder {final} no longer holds this tool's lens.json or run.json; it was "
            "left as it is and this run's result was discarded"
        )
    diff = _changes(before, _listing(final))
    if diff:
        shown = ", ".join(diff[:3]) + (" …" if len(diff) > 3 else "")
        return InputError(
            f"output folder {final} changed while this run was working ({shown}); it was left "
            "as it is and this run's result was discarded; run again"
        )
    return None


def _swap(tmp: Path, final: Path, before: dict) -> None:
    """Replace the checked folder ``final`` by ``tmp``; the old one is deleted."""
    problem = _changed(final, before)
    if problem is not None:
        raise problem
    if not os.path.lexists(final):  # removed by someone else meanwhile: nothing to lose
        _put_new(tmp, final)
        return
    if _renameat2(tmp, final, _RENAME_EXCHANGE):
        # tmp now holds the old folder: check it once more (a file may have arrived
        # between the check and the exchange) and swap back if anything changed
        if not os.path.islink(tmp) and _changes(before, _listing(tmp)):
            _renameat2(tmp, final, _RENAME_EXCHANGE)
            raise _changed(final, before) or _appeared(final)
        _remove(tmp)
        return
    # no RENAME_EXCHANGE: move the old folder aside, check it there, then put the new one
    old = Path(tempfile.mkdtemp(prefix=f".{final.name}.old-{os.getpid()}-", dir=final.parent))
    old.rmdir()
    os.rename(final, old)
    if not os.path.islink(old) and _changes(before, _listing(old)):
        _rename_noreplace(old, final)
        raise _changed(final, before) or _appeared(final)
    try:
        _put_new(tmp, final)
    except BaseException:
        with contextlib.suppress(OSError):
            _rename_noreplace(old, final)
        raise
    _remove(old)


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
    try:
        fd, name = tempfile.mkstemp(prefix=f".{final.name}.tmp-", dir=final.parent)
    except OSError as exc:
        raise InputError(
            f"cannot write {final} ({exc.strerror or exc}); make its folder writable"
        ) from exc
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
