"""Benchmark of the browser app: slider-to-preview latency and the first traced image.

Starts ``anaglyph-caustics serve`` on 127.0.0.1 (a free port), waits until its engine is
warm, opens the page in headless Chromium (Playwright, Debian's ``/usr/bin/chromium``),
loads an example and then measures, in the page:

* **slider → preview**: from the ``input`` event of the S slider to the new preview in
  the page (request, ``relax_again``, ideal caustic, error maps, PNGs, decode), over
  ``--moves`` moves; and the same for ω^l and for a change that designs anew (the
  screen distance);
* **first traced image**: from the Trace button to the first streamed image in the page,
  and to the last (``--photons``);
* **slider → preview during a trace**: the same S move while a 20 M-photon trace runs,
  which the move cancels (it waits for the batch in flight).

Prints the median and the slowest of each, and the server's own time of the design
step. Never passes or fails on time.

    python benchmarks/bench_app.py [--example motorcycle] [--width 200] [--moves 10]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import statistics
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_ready(base, proc, timeout=900):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise SystemExit("the server stopped")
        try:
            with urllib.request.urlopen(base + "/api/health", timeout=5) as r:
                h = json.loads(r.read())
            if h["ready"]:
                return h
        except OSError:
            pass
        time.sleep(0.3)
    raise SystemExit("the server was not ready in time")


_MEASURE = """async ([id, value]) => {
  const n = window.__app.previews;
  const el = document.getElementById(id);
  const t0 = performance.now();
  el.value = value;
  el.dispatchEvent(new Event('input'));
  el.dispatchEvent(new Event('change'));
  while (window.__app.previews === n) await new Promise(r => setTimeout(r, 1));
  return performance.now() - t0;
}"""

_TRACE = """async () => {
  const n = window.__app.traceUpdates;
  const t0 = performance.now();
  document.getElementById('trace').click();
  while (window.__app.traceUpdates === n) await new Promise(r => setTimeout(r, 1));
  const first = performance.now() - t0;
  const s = document.getElementById('trace-status');
  while (!s.textContent.includes('done')) await new Promise(r => setTimeout(r, 5));
  return [first, performance.now() - t0, window.__app.traceUpdates - n];
}"""


def _stats(ms):
    return f"median {statistics.median(ms):6.0f} ms, slowest {max(ms):6.0f} ms (n = {len(ms)})"


def _server(pairs):
    wall = statistics.median(w for w, _ in pairs)
    cpu = statistics.median(c for _, c in pairs)
    return f"server median {wall:.0f} ms wall, {cpu:.0f} ms CPU"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--example", default="motorcycle")
    p.add_argument("--width", type=int, default=200)
    p.add_argument("--moves", type=int, default=10)
    p.add_argument("--photons", default="4000000", choices=("1000000", "4000000", "20000000"))
    args = p.parse_args(argv)
    from playwright.sync_api import sync_playwright

    print(f"app benchmark: {args.example} at {args.width} px; "
          f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.2f}")
    port = _free_port()
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(REPO / "src")] + [q for q in os.environ.get("PYTHONPATH", "").split(os.pathsep)
                               if q]))
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "anaglyph_caustics.cli", "serve",
                             "--port", str(port)], env=env, stdout=subprocess.DEVNULL)
    base = f"http://127.0.0.1:{port}"
    try:
        h = _wait_ready(base, proc)
        print(f"server ready after {time.perf_counter() - t0:.1f} s "
              f"(kernel warm-up {h['warm_s']:.1f} s)")
        with sync_playwright() as pw:
            b = pw.chromium.launch(executable_path="/usr/bin/chromium",
                                   args=["--no-sandbox"])
            page = b.new_page(viewport={"width": 1400, "height": 1000})
            page.set_default_timeout(600_000)
            page.goto(base + "/")
            page.wait_for_function("window.__app.ready")
            page.select_option("#example", args.example)
            page.fill("#example-width", str(args.width))
            page.click("#load-example")
            page.wait_for_function("window.__app.previews >= 1")
            server_ms = []

            def moves(el, values):
                out = []
                for v in values:
                    out.append(page.evaluate(_MEASURE, [el, str(v)]))
                    fig = page.inner_text("#figures")
                    tail = fig.rsplit("design time", 1)[1].split()
                    server_ms.append((float(tail[0]), float(tail[3])))  # wall, CPU ms
                return out

            page.evaluate(_MEASURE, ["p-overall_intensity", "1.05"])  # the first relax
            s_vals = [round(1.1 + 0.1 * k, 2) for k in range(args.moves)]
            s_ms = moves("p-overall_intensity", s_vals)
            s_server = list(server_ms)
            server_ms.clear()
            w_ms = moves("p-error_balance", [round(0.85 + 0.01 * k, 3)
                                             for k in range(args.moves)])
            z_ms = moves("p-screen_distance_mm", [190 + k for k in range(max(3, args.moves
                                                                              // 2))])
            z_server = server_ms[-len(z_ms):]
            page.select_option("#photons", args.photons)
            first, last, updates = page.evaluate(_TRACE)
            # a change while a long trace runs: it waits for the batch in flight
            page.select_option("#photons", "20000000")
            busy_ms = []
            for k in range(max(3, args.moves // 2)):
                n = page.evaluate("window.__app.traceUpdates")
                page.click("#trace")
                page.wait_for_function(f"window.__app.traceUpdates > {n + 1}")
                busy_ms.append(page.evaluate(_MEASURE, ["p-overall_intensity",
                                                        str(round(1.2 + 0.1 * k, 2))]))
            b.close()
    finally:
        proc.terminate()
        proc.wait(timeout=60)
    print(f"slider S → preview in the page:   {_stats(s_ms)}; {_server(s_server)}")
    print(f"slider ω^l → preview in the page: {_stats(w_ms)}")
    print(f"screen distance (a new design):   {_stats(z_ms)}; {_server(z_server)}")
    print(f"trace {int(args.photons):,} photons: first image after {first:.0f} ms, all "
          f"after {last / 1000:.1f} s, {updates} images")
    print(f"slider S → preview while a trace runs (cancelled): {_stats(busy_ms)}")


if __name__ == "__main__":
    main()
