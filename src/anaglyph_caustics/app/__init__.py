"""The browser app, ``anaglyph-caustics serve``: design a lens by eye.

One local page (:mod:`.server`, Starlette + uvicorn, the ``[app]`` extra) on a warm engine
(:mod:`.engine`): pick an example or upload images, move the parameters and see the ideal
caustic within a fraction of a second, watch the photon-traced caustic sharpen, turn the
lens in 3-D, download every fabrication file. See ``docs/app.md``.

The web framework is imported only when the app starts, so the command line's other
commands do not pay for it.
"""

from __future__ import annotations

__all__ = ["serve", "create_app"]


def _need_extra():
    from ..errors import InputError

    try:
        import starlette  # noqa: F401
        import uvicorn  # noqa: F401
    except ImportError as exc:
        raise InputError(
            f"the app needs the [app] extra ({exc.name} is missing); install it with "
            "pip install 'anaglyph-caustics[app]'") from None


def serve(host: str = "127.0.0.1", port: int = 8765, *, open_browser: bool = False,
          quiet: bool = False, log_level: str = "warning") -> None:
    """Run the app until interrupted; see :func:`.server.serve`."""
    _need_extra()
    from .server import serve as _serve

    _serve(host, port, open_browser=open_browser, quiet=quiet, log_level=log_level)


def create_app(**kwargs):
    """Build the Starlette application; see :func:`.server.create_app`."""
    _need_extra()
    from .server import create_app as _create

    return _create(**kwargs)
