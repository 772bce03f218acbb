"""The browser app (``anaglyph-caustics serve``), driven in headless Chromium.

One server per module, started as the user starts it (the ``serve`` command) on
127.0.0.1 and a free port, stopped at the end (the test checks that its working folders
are gone then). The page is driven through Playwright with Debian's ``chromium``.

``UPDATE_SCREENSHOTS=1 pytest tests/test_app.py`` rewrites ``docs/img/app.png``.
"""

import io
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
import zipfile
from pathlib import Path

import numpy as np
import pytest
from playwright.sync_api import sync_playwright

CHROMIUM = "/usr/bin/chromium"
REPO = Path(__file__).resolve().parents[1]
#: Kernel compilation on a fresh machine (no numba cache) takes minutes on 2 cores.
READY_TIMEOUT_S = 900
#: Any one step of the page (a design, a traced batch, the lens folder) stays far below it.
STEP_TIMEOUT_MS = 240_000

pytestmark = pytest.mark.chromium


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _get(url, headers=None, data=None, method=None):
    req = urllib.request.Request(url, headers=headers or {}, data=data, method=method)
    try:
        with urllib.request.urlopen(req, timeout=60) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.read()


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    port = _free_port()
    log = tmp_path_factory.mktemp("serve") / "serve.log"
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(REPO / "src")] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    with open(log, "w") as fh:
        proc = subprocess.Popen(
            [sys.executable, "-m", "anaglyph_caustics.cli", "serve", "--port", str(port)],
            stdout=fh, stderr=subprocess.STDOUT, env=env)
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + READY_TIMEOUT_S
    root = None
    try:
        while True:
            if proc.poll() is not None:
                pytest.fail(f"the server stopped:\n{log.read_text()[-3000:]}")
            if root is None:
                m = re.search(r"working folder (\S+);", log.read_text())
                root = Path(m.group(1)) if m else None
            try:
                status, body = _get(base + "/api/health")
                if status == 200 and json.loads(body)["ready"]:
                    break
            except OSError:
                pass
            if time.monotonic() > deadline:
                pytest.fail(f"the server was not ready in {READY_TIMEOUT_S} s")
            time.sleep(0.5)
        assert root is not None and root.is_dir(), log.read_text()
        yield {"url": base + "/", "base": base, "root": root, "proc": proc, "log": log}
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    assert not root.exists(), "the server left its working folder behind"


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=[
            "--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader"])
        yield b
        b.close()


class Page:
    """A tab of the app, with its console errors collected."""

    def __init__(self, browser, url):
        self.page = browser.new_page(viewport={"width": 1400, "height": 1000},
                                     accept_downloads=True)
        self.page.set_default_timeout(STEP_TIMEOUT_MS)
        self.console_errors = []
        self.page.on("console", lambda m: m.type == "error" and self.console_errors.append(
            m.text))
        self.page.on("pageerror", lambda e: self.console_errors.append(str(e)))
        self.page.goto(url)
        self.page.wait_for_function("window.__app.ready")

    def value(self, expr):
        return self.page.evaluate(expr)

    def wait(self, expr):
        self.page.wait_for_function(expr)

    def load_example(self, name, width):
        n = self.value("window.__app.previews")
        self.page.select_option("#example", name)
        self.page.fill("#example-width", str(width))
        self.page.click("#load-example")
        self.wait(f"window.__app.previews > {n}")

    def set_range(self, selector, value):
        self.page.eval_on_selector(
            selector, "(el, v) => { el.value = v; el.dispatchEvent(new Event('input')); }",
            value)


@pytest.fixture(scope="module")
def tab(server, browser):
    t = Page(browser, server["url"])
    t.load_example("circle", 48)
    yield t
    t.page.close()


def test_page_loads_without_console_errors_and_shows_the_inputs(tab):
    assert tab.console_errors == []
    assert tab.page.is_hidden("#error")
    # the inputs with their ranges, the parameters with units and explanations
    assert re.search(r"intensity 48×48 px, [\d.]+ … [\d.]+", tab.page.inner_text(
        "#in-intensity-range"))
    assert "disparity" in tab.page.inner_text("#in-cue-range")
    label = tab.page.inner_text("label[for=p-screen_distance_mm]")
    assert "(mm)" in label
    assert "z_h" in tab.page.get_attribute("label[for=p-screen_distance_mm] .info", "title")
    assert tab.page.input_value("#p-overall_intensity") == "1"
    assert tab.page.input_value("#p-error_balance") == "0.9"
    for img in ("pv-anaglyph", "pv-red", "pv-cyan", "pv-ierr", "pv-derr", "pv-parallax"):
        assert tab.page.get_attribute(f"#{img}", "src").startswith("data:image/png;base64,")
    assert "overlaps" in tab.page.inner_text("#figures")


