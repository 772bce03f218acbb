"""Exception types shared by the whole package.

Every problem caused by what the user gave (a file, an image, a parameter) is raised as
:class:`InputError`, whose message names the problem and the fix in one line. The command
line turns it into exit code 2 without a traceback; anything else is an internal error
(exit code 1).
"""

from __future__ import annotations

__all__ = ["InputError", "GeometryError"]


class InputError(ValueError):
    """Bad input from the user: the message says what is wrong and how to fix it."""


class GeometryError(RuntimeError):
    """A lens solid or outline failed a validity check and was not written."""
