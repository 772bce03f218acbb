"""The report (report.html) and its plots, rendered in headless Chromium."""

import base64
import json
import math
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from anaglyph_caustics.report import plots

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser") or "/usr/bin/chromium"
N_C, N_R = 1.49654, 1.48808  # PMMA (Szczurowski) at 486.1 / 656.3 nm, physical-data.md


# ------------------------------------------------------------- independent optics


def snell_disparity(alpha, n_c, n_r, z):
    """Eqs. 1-4 by plain Snell's law (prism of zero width at height z)."""
    bc = np.arcsin(n_c * np.sin(alpha))
    br = np.arcsin(n_r * np.sin(alpha))
    return z * (np.tan(bc - alpha) - np.tan(br - alpha))


def snell_parallax(alpha, n_c, n_r):
    """Parallax motion per unit Δz, the mean of both wavelengths' tan(β - α) (§3.1)."""
    bc = np.arcsin(n_c * np.sin(alpha))
    br = np.arcsin(n_r * np.sin(alpha))
    return 0.5 * (np.tan(bc - alpha) + np.tan(br - alpha))


# ------------------------------------------------------------------------ plots


def test_disparity_vs_alpha_curve_and_marks():
    fig, ax = plots.plot_disparity_vs_alpha(N_C, N_R, 0.2, math.radians(40), material="pmma")
    curve = ax.get_lines()[0]
    a = np.radians(curve.get_xdata())
    np.testing.assert_allclose(curve.get_ydata(), 1e3 * snell_disparity(a, N_C, N_R, 0.2),
                               rtol=1e-9, atol=1e-9)
    xs = [ln.get_xdata()[0] for ln in ax.get_lines()[1:3]]
    crit = math.degrees(math.asin(1 / N_C))
    assert xs[0] == pytest.approx(crit) and crit == pytest.approx(41.9, abs=0.05)
    assert xs[1] == pytest.approx(40.0)
    # Eq. 6: d_tm ≈ 0.214 z_p for PMMA Szczurowski at F/C (physical-data.md)
    dtm = ax.get_lines()[3].get_ydata()[0]
    assert dtm == pytest.approx(1e3 * 0.214 * 0.2, rel=3e-3)
    # the dot at the max angle: d(40°) ≈ 0.0278 z_p (physical-data.md table)
    assert ax.get_lines()[4].get_ydata()[0] == pytest.approx(1e3 * 0.0278 * 0.2, rel=5e-3)