def test_moving_the_s_slider_changes_the_preview(tab):
    before = tab.page.get_attribute("#pv-anaglyph", "src")
    figures = tab.page.inner_text("#figures")
    n = tab.value("window.__app.previews")
    tab.set_range("#p-overall_intensity", "2")
    tab.wait(f"window.__app.previews > {n}")
    assert tab.page.get_attribute("#pv-anaglyph", "src") != before
    assert tab.page.inner_text("#figures") != figures
    assert tab.page.inner_text("#p-overall_intensity-value") == "2.00"
    # the parallax slider moves the lens: another picture of the same prisms
    par = tab.page.get_attribute("#pv-parallax", "src")
    tab.set_range("#parallax", "0.85")
    tab.wait("document.getElementById('pv-parallax').dataset.distanceMm === '170'")
    assert tab.page.get_attribute("#pv-parallax", "src") != par
    assert tab.page.inner_text("#parallax-mm") == "170 mm"
    assert tab.console_errors == []


def test_a_trace_streams_progressive_images_and_its_figures(tab):
    tab.page.select_option("#photons", "1000000")
    seen = []
    tab.page.expose_function("__record", lambda src: seen.append(src))
    tab.page.evaluate("""() => new MutationObserver(() => window.__record(
        document.getElementById('tr-anaglyph').src)).observe(
        document.getElementById('tr-anaglyph'), {attributes: true})""")
    n = tab.value("window.__app.traceUpdates")
    tab.page.click("#trace")
    tab.wait("document.getElementById('trace-status').textContent.includes('done')")
    updates = tab.value("window.__app.traceUpdates") - n
    assert updates >= 2
    assert len(set(seen)) >= 2  # the image was replaced by a sharper one
    assert tab.value("document.getElementById('trace-progress').value") == 1
    text = tab.page.inner_text("#trace-figures")
    assert "light reaching the screen" in text and "intensity correlation" in text
    assert tab.page.is_visible("#tr-parallax-row")
    assert tab.console_errors == []


def test_typed_numbers_count_once_complete(tab):
    n = tab.value("window.__app.previews")
    tab.page.fill("#p-screen_distance_mm", "19")  # on the way to 190: no preview, no error
    tab.page.wait_for_timeout(300)
    assert tab.value("window.__app.previews") == n and tab.page.is_hidden("#error")
    tab.page.fill("#p-screen_distance_mm", "5")
    tab.page.press("#p-screen_distance_mm", "Enter")  # a complete value out of range
    tab.page.wait_for_selector("#error:not([hidden])")
    assert "screen distance mm must lie between 20 and 2000" in tab.page.inner_text("#error")
    tab.page.fill("#p-screen_distance_mm", "200")
    tab.page.press("#p-screen_distance_mm", "Enter")
    tab.wait(f"window.__app.previews > {n}")
    assert tab.page.is_hidden("#error")
    # the refused value was one 400 answer, which Chromium logs; nothing else
    assert len(tab.console_errors) == 1 and "status of 400" in tab.console_errors[0]
    tab.console_errors.clear()


def test_a_change_cancels_the_running_trace(tab):
    tab.page.select_option("#photons", "20000000")
    tab.page.click("#trace")
    n = tab.value("window.__app.traceUpdates")
    tab.wait(f"window.__app.traceUpdates > {n}")
    m = tab.value("window.__app.previews")
    tab.set_range("#p-error_balance", "0.8")
    c = tab.value("window.__app.traceCancelled")
    tab.set_range("#p-error_balance", "0.8")
    tab.wait(f"window.__app.previews > {m} && window.__app.traceCancelled > {c}")
    assert "done" not in tab.page.inner_text("#trace-status")


def test_trace_after_each_change_starts_by_itself(tab):
    tab.page.select_option("#photons", "1000000")
    tab.page.check("#auto-trace")
    n = tab.value("window.__app.traceUpdates")
    tab.set_range("#p-error_balance", "0.8")  # the same value: a new preview all the same
    tab.wait(f"window.__app.traceUpdates > {n}")
    tab.page.uncheck("#auto-trace")
    tab.wait("document.getElementById('trace-status').textContent.includes('done')")
    assert tab.console_errors == []


