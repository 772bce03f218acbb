"""Memory the process has freed, given back to the system."""

from __future__ import annotations

import ctypes
import sys

__all__ = ["release_freed_memory"]


def release_freed_memory() -> None:
    """Give the heap's free pages back to the system (glibc ``malloc_trim``; else nothing).

    The solid is built from thousands of per-row arrays below glibc's mmap threshold;
    freed, they leave the heap fragmented, and the process would keep their pages (about
    0.4 GB on a 740-pixel lens) while the mesh files are written.
    """
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL("libc.so.6").malloc_trim(0)
        except (OSError, AttributeError):  # pragma: no cover - not glibc
            pass