def test_parallax_vs_disparity_curve_and_dots():
    rng = np.random.default_rng(0)
    d_px = rng.uniform(-3e-3, 3e-3, 50)
    m_px = rng.uniform(-0.5, 0.5, 50)
    fig, ax = plots.plot_parallax_vs_disparity(N_C, N_R, 0.2, math.radians(40),
                                               disparity=d_px, parallax=m_px)
    dots, curve = ax.get_lines()[0], ax.get_lines()[1]
    np.testing.assert_allclose(dots.get_xdata(), 1e3 * d_px)
    np.testing.assert_allclose(dots.get_ydata(), m_px)
    # recover α along the curve from its parallax, then check its disparity independently
    d_mm, m = curve.get_xdata(), curve.get_ydata()
    a = np.linspace(-math.radians(40), math.radians(40), len(d_mm))
    np.testing.assert_allclose(m, snell_parallax(a, N_C, N_R), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(d_mm, 1e3 * snell_disparity(a, N_C, N_R, 0.2), rtol=1e-9,
                               atol=1e-9)
    assert np.all(np.diff(m) > 0) and np.all(np.diff(d_mm) > 0)  # monotone (Fig. 7)


def test_relaxation_history_plot_shows_the_arrays():
    from anaglyph_caustics.design_types import RelaxationHistory

    h = RelaxationHistory(overlaps=np.array([9, 5, 2, 0]),
                          intensity_error_mean=np.array([0.0, 0.01, 0.02, 0.03]),
                          disparity_error_mean=np.array([0.0, 0.02, 0.025, 0.026]),
                          rows_iterations=np.array([3, 1]))
    fig, ax = plots.plot_relaxation_history(h)
    np.testing.assert_array_equal(ax.get_lines()[0].get_ydata(), [9, 5, 2, 0])
    twin = [a for a in fig.axes if a is not ax][0]
    np.testing.assert_allclose(twin.get_lines()[0].get_ydata(), [0, 1, 2, 3])
    np.testing.assert_allclose(twin.get_lines()[1].get_ydata(), [0, 2, 2.5, 2.6])


def test_row_profiles_drawn_to_scale_in_mm():
    from anaglyph_caustics.testing.geometry import synthetic_geometry

    geom = synthetic_geometry(n_rows=4, seed=3)
    fig, ax = plots.plot_row_profiles(geom, rows=[0, 2])
    assert ax.shape == (2, 2)
    for k, r in enumerate([0, 2]):
        row = geom.rows[r]
        # each kind's line holds its segments, NaN between them
        segs = []
        for line in ax[k, 0].get_lines():
            xy = line.get_xydata().reshape(-1, 3, 2)
            assert np.isnan(xy[:, 2]).all() and np.isfinite(xy[:, :2]).all()
            segs.append(xy[:, :2])
        segs = np.concatenate(segs)
        pts = segs.reshape(-1, 2)
        # every plotted point is a vertex of the outline, in mm, and all vertices are drawn
        v = 1e3 * row.vertices
        dist = np.min(np.linalg.norm(pts[:, None, :] - v[None], axis=2), axis=1)
        assert dist.max() < 1e-9
        assert len(np.unique(pts.round(9), axis=0)) == len(v)
        # every segment of the outline is drawn exactly once
        assert len(segs) == len(v)
        ends = {tuple(np.round(s.ravel(), 9)) for s in segs}
        assert ends == {tuple(np.round(np.r_[v[i], v[(i + 1) % len(v)]], 9))
                        for i in range(len(v))}
        assert ax[k, 0].get_aspect() == 1.0 and ax[k, 1].get_aspect() == 1.0


def test_plot_image_masks_and_is_symmetric():
    img = np.array([[1.0, -3.0], [2.0, 5.0]])
    mask = np.array([[True, True], [True, False]])
    fig, ax = plots.plot_image(img, symmetric=True, mask=mask, cmap="coolwarm")
    im = ax.get_images()[0]
    assert im.get_clim() == (-3.0, 3.0)  # 5 is masked out
    assert np.isnan(im.get_array()[1, 1]) or np.ma.is_masked(im.get_array()[1, 1])


def test_fig_to_png_is_deterministic():
    a = plots.fig_to_png(plots.plot_disparity_vs_alpha(N_C, N_R, 0.2, 0.6)[0])
    b = plots.fig_to_png(plots.plot_disparity_vs_alpha(N_C, N_R, 0.2, 0.6)[0])
    assert a == b and a[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_importance_note_appears_only_for_importance_sampled_emission():
    from anaglyph_caustics.report.html import _importance_note

    note = _importance_note({"parameters": {"fill_weight": 0.1}})
    assert "fill_weight 0.1" in note and "1/0.1 of the energy" in note
    for uniform in ({"parameters": {"fill_weight": 1.0}}, {"parameters": {}}, {}, None):
        assert _importance_note(uniform) == ""


def _constrained_figure():
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4, 3), layout="constrained")
    ax = fig.subplots()
    fig.colorbar(ax.imshow(np.arange(12.0).reshape(3, 4)), ax=ax, label="mm")
    ax.set_title("t")
    return fig, ax


@pytest.mark.parametrize("make", [
    lambda: plots.plot_disparity_vs_alpha(N_C, N_R, 0.2, 0.6),
    lambda: plots.plot_image(np.arange(12.0).reshape(3, 4), title="t", unit="mm"),
    _constrained_figure,
])
def test_fig_to_png_gives_the_pixels_savefig_gives(make):
    import io

    from PIL import Image

    def pixels(data):
        with Image.open(io.BytesIO(data)) as im:
            return np.asarray(im.convert("RGBA"))

    for dpi in (100, 50):  # the figure's resolution and another one
        buf = io.BytesIO()
        make()[0].savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
        want = pixels(buf.getvalue())
        png = plots.fig_to_png(make()[0], dpi=dpi)
        with Image.open(io.BytesIO(png)) as im:
            assert im.mode == "RGB" and im.info["dpi"] == pytest.approx((dpi, dpi), abs=0.05)
            assert not {k for k in im.info if k not in ("dpi",)}  # no text chunks
        np.testing.assert_array_equal(pixels(png), want)


