"""The web server of the app: Starlette routes around :mod:`.engine` sessions, run by uvicorn.

Routes (all but the page and its static files need the tab's session token, which only
that tab learns, over its WebSocket):

===========================  =========================================================
``GET /``                    the page
``GET /static/{name}``       one of the files of :data:`STATIC` (a fixed whitelist)
``GET /api/health``          ``{"ready": bool}``: the engine has compiled its kernels
``WS /ws``                   one per tab: creates the session, sends its token, streams
                             the traced preview; closing it removes the session's folder
``GET /api/parameters``      the parameters with units, defaults and explanations
``POST /api/example``        ``{"name", "width"}`` → the inputs with their ranges
``POST /api/upload/{role}``  the raw bytes of one image (role ``intensity`` or ``cue``)
``POST /api/inputs``         ``{"cue_kind"}``: load the two uploads → the inputs
``POST /api/stereo``         ``{"width"}``: load the uploaded stereo pair (roles ``left``,
                             ``right``) → the left view and its estimated disparity
``POST /api/design``         the parameters → the live design preview
``GET /api/parallax``        ``?d=MM``: the ideal anaglyph at another lens-to-screen distance
``GET /api/lens3d``          the row outlines for the 3-D view (binary, see
                             :meth:`.engine.Session.lens3d`)
``GET /api/lens.zip``        the lens folder, zipped
===========================  =========================================================

Bad input answers ``400 {"error": message}`` with the engine's one-line message; anything
else ``500 {"error": "internal error ..."}`` with the traceback in the server's log only.
"""

from __future__ import annotations

import asyncio
import json
import logging
import shutil
import tempfile
import threading
import traceback
from contextlib import asynccontextmanager
from importlib import resources
from pathlib import Path

from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.middleware import Middleware
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response
from starlette.routing import Route, WebSocketRoute
from starlette.websockets import WebSocket, WebSocketDisconnect

from ..errors import InputError
from . import engine

__all__ = ["create_app", "serve", "STATIC", "MAX_SESSIONS", "LOOPBACK"]

log = logging.getLogger("anaglyph_caustics.app")

#: The files the server ever reads for a request: URL name → (file in the package,
#: media type). A request names a key, never a path.
STATIC = {
    "app.js": ("static/app.js", "text/javascript"),
    "app.css": ("static/app.css", "text/css"),
    "three.module.js": ("static/vendor/three/three.module.js", "text/javascript"),
    "three.core.js": ("static/vendor/three/three.core.js", "text/javascript"),
    "OrbitControls.js": ("static/vendor/three/OrbitControls.js", "text/javascript"),
    "three-LICENSE.txt": ("static/vendor/three/LICENSE", "text/plain; charset=utf-8"),
}
#: Tabs served at once (each holds a design, a geometry and a traced result in memory).
MAX_SESSIONS = 8
#: Host names of this machine's loopback interface.
LOOPBACK = ("127.0.0.1", "localhost", "::1", "[::1]")


def _package_file(rel: str) -> Path:
    return Path(str(resources.files("anaglyph_caustics.app").joinpath(rel)))


def _error(exc: Exception) -> JSONResponse:
    if isinstance(exc, InputError):
        return JSONResponse({"error": " ".join(str(exc).split())}, status_code=400)
    log.error("internal error:\n%s", "".join(traceback.format_exception(exc)))
    msg = " ".join(f"{type(exc).__name__}: {exc}".split())[:300]
    return JSONResponse({"error": f"internal error ({msg}); the server's log has the details"},
                        status_code=500)