def test_the_lens_in_3d_with_its_dimensions_and_a_row_close_up(tab):
    n, e = tab.value("window.__app.lensShown"), tab.value("window.__app.errors")
    tab.page.click("#show-3d")
    tab.wait(f"window.__app.lensShown > {n} || window.__app.errors > {e}")
    assert tab.page.is_hidden("#error"), tab.page.inner_text("#error")
    text = tab.page.inner_text("#lens-figures")
    for word in ("size", "rows", "laser-cutter sheets", "mass", "g ("):
        assert word in text
    path = tab.page.get_attribute("#profile-path", "d")
    assert path.startswith("M") and path.count("L") > 50  # prisms and zigzag teeth
    # the 3-D canvas was drawn (WebGL, in software here), or the page said why not
    drawn = tab.value("""() => { const c = document.getElementById('three');
        const gl = c.getContext('webgl2') || c.getContext('webgl');
        if (!gl) return 'no webgl';
        const px = new Uint8Array(4 * 64 * 64);
        gl.readPixels(c.width / 2 - 32, c.height / 2 - 32, 64, 64, gl.RGBA, gl.UNSIGNED_BYTE, px);
        const first = px.slice(0, 4).join();
        for (let i = 0; i < px.length; i += 4) {
            if (px.slice(i, i + 4).join() !== first) return 'drawn';
        }
        return 'blank'; }""")
    assert drawn == "drawn"
    assert tab.console_errors == []


def test_download_the_lens_folder_as_zip(tab, tmp_path):
    with tab.page.expect_download(timeout=STEP_TIMEOUT_MS) as dl:
        tab.page.click("#download-zip")
    path = tmp_path / "lens.zip"
    dl.value.save_as(path)
    assert dl.value.suggested_filename == "lens-circle.zip"
    with zipfile.ZipFile(path) as zf:
        names = set(zf.namelist())
        for f in ("lens.json", "run.json", "preview.png", "report.html", "rows.svg",
                  "rows.dxf", "lens.stl", "lens.3mf", "lens.ply", "lens.obj"):
            assert f"lens-circle/{f}" in names
        lens = json.loads(zf.read("lens-circle/lens.json"))
        run = json.loads(zf.read("lens-circle/run.json"))
        # the automatic trace of this design finished: its simulation is in the folder
        metrics = json.loads(zf.read("lens-circle/simulation/metrics.json"))
        assert metrics["photons"]["emitted"] == 1_000_000
        assert "simulated caustic" in zf.read("lens-circle/report.html").decode()
    design = run["parameters"]["design"]
    # the page's values, in SI: S = 2, ω^l = 0.8, caustic 200 mm wide over 48 px
    assert design["overall_intensity_S"] == 2.0
    assert design["error_balance_omega_l"] == 0.8
    np.testing.assert_allclose(design["setup"]["pixel_size_m"], 0.2 / 48)
    assert "geometry" in lens
    assert tab.console_errors == []


def test_a_bad_upload_shows_a_message_not_a_stack_trace(tab, tmp_path):
    bad = tmp_path / "photo.png"
    bad.write_bytes(b"this is not a PNG file")
    cue = tmp_path / "cue.npy"
    np.save(cue, np.zeros((8, 8)))
    tab.page.set_input_files("#upload-intensity", str(bad))
    tab.page.set_input_files("#upload-cue", str(cue))
    tab.page.click("#use-uploads")
    tab.page.wait_for_selector("#error:not([hidden])")
    msg = tab.page.inner_text("#error")
    assert "photo.png" in msg and "cannot be read" in msg
    assert "Traceback" not in msg and str(tmp_path) not in msg
    # too many pixels: refused before the image is decoded, with the limit and the fix
    big = tmp_path / "big.npy"
    np.save(big, np.zeros((600, 800)))
    tab.page.set_input_files("#upload-intensity", str(big))
    tab.page.set_input_files("#upload-cue", str(big))
    tab.page.click("#use-uploads")
    tab.page.wait_for_function(
        "document.getElementById('error').textContent.includes('resize')")
    # a good pair is then accepted and designed
    inten = tmp_path / "inten.npy"
    np.save(inten, np.full((16, 24), 0.5))
    disp = tmp_path / "disp.npy"
    np.save(disp, np.tile(np.linspace(0, 1, 24), (16, 1)))
    n = tab.value("window.__app.previews")
    tab.page.set_input_files("#upload-intensity", str(inten))
    tab.page.set_input_files("#upload-cue", str(disp))
    tab.page.click("#use-uploads")
    tab.wait(f"window.__app.previews > {n}")
    assert tab.page.is_hidden("#error")
    assert "24×16 px" in tab.page.inner_text("#in-intensity-range")