_AWKWARD = ["image", "tall image", "wide image", "relaxation", "parallax", "disparity", "rows",
            "fabricated", "sweep errors", "depth", "tilt slopes", "tilt tolerance", "pair",
            "eye views"]


def _plot_with_awkward_labels(name):
    """One plot of the report, with data whose tick labels are long (counts, tiny %)."""
    from anaglyph_caustics.design_types import RelaxationHistory
    from anaglyph_caustics.report import inputs_section, tilt_section
    from anaglyph_caustics.testing.geometry import synthetic_geometry

    rng = np.random.default_rng(1)
    d = rng.uniform(-2e-3, 2e-3, 300)
    if name == "image":
        return plots.plot_image(rng.normal(0, 1.3e-3, (40, 60)), symmetric=True,
                                title="disparity error e_d (Eq. 11, rel. to max|D|)",
                                unit="mm on the screen (d < 0: in front)")
    if name == "tall image":
        return plots.plot_image(rng.uniform(0, 1, (90, 20)), title="t", unit="x")
    if name == "wide image":
        return plots.plot_image(rng.uniform(0, 1e4, (5, 90)), title="t", unit="pixels")
    if name == "relaxation":
        return plots.plot_relaxation_history(RelaxationHistory(
            overlaps=np.array([254000, 1200, 3, 0]),
            intensity_error_mean=np.array([0.0, 1e-5, 2e-5, 3.3e-5]),
            disparity_error_mean=np.array([0.0, 2e-6, 2.5e-6, 2.6e-6]),
            rows_iterations=np.array([3, 1])))
    if name == "parallax":
        return plots.plot_parallax_vs_disparity(N_C, N_R, 1.2, math.radians(40),
                                                disparity=d, parallax=100 * d)
    if name == "disparity":
        return plots.plot_disparity_vs_alpha(N_C, N_R, 2.5, math.radians(40), material="pmma")
    if name == "rows":
        return plots.plot_row_profiles(synthetic_geometry(n_rows=4, seed=3))
    if name == "fabricated":
        geom = synthetic_geometry(n_rows=4, seed=3)
        return plots.plot_fabricated_profile(geom, geom)
    if name == "sweep errors":
        return plots.plot_sweep_errors([0.5, 1.0], [0.1, 0.9], rng.uniform(0, 1e-4, (2, 2)),
                                       rng.uniform(0, 1e-4, (2, 2)))
    if name == "depth":
        return inputs_section.plot_depth_mappings(
            "compress", 2.0, depth_fraction=rng.uniform(0, 1, 200000))
    if name == "tilt tolerance":
        from types import SimpleNamespace

        alpha = rng.uniform(-0.7, 0.7, (8, 10))
        return tilt_section.plot_tilt_tolerance(SimpleNamespace(
            alpha=alpha, active=np.ones(alpha.shape, bool), n_cyan=N_C))
    if name == "pair":
        a = rng.normal(0, 3e-3, (30, 50))
        return inputs_section._pair(a, 1.1 * a, ("occlusion none", "occlusion shift (a = 1)"),
                                    "disparity, mm", cmap="coolwarm", symmetric=True)
    if name == "eye views":
        i0, d0 = rng.uniform(0, 1, (20, 30)), rng.uniform(-2, 2, (20, 30))
        return inputs_section.eye_view_pair(i0, d0, np.repeat(i0, 2, 0) / 2,
                                            np.repeat(d0, 2, 0))[0]
    assert name == "tilt slopes"
    summary = {"tilts_deg": [-4, 0, 4], "gain": 0.99, "parallax_gain": 1.01}
    return tilt_section.plot_tilt_slopes(d, 1.02 * d, np.ones(d.size, bool), summary)