class _State:
    """The server's sessions and working folder."""

    def __init__(self, root: Path | None = None, *, warm: bool = True):
        self.root = Path(root) if root is not None else Path(
            tempfile.mkdtemp(prefix="anaglyph-app-"))
        self.sessions: dict[str, engine.Session] = {}
        self.lock = threading.Lock()
        self.ready = threading.Event()
        self.warm_seconds = None
        self.warm = warm

    def new_session(self) -> engine.Session:
        with self.lock:
            if len(self.sessions) >= MAX_SESSIONS:
                raise InputError(f"this server already serves {MAX_SESSIONS} tabs; close one "
                                 "and reload")
            s = engine.Session(self.root)
            self.sessions[s.id] = s
            return s

    def drop(self, sid: str) -> None:
        with self.lock:
            s = self.sessions.pop(sid, None)
        if s is not None:
            s.close()

    def session(self, request: Request) -> engine.Session:
        sid = request.headers.get("x-session") or request.query_params.get("session", "")
        s = self.sessions.get(sid)
        if s is None:
            raise InputError("this tab's session has ended; reload the page")
        return s

    def close(self) -> None:
        for sid in list(self.sessions):
            self.drop(sid)
        shutil.rmtree(self.root, ignore_errors=True)


async def _json_body(request: Request, limit: int = 64 * 1024) -> dict:
    body = await _read_limited(request, limit)
    try:
        data = json.loads(body or b"{}")
    except ValueError:
        raise InputError("the request is not valid JSON; reload the page") from None
    if not isinstance(data, dict):
        raise InputError("the request must be a JSON object; reload the page")
    return data


async def _read_limited(request: Request, limit: int) -> bytes:
    n = request.headers.get("content-length")
    if n is not None and n.isdigit() and int(n) > limit:
        raise InputError(f"the upload is larger than {limit >> 20 or 1} MiB; give a smaller file")
    chunks, size = [], 0
    async for c in request.stream():
        size += len(c)
        if size > limit:
            raise InputError(f"the upload is larger than {limit >> 20 or 1} MiB; give a "
                             "smaller file")
        chunks.append(c)
    return b"".join(chunks)