def test_a_stereo_pair_upload_designs_from_the_left_view(tab, tmp_path):
    import imageio.v3 as iio
    from skimage import data, transform

    left, right, _ = data.stereo_motorcycle()
    shape = (left.shape[0] // 4, left.shape[1] // 4)
    for name, v in (("left.png", left), ("right.png", right)):
        iio.imwrite(tmp_path / name,
                    (transform.resize(v, shape, anti_aliasing=True) * 255).astype(np.uint8))
    tab.page.fill("#example-width", "48")
    n = tab.value("window.__app.previews")
    tab.page.set_input_files("#upload-left", str(tmp_path / "left.png"))
    tab.page.set_input_files("#upload-right", str(tmp_path / "right.png"))
    tab.page.click("#use-stereo")
    tab.wait(f"window.__app.previews > {n}")
    assert tab.page.is_hidden("#error")
    assert "48×" in tab.page.inner_text("#in-intensity-range")
    assert "disparity" in tab.page.inner_text("#in-cue-range")
    # one view alone is refused with a message
    tab.page.set_input_files("#upload-right", [])
    tab.page.click("#use-stereo")
    tab.page.wait_for_selector("#error:not([hidden])")
    assert "right view" in tab.page.inner_text("#error")


def test_two_tabs_have_their_own_sessions_and_folders(server, browser):
    before = set(server["root"].iterdir())
    a = Page(browser, server["url"])
    b = Page(browser, server["url"])
    folders = set(server["root"].iterdir()) - before
    assert len(folders) == 2
    # a request without the tab's token sees nothing
    status, body = _get(server["base"] + "/api/parallax?d=200")
    assert status == 400 and b"session has ended" in body
    a.load_example("circle", 24)
    status, body = _get(server["base"] + "/api/health")
    assert json.loads(body)["tabs"] >= 2
    assert b.page.get_attribute("#pv-anaglyph", "src") in (None, "")  # b saw none of a's work
    a.page.close()
    deadline = time.monotonic() + 30
    while any(f.exists() for f in folders) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert sum(f.exists() for f in folders) == 1  # the closed tab's folder is gone
    b.page.close()


def test_the_server_reads_only_its_whitelist_and_answers_only_to_loopback(server):
    base = server["base"]
    assert _get(base + "/static/three.module.js")[0] == 200
    assert b"MIT" in _get(base + "/static/three-LICENSE.txt")[1]
    for name in ("..%2Fengine.py", "app.js%00", "../server.py", "index.html"):
        assert _get(base + "/static/" + name)[0] == 404
    status, _ = _get(base + "/api/health", headers={"Host": "attacker.example:80"})
    assert status == 400
    # an upload above the limit is refused from its length, before it is read
    status, body = _get(base + "/api/upload/intensity", method="POST", data=b"x" * 10,
                        headers={"Content-Length": str(64 << 20), "X-Session": "nope"})
    assert status == 400 and b"error" in body


def test_the_page_needs_no_network(server):
    html = _get(server["url"])[1].decode()
    js = _get(server["base"] + "/static/app.js")[1].decode()
    for text in (html, js):
        assert not re.search(r"(src|href)=[\"']?(https?:)?//", text)
        assert "cdn" not in text.lower().replace("cdata", "")


def test_screenshot_for_the_readme(server, browser, tmp_path):
    t = Page(browser, server["url"])
    t.load_example("motorcycle", 200)
    t.page.click("#show-3d")
    t.wait("window.__app.lensShown >= 1")
    t.page.select_option("#photons", "4000000")
    t.page.click("#trace")
    t.wait("document.getElementById('trace-status').textContent.includes('done')")
    assert t.console_errors == []
    t.page.evaluate("window.scrollTo(0, 0)")
    update = os.environ.get("UPDATE_SCREENSHOTS") == "1"
    out = REPO / "docs" / "img" / "app.png" if update else tmp_path / "app.png"
    t.page.set_viewport_size({"width": 1400, "height": 1800})
    t.page.screenshot(path=str(out), timeout=STEP_TIMEOUT_MS)
    from PIL import Image

    with Image.open(io.BytesIO(out.read_bytes())) as im:
        assert im.size == (1400, 1800)
        assert np.unique(np.asarray(im.convert("L"))).size > 50  # pictures, not a blank page
    t.page.close()