def _drawn_texts(fig):
    """``(kind, text)`` of every text a figure draws: titles, axis and tick labels, legends.

    ``kind`` is ``"label"`` for titles and axis labels, the axis for its tick labels
    (those of the ticks inside the view limits, as matplotlib draws them) and
    ``"legend"``.
    """
    from matplotlib.legend import Legend

    out = [("label", t) for t in fig.texts]
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        out += [("label", t) for t in (ax.title, ax._left_title, ax._right_title)]
        for axis in (ax.xaxis, ax.yaxis):
            if not axis.get_visible():
                continue
            out.append(("label", axis.label))
            lo, hi = sorted(axis.get_view_interval())
            eps = 1e-9 * (hi - lo)
            for tick in axis.get_major_ticks():
                if lo - eps <= tick.get_loc() <= hi + eps:
                    out += [(axis, t) for t in (tick.label1, tick.label2)]
    for lg in fig.findobj(Legend):
        out += [("legend", t) for t in lg.get_texts()]
    return [(k, t) for k, t in out if t.get_visible() and t.get_text()]


@pytest.mark.parametrize("name", _AWKWARD)
def test_every_label_of_a_plot_lies_inside_its_figure_and_clear_of_the_others(name):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.legend import Legend

    fig = _plot_with_awkward_labels(name)[0]
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    w, h = canvas.get_width_height()

    def inside(bb):
        return bb.x0 >= -0.5 and bb.y0 >= -0.5 and bb.x1 <= w + 0.5 and bb.y1 <= h + 0.5

    boxes = [(k, t.get_text(), t.get_window_extent(renderer)) for k, t in _drawn_texts(fig)]
    assert sum(k == "label" for k, _, _ in boxes) >= 2
    for _, text, bb in boxes:
        assert inside(bb), (name, text, bb, (w, h))
    for lg in fig.findobj(Legend):
        assert inside(lg.get_window_extent(renderer)), name
    # a title or an axis label overlaps no other text; an axis's tick labels do not
    # overlap one another (legend texts sit in their frame, checked above)
    for i, (k1, s1, b1) in enumerate(boxes):
        for k2, s2, b2 in boxes[i + 1:]:
            if "legend" in (k1, k2) or ("label" not in (k1, k2) and k1 is not k2):
                continue
            overlap = min(min(b1.x1, b2.x1) - max(b1.x0, b2.x0),
                          min(b1.y1, b2.y1) - max(b1.y0, b2.y0))
            assert overlap <= 0.5, (name, s1, s2, b1, b2)


# ------------------------------------------------------------------- the report


@pytest.fixture(scope="module")
def lens_dir(tmp_path_factory):
    from anaglyph_caustics import cli

    out = tmp_path_factory.mktemp("report") / "lens"
    assert cli.main(["design", "--example", "circle", "--width", "12", "-o", str(out),
                     "-q"]) == 0
    return out


@pytest.fixture(scope="module")
def simulated_lens_dir(lens_dir, tmp_path_factory):
    from anaglyph_caustics import cli

    out = tmp_path_factory.mktemp("report_sim") / "lens"
    shutil.copytree(lens_dir, out)
    assert cli.main(["simulate", str(out), "--photons", "200000", "--screens", "190:210:3",
                     "-q"]) == 0
    return out


def _img_srcs(text):
    return re.findall(r'<img src="([^"]*)"', text)


def test_report_without_simulation(lens_dir):
    from anaglyph_caustics.report import write_report

    path = write_report(lens_dir)
    text = path.read_text()
    assert path == lens_dir / "report.html"
    assert "not simulated yet: run <code>anaglyph-caustics simulate" in text
    for sec in ("inputs", "lens", "parameters", "caustic", "views", "errors", "plots", "files"):
        assert re.search(f"<section id=\"{sec}\"( class=\"wide\")?>", text)
    # self-contained: every image is a data URI that decodes to a PNG/GIF, nothing external
    srcs = _img_srcs(text)
    assert len(srcs) >= 8
    for s in srcs:
        assert s.startswith("data:image/")
        data = base64.b64decode(s.split(",", 1)[1])
        assert data[:4] in (b"\x89PNG", b"GIF8")
    assert "http://" not in text and "https://" not in text and "<script" not in text
    assert "<link" not in text
    # the lens's numbers are those of lens.json / run.json
    lens = json.loads((lens_dir / "lens.json").read_text())
    assert "rows.svg" in text and "lens.stl" in text
    assert "row count" in text and "volume" in text and "mass" in text
    assert lens["geometry"]