def create_app(*, root: Path | None = None, warm: bool = True,
               allowed_hosts=None) -> Starlette:
    """Build the Starlette application.

    Parameters
    ----------
    root : Path, optional
        Folder under which every tab gets its working folder (default: a new temporary
        folder); removed, with everything in it, when the server stops.
    warm : bool
        Compile the kernels in the background at start (the page says when it is ready).
    allowed_hosts : sequence of str, optional
        Host names the server answers to (default: any). Bound to the loopback, the
        server answers only to loopback names, so that a web page elsewhere cannot reach
        it through a DNS name rebound to 127.0.0.1.
    """
    state = _State(root, warm=warm)

    def _warm():
        try:
            state.warm_seconds = engine.warm_up()
            log.info("engine ready (kernels compiled in %.1f s)", state.warm_seconds)
        except Exception:  # noqa: BLE001 - the page still works, only the first call is slow
            log.error("warm-up failed:\n%s", traceback.format_exc())
        finally:
            state.ready.set()

    @asynccontextmanager
    async def lifespan(app):
        if state.warm:
            threading.Thread(target=_warm, name="anaglyph-warm-up", daemon=True).start()
        else:
            state.ready.set()
        try:
            yield
        finally:
            state.close()

    async def page(request):
        html = _package_file("static/index.html").read_text(encoding="utf-8")
        return Response(html, media_type="text/html; charset=utf-8",
                        headers={"Cache-Control": "no-store"})

    async def static(request):
        entry = STATIC.get(request.path_params["name"])
        if entry is None:
            return JSONResponse({"error": "no such file"}, status_code=404)
        return FileResponse(_package_file(entry[0]), media_type=entry[1])

    async def health(request):
        return JSONResponse({"ready": state.ready.is_set(), "warm_s": state.warm_seconds,
                             "tabs": len(state.sessions)})

    async def parameters(request):
        try:
            spec = await run_in_threadpool(engine.parameter_spec)
        except Exception as exc:  # noqa: BLE001
            return _error(exc)
        return JSONResponse({"parameters": spec, "examples": _examples(),
                             "limits": {"upload_bytes": engine.MAX_UPLOAD_BYTES,
                                        "pixels": engine.MAX_PIXELS,
                                        "example_width": engine.MAX_EXAMPLE_WIDTH}})

    def _handler(fn):
        async def endpoint(request):
            try:
                s = state.session(request)
                return await fn(request, s)
            except Exception as exc:  # noqa: BLE001 - every error becomes a message
                return _error(exc)
        return endpoint

    async def example(request, s):
        d = await _json_body(request)
        s.cancel_trace()
        width = d.get("width", 200)
        width = int(width) if isinstance(width, (int, float)) and width == int(width) else width
        return JSONResponse(await run_in_threadpool(s.set_example, d.get("name"), width))

    async def upload(request, s):
        data = await _read_limited(request, engine.MAX_UPLOAD_BYTES)
        name = request.headers.get("x-filename", "")
        return JSONResponse(await run_in_threadpool(
            s.save_upload, request.path_params["role"], name, data))

    async def inputs(request, s):
        d = await _json_body(request)
        s.cancel_trace()
        return JSONResponse(await run_in_threadpool(s.set_uploaded,
                                                    d.get("cue_kind", "disparity")))

    async def stereo(request, s):
        d = await _json_body(request)
        s.cancel_trace()
        width = d.get("width", 200)
        width = int(width) if isinstance(width, (int, float)) and width == int(width) else width
        return JSONResponse(await run_in_threadpool(s.set_stereo, width))

    async def design(request, s):
        d = await _json_body(request)
        s.cancel_trace()
        return JSONResponse(await run_in_threadpool(s.update, d))

    async def parallax(request, s):
        return JSONResponse(await run_in_threadpool(s.parallax, request.query_params.get("d")))

    async def lens3d(request, s):
        data = await run_in_threadpool(s.lens3d)
        return Response(data, media_type="application/octet-stream")

    async def lens_zip(request, s):
        s.cancel_trace()
        path = await run_in_threadpool(s.lens_zip)
        name = "lens-" + ((s.source or {}).get("example") or "upload") + ".zip"
        return FileResponse(path, media_type="application/zip", filename=name)

    async def ws(websocket: WebSocket):
        origin = websocket.headers.get("origin")
        host = websocket.headers.get("host")
        if origin is not None and host is not None and origin.split("://", 1)[-1] != host:
            await websocket.close(code=1008)  # another site's page: refuse
            return
        await websocket.accept()
        try:
            s = state.new_session()
        except InputError as exc:
            await websocket.send_json({"type": "error", "error": str(exc)})
            await websocket.close()
            return
        loop = asyncio.get_running_loop()
        await websocket.send_json({"type": "hello", "session": s.id,
                                   "ready": state.ready.is_set()})
        runner = _TraceRunner(s, websocket, loop)
        s.cancel_trace = runner.cancel
        try:
            while True:
                msg = await websocket.receive_json()
                kind = msg.get("type") if isinstance(msg, dict) else None
                if kind == "trace":
                    runner.start(msg.get("photons"))
                elif kind == "cancel":
                    runner.cancel()
        except (WebSocketDisconnect, RuntimeError, ValueError):
            pass
        finally:
            runner.cancel()
            state.drop(s.id)

    h = _handler
    routes = [
        Route("/", page),
        Route("/static/{name}", static),
        Route("/api/health", health),
        Route("/api/parameters", parameters),
        Route("/api/example", h(example), methods=["POST"]),
        Route("/api/upload/{role}", h(upload), methods=["POST"]),
        Route("/api/inputs", h(inputs), methods=["POST"]),
        Route("/api/stereo", h(stereo), methods=["POST"]),
        Route("/api/design", h(design), methods=["POST"]),
        Route("/api/parallax", h(parallax)),
        Route("/api/lens3d", h(lens3d)),
        Route("/api/lens.zip", h(lens_zip)),
        WebSocketRoute("/ws", ws),
    ]
    middleware = []
    if allowed_hosts:
        middleware.append(Middleware(TrustedHostMiddleware, allowed_hosts=list(allowed_hosts)))
    app = Starlette(routes=routes, middleware=middleware, lifespan=lifespan)
    app.state.anaglyph = state
    return app