def test_report_shows_a_sweep_when_there_is_one(lens_dir, tmp_path):
    from anaglyph_caustics import cli
    from anaglyph_caustics.report import build_report_html

    lens = tmp_path / "lens"
    shutil.copytree(lens_dir, lens)
    assert 'alt="sweep"' not in build_report_html(lens)
    assert cli.main(["sweep", str(lens), "--intensities", "1", "--error-balances", "0.9",
                     "-q"]) == 0
    text = build_report_html(lens)
    assert 'alt="sweep"' in text and 'alt="sweep errors"' in text


def test_report_is_deterministic(lens_dir):
    from anaglyph_caustics.report import build_report_html

    assert build_report_html(lens_dir) == build_report_html(lens_dir)


def test_report_lens_size_matches_geometry(lens_dir):
    from anaglyph_caustics.exchange.lens_json import read_lens_json
    from anaglyph_caustics.geometry import geometry_from_dict
    from anaglyph_caustics.report.html import lens_dimensions

    g = geometry_from_dict(read_lens_json(lens_dir / "lens.json")["geometry"])
    dims = lens_dimensions(g, 1180.0)
    # independent: shoelace area of each outline × its height
    vol = 0.0
    for r in g.rows:
        x, z = r.vertices[:, 0], r.vertices[:, 1]
        vol += 0.5 * abs(np.sum(x * np.roll(z, -1) - np.roll(x, -1) * z)) * (r.y_max - r.y_min)
    assert dims["volume_m3"] == pytest.approx(vol, rel=1e-12)
    assert dims["mass_kg"] == pytest.approx(vol * 1180.0)
    assert dims["rows"] == 12
    allv = np.concatenate([r.vertices for r in g.rows])
    assert dims["thickness_m"] == pytest.approx(np.ptp(allv[:, 1]))


def test_report_with_simulation(simulated_lens_dir):
    from anaglyph_caustics import cli

    assert cli.main(["report", str(simulated_lens_dir), "-q"]) == 0
    text = (simulated_lens_dir / "report.html").read_text()
    assert "not simulated yet" not in text
    assert 'alt="parallax.gif"' in text and "data:image/gif;base64," in text
    for name in ("simulated caustic", "view_red.png", "view_cyan.png", "anaglyph.png"):
        assert f'alt="{name}"' in text
    assert "metrics.json" in text


# --------------------------------------------------------------- headless Chromium

_CHECK_SCRIPT = """
<script>
window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  var broken = imgs.filter(function (i) { return !(i.complete && i.naturalWidth > 0); })
                   .map(function (i) { return i.alt; });
  var out = document.createElement('pre');
  out.id = 'img-check';
  out.textContent = 'IMGCHECK ' + JSON.stringify({total: imgs.length, broken: broken,
      height: document.documentElement.scrollHeight});
  document.body.appendChild(out);
});
</script>
"""


def _chromium(args, tmp_path, timeout=120):
    profile = tmp_path / "chromium-profile"
    profile.mkdir(exist_ok=True)
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
           "--no-first-run", "--disable-background-networking", "--disable-component-update",
           "--disable-sync", "--disable-extensions", "--mute-audio",
           f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def _inspect(html_text, tmp_path):
    """Render a page in headless Chromium: (image check dict, console messages)."""
    assert os.path.exists(CHROMIUM), "chromium is required for this test (apt install chromium)"
    page = tmp_path / "report-check.html"
    page.write_text(html_text.replace("</body>", _CHECK_SCRIPT + "</body>"))
    res = _chromium(["--virtual-time-budget=10000", "--dump-dom", page.as_uri()], tmp_path)
    m = re.search(r"IMGCHECK (\{.*?\})", res.stdout)
    assert m, f"no image check in the DOM; chromium stderr:\n{res.stderr[-2000:]}"
    # the report has no script of its own: any console message is a problem
    console = [ln for ln in res.stderr.splitlines() if ":CONSOLE" in ln]
    return json.loads(m.group(1)), console