def _examples():
    from ..examples import EXAMPLES

    return [{"name": k, "description": v} for k, v in EXAMPLES.items()]


class _TraceRunner:
    """One tab's traced preview: a worker thread, cancelled by the next change."""

    def __init__(self, session, websocket, loop):
        self.session = session
        self.ws = websocket
        self.loop = loop
        self.generation = 0
        self.lock = threading.Lock()

    def cancel(self):
        with self.lock:
            self.generation += 1

    def start(self, photons=None):
        with self.lock:
            self.generation += 1
            gen = self.generation
        try:
            n = int(photons) if photons is not None else engine.TraceSettings().photons
        except (TypeError, ValueError):
            n = engine.TraceSettings().photons
        n = min(max(n, 10_000), 100_000_000)
        settings = engine.TraceSettings(photons=n)
        threading.Thread(target=self._run, args=(gen, settings), daemon=True,
                         name="anaglyph-trace").start()

    def _send(self, gen, msg):
        if gen != self.generation:
            return
        fut = asyncio.run_coroutine_threadsafe(self.ws.send_json(msg), self.loop)
        try:
            fut.result(timeout=30)
        except Exception:  # noqa: BLE001 - the tab has gone; the loop ends the session
            self.cancel()

    def _run(self, gen, settings):
        def cancelled():
            return gen != self.generation or self.session.closed

        try:
            self._send(gen, {"type": "trace-start", "of": settings.photons})
            self.session.trace(settings, cancelled, lambda m: self._send(gen, m))
            if cancelled():
                self._send_any({"type": "trace-cancelled"})
        except Exception as exc:  # noqa: BLE001 - shown in the page
            resp = _error(exc)
            self._send(gen, {"type": "trace-error", "error": json.loads(resp.body)["error"]})

    def _send_any(self, msg):
        if self.session.closed:
            return
        fut = asyncio.run_coroutine_threadsafe(self.ws.send_json(msg), self.loop)
        try:
            fut.result(timeout=30)
        except Exception:  # noqa: BLE001
            pass


def serve(host: str = "127.0.0.1", port: int = 8765, *, open_browser: bool = False,
          quiet: bool = False, log_level: str = "warning") -> None:
    """Run the app until interrupted (``anaglyph-caustics serve``).

    Parameters
    ----------
    host : str
        Interface to bind (default the loopback: only this machine can connect).
    port : int
        TCP port (0: any free one).
    open_browser : bool
        Open the page in the default web browser once the server listens.
    quiet : bool
        Print nothing (not even the address) unless something goes wrong.
    log_level : str
        uvicorn's log level.
    """
    import socket
    import webbrowser

    import uvicorn

    loopback = host in LOOPBACK
    sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host.strip("[]"), int(port)))
    except OSError as exc:
        sock.close()
        raise InputError(f"cannot listen on {host}:{port} ({exc.strerror}); choose another "
                         "--port or stop the program that uses it") from None
    port = sock.getsockname()[1]
    app = create_app(allowed_hosts=LOOPBACK if loopback else None)  # makes its folder
    shown = f"[{host.strip('[]')}]" if ":" in host else host
    url = f"http://{'127.0.0.1' if host in ('0.0.0.0', '::') else shown}:{port}/"
    if not quiet:
        print(f"anaglyph-caustics app: {url}  (working folder "
              f"{app.state.anaglyph.root}; Ctrl+C stops it)", flush=True)
    if not loopback:
        print("warning: listening on a network interface: anyone who can reach it can use "
              "the app", flush=True)
    if open_browser:
        threading.Timer(0.5, webbrowser.open, args=(url,)).start()
    config = uvicorn.Config(app, log_level=log_level, ws="auto", lifespan="on")
    server = uvicorn.Server(config)
    try:
        server.run(sockets=[sock])
    finally:
        app.state.anaglyph.close()