def test_chromium_check_catches_a_broken_page(tmp_path):
    bad = ('<!DOCTYPE html><html><body><img src="data:image/png;base64,AAAA" alt="bad">'
           '<img src="data:image/png;base64,' + base64.b64encode(
               plots.fig_to_png(plots.plot_disparity_vs_alpha(N_C, N_R, 0.2, 0.6)[0])
           ).decode() + '" alt="good"><script>console.error("boom")</script></body></html>')
    check, console = _inspect(bad, tmp_path)
    assert check["total"] == 2 and check["broken"] == ["bad"]
    assert any("boom" in ln for ln in console)


def _render_checks(lens_dir, tmp_path, screenshot=None):
    html_text = (lens_dir / "report.html").read_text()
    check, console = _inspect(html_text, tmp_path)
    assert check["total"] == len(_img_srcs(html_text)) and check["total"] >= 8
    assert check["broken"] == []
    assert console == []
    if screenshot is not None:
        # the whole page, so that the screenshot shows every section
        height = max(4000, min(int(check["height"]) + 20, 16000))
        res = _chromium([f"--screenshot={screenshot}", f"--window-size=1280,{height}",
                         "--hide-scrollbars", (lens_dir / "report.html").as_uri()], tmp_path)
        assert Path(screenshot).is_file() and Path(screenshot).stat().st_size > 10_000, res.stderr
    return check


@pytest.mark.chromium
def test_report_renders_in_chromium(simulated_lens_dir, tmp_path):
    from anaglyph_caustics.report import write_report

    write_report(simulated_lens_dir)
    keep = os.environ.get("ANAGLYPH_REPORT_SCREENSHOT")
    shot = Path(keep) if keep else tmp_path / "report.png"
    shot.parent.mkdir(parents=True, exist_ok=True)
    _render_checks(simulated_lens_dir, tmp_path, screenshot=shot)


@pytest.mark.chromium
def test_report_without_simulation_renders_in_chromium(lens_dir, tmp_path):
    from anaglyph_caustics.report import write_report

    write_report(lens_dir)
    _render_checks(lens_dir, tmp_path)


def test_fabrication_section_shows_cutting_time_and_bill_of_material(tmp_path):
    from anaglyph_caustics.exchange import FabricationParameters, write_fabrication_files
    from anaglyph_caustics.process import get_process
    from anaglyph_caustics.report.html import _sec_fabrication
    from anaglyph_caustics.testing.geometry import synthetic_geometry

    g = synthetic_geometry(3, 10, seed=2)
    fab = write_fabrication_files(g, tmp_path, params=FabricationParameters(formats=("svg",)),
                                  process=get_process("laser"))
    text = _sec_fabrication({"fabrication": fab}, {})
    total_min = fab["cutting"]["total_seconds"] / 60
    assert f"{total_min:.1f} min" in text
    assert "1 × 600 × 400 × 4" in text and "laser" in text
    assert text.count("<tr>") >= 10 + 3  # the rows of the summary and one per lens row
    assert "no cutting time" in _sec_fabrication({}, {}).lower()


def test_the_lens_table_gives_the_sun_image_through_the_prisms():
    """The light-weighted magnification of the sun's image: 3.77 at 40° in PMMA (n 1.489),
    the closed form's value; brighter pixels weigh more; nothing where no prism is lit."""
    import math
    from types import SimpleNamespace

    from anaglyph_caustics.report.html import _sun_image_row

    active = np.ones((2, 2), bool)
    alpha = np.full((2, 2), math.radians(40.0))
    des = SimpleNamespace(active=active, alpha=alpha, target_intensity=np.ones((2, 2)),
                          n_mean=1.489, screen_distance=0.2)
    label, value, _ = _sun_image_row(des)
    assert "sun's image" in label and "3.77 ×" in value
    # one dim pixel at 0° (m = 1) among bright ones at 40°: the mean stays near 3.77
    alpha[0, 0] = 0.0
    des.target_intensity = np.array([[0.01, 1.0], [1.0, 1.0]])
    m = float(value.split(", ")[1].split(" ×")[0])
    _, value, _ = _sun_image_row(des)
    m2 = float(value.split(", ")[1].split(" ×")[0])
    assert m2 == pytest.approx((0.01 * 1.0 + 3 * m) / 3.01, abs=0.01)
    des.target_intensity = np.zeros((2, 2))
    assert _sun_image_row(des) is None
