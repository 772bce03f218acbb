"""``report.html``: one self-contained page that shows a lens folder.

Every image is embedded as a base64 data URI and the style sheet is inline, so the file
can be mailed or opened offline: no network, no external CSS or JavaScript. The report
reads only the lens folder (``lens.json``, ``run.json``, ``preview.png``, the fabrication
files and, if present, ``simulation/``), and the same folder always gives the same bytes.
"""

from __future__ import annotations

import base64
import html
import json
import math
import shlex
from pathlib import Path

import numpy as np

from .._atomic import atomic_file, final_name
from .._stats import abs_summary
from ..record_types import LensDimensions
from . import plots

__all__ = ["write_report", "build_report_html", "FILE_USES", "REPORT_FILE"]

REPORT_FILE = "report.html"

#: What each file of a lens folder is for (shown in the report's file list).
FILE_USES = {
    "lens.json": "the complete design: parameters, set-up, every pixel's prism and errors, the "
                 "row outlines; read it from your own renderer or script",
    "lens.npz": "the arrays that lens.json refers to (per pixel, per outline vertex), as NumPy "
                "arrays; keep it beside lens.json",
    "run.json": "how this folder was made: command line, package version, every parameter",
    "preview.png": "ideal caustic of the designed prisms (red view, cyan view, anaglyph) beside "
                   "the target",
    "history.json": "overlaps and errors per relaxation iteration",
    "rows.svg": "laser cutter: every row as one closed cut path on sheets, engraved number and "
                "orientation mark, bolt holes; true millimetre size (Inkscape, LightBurn, "
                "RDWorks)",
    "rows.dxf": "laser cutter or CNC router: the same outlines as closed polylines, cut and "
                "engrave layers, millimetres",
    "lens.stl": "3-D printer slicer or CAM for milling: the whole lens as one watertight solid "
                "(binary STL, millimetres)",
    "lens.3mf": "3-D printing: the same solid with units in the file (PrusaSlicer, Cura, "
                "Bambu Studio)",
    "lens.ply": "renderers (Blender, Mitsuba): the same solid",
    "lens.obj": "renderers and CAD: the same solid",
    "report.html": "this report",
    "simulation/metrics.json": "the simulation's photon counts, throughput and errors",
}

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0;color:#222;
background:#fafafa}
header{background:#16324f;color:#fff;padding:1.2em 2em}header h1{margin:0 0 .2em 0}
header p{margin:.2em 0;opacity:.85}
main{padding:0 1.5em 2em 1.5em;display:grid;gap:0 1em;
grid-template-columns:repeat(auto-fit,minmax(560px,1fr))}section.wide{grid-column:1/-1}
section{background:#fff;border:1px solid #ddd;border-radius:6px;margin:.8em 0;
padding:.2em 1em .8em 1em}h3{margin:.5em 0 .2em 0}
h2{border-bottom:2px solid #16324f;padding-bottom:.2em}
nav a{margin-right:1em;color:#cde}
.row{display:flex;flex-wrap:wrap;gap:1em;align-items:flex-start}
figure{margin:0;max-width:100%;display:table}figure img{max-width:100%;border:1px solid #ccc;
image-rendering:pixelated}
figure.plot img{image-rendering:auto;max-width:385px}
figure.plot.small img{max-width:290px}figure.plot.wide img{max-width:1000px}
figure.plot.half img{max-width:520px}
figcaption{font-size:.8em;color:#555;display:table-caption;caption-side:bottom}
table{border-collapse:collapse;font-size:.78em;margin:.3em 0}
td,th{border:1px solid #ddd;padding:.1em .4em;text-align:left;vertical-align:top;
max-width:19em;overflow-wrap:anywhere}
th{background:#eef2f6}td.num{text-align:right;font-variant-numeric:tabular-nums}
.missing{background:#fff6e0;border:1px solid #e0c060;padding:.6em 1em;border-radius:4px}
code{background:#f0f0f0;padding:0 .2em}
"""

#: (id, title, wide): pictures first, then the numbers; wide sections span both columns.
_SECTIONS = [
    ("inputs", "Inputs", True),
    ("caustic", "Caustic: ideal and simulated", True),
    ("views", "Views through the glasses", True),
    ("errors", "Errors", True),
    ("plots", "Plots", True),
    ("lens", "The lens", False),
    ("fabrication", "Fabrication: cutting time and bill of material", False),
    ("files", "Fabrication files", False),
    ("parameters", "Parameters", True),
]


# ------------------------------------------------------------------------------------
# small HTML helpers


def _e(x) -> str:
    return html.escape(str(x), quote=True)


def _data_uri(data: bytes, mime: str) -> str:
    return f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}"


_MIME = {".png": "image/png", ".gif": "image/gif", ".jpg": "image/jpeg", ".jpeg": "image/jpeg"}


def _img(data: bytes, mime: str, alt: str, caption: str = "", *, plot=False, width=None,
         small=False, wide=False, half=False) -> str:
    style = f' style="width:{int(width)}px"' if width else ""
    kind = ("plot" + (" small" if small else "") + (" wide" if wide else "")
            + (" half" if half else ""))
    cls = f' class="{kind}"' if plot else ""
    cap = f"<figcaption>{caption}</figcaption>" if caption else ""
    return (f'<figure{cls}><img src="{_data_uri(data, mime)}" alt="{_e(alt)}"{style}>'
            f"{cap}</figure>")


def _display_width(data: bytes, max_width=560):
    """Width to show a pixel image at, px.

    A small image is zoomed by an integer factor to at least 240 px; at most ``max_width``.
    """
    import io

    from PIL import Image

    with Image.open(io.BytesIO(data)) as im:
        w = im.size[0]
    if w < 240:
        w = w * max(1, -(-240 // w))
    return min(w, max_width)


def _img_file(path: Path, alt: str, caption: str = "", *, plot=False, max_width=560,
              **kw) -> str:
    data = path.read_bytes()
    width = kw.pop("width", None) or (None if plot else _display_width(data, max_width))
    return _img(data, _MIME.get(path.suffix.lower(), "application/octet-stream"), alt, caption,
                plot=plot, width=width, **kw)


def _plot(fig_ax, alt, caption="", *, small=False, wide=False) -> str:
    fig = fig_ax[0]
    return _img(plots.fig_to_png(fig), "image/png", alt, caption, plot=True,
                small=small, wide=wide)


def _missing(text: str) -> str:
    return f'<p class="missing">{text}</p>'


def _table(rows, header=None) -> str:
    out = ["<table>"]
    if header:
        out.append("<tr>" + "".join(f"<th>{_e(h)}</th>" for h in header) + "</tr>")
    for r in rows:
        cells = []
        for c in r:
            num = isinstance(c, (int, float)) and not isinstance(c, bool)
            cells.append(f'<td class="num">{_e(_num(c))}</td>' if num else f"<td>{_e(c)}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</table>")
    return "".join(out)


def _columns(rows, header, ncols=2, min_rows=8) -> str:
    """Split a long table into ``ncols`` tables side by side (keeps the page short)."""
    rows = list(rows)
    if len(rows) < min_rows * 2:
        return _table(rows, header)
    n = -(-len(rows) // ncols)
    parts = [_table(rows[i:i + n], header) for i in range(0, len(rows), n)]
    return '<div class="row">' + "".join(f"<div>{p}</div>" for p in parts) + "</div>"


def _num(v, digits=6) -> str:
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, int):
        return f"{v:,}".replace(",", "\u2009")
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        return f"{v:.{digits}g}"
    return str(v)


# ------------------------------------------------------------------------------------
# parameters: flatten a nested dict and read the unit from the key's suffix

_UNITS = [
    ("_kg_m3", "kg/m³", 1.0, ""),
    ("_um2", "µm²", 1.0, ""),
    ("_m", "m", 1e3, "mm"),
    ("_rad", "rad", 180 / math.pi, "°"),
    ("_mm", "mm", 1.0, ""),
    ("_nm", "nm", 1.0, ""),
    ("_deg", "°", 1.0, ""),
    ("_pixels", "pixels", 1.0, ""),
    ("_s", "s", 1.0, ""),
]


def _unit_of(key: str):
    for suffix, unit, scale, shown in _UNITS:
        if key.endswith(suffix):
            return unit, scale, shown
    return "", 1.0, ""


def _flatten(d, prefix=""):
    items = []
    if isinstance(d, dict):
        for k, v in d.items():
            items.extend(_flatten(v, f"{prefix}{k}."))
    else:
        items.append((prefix[:-1], d))
    return items


def _param_rows(d, prefix=""):
    rows = []
    for key, value in _flatten(d, prefix):
        leaf = key.rsplit(".", 1)[-1]
        unit, scale, shown = _unit_of(leaf)
        if "wavelength" in leaf and leaf.endswith("_m"):
            scale, shown = 1e9, "nm"
        if isinstance(value, list) and len(value) > 12:
            value = f"list of {len(value)} values"
        if isinstance(value, (int, float)) and not isinstance(value, bool) and shown:
            conv = f"{_num(value * scale)} {shown}"
        elif isinstance(value, list) and shown and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            conv = ", ".join(_num(v * scale) for v in value) + f" {shown}"
        else:
            conv = ""
        if isinstance(value, list):
            value = ", ".join(_num(v) for v in value)
        rows.append((key, _num(value) if not isinstance(value, str) else value, unit, conv))
    return rows


# ------------------------------------------------------------------------------------
# loading


def _load(lens_dir):
    from ..exchange.lens_folder import (
        LensFolder,
        read_lens_folder,
        read_run_record,
        read_simulation_metrics,
    )

    lens = (lens_dir if isinstance(lens_dir, LensFolder)
            else read_lens_folder(lens_dir, geometry="if-present"))
    lens_dir = lens.path
    return (lens_dir, lens.document, lens.design, lens.geometry, lens.as_fabricated,
            read_run_record(lens_dir), read_simulation_metrics(lens_dir))


def lens_dimensions(geometry, density) -> LensDimensions:
    """Physical size of a lens from its row outlines.

    Parameters
    ----------
    geometry : LensGeometry
        Row outlines, metres.
    density : float
        Material density, kg/m³.

    Returns
    -------
    LensDimensions
        ``width_m`` (x extent), ``depth_m`` (y extent), ``thickness_m`` (top to the lowest
        point), ``z_top_m``, ``z_bottom_m``, ``volume_m3`` (Σ row area × row height),
        ``mass_kg``, ``rows``.
    """
    verts = np.concatenate([np.asarray(r.vertices, float) for r in geometry.rows])
    y0 = min(r.y_min for r in geometry.rows)
    y1 = max(r.y_max for r in geometry.rows)
    vol = float(sum(abs(r.area) * r.height for r in geometry.rows))
    return {
        "width_m": float(verts[:, 0].max() - verts[:, 0].min()),
        "depth_m": float(y1 - y0),
        "thickness_m": float(verts[:, 1].max() - verts[:, 1].min()),
        "z_top_m": float(verts[:, 1].max()),
        "z_bottom_m": float(verts[:, 1].min()),
        "volume_m3": vol,
        "mass_kg": vol * float(density),
        "rows": len(geometry.rows),
    }


# ------------------------------------------------------------------------------------
# sections


def _sec_inputs(design):
    act = design.active
    parts = [
        _plot(plots.plot_image(design.target_intensity, title="target intensity I(u, v)",
                               unit="relative intensity (0..1)", vmin=0, vmax=1),
              "target intensity", small=True),
        _plot(plots.plot_image(1e3 * design.target_disparity, title="target disparity D(u, v)",
                               cmap="coolwarm", unit="mm on the screen (d < 0: in front)",
                               symmetric=True, mask=act),
              "target disparity", small=True),
    ]
    h, w = design.shape
    text = (f"<p>{w} × {h} pixels; {int(act.sum())} pixels get a prism "
            f"({100 * act.mean():.1f} %), the others are black (no light).</p>")
    return text + '<div class="row">' + "".join(parts) + "</div>"


def _sec_input_sources(lens_dir, lens, design):
    """Stereo confidence, scene, depth mappings, occlusion and texture (inputs_section)."""
    from .inputs_section import input_figures

    parts = []
    for kind, payload, caption in input_figures(lens_dir, lens, design):
        if kind == "fig":
            parts.append(_plot(payload, caption.split(":")[0], _e(caption), small=True))
        else:
            parts.append(f"<p>{_e(caption)}</p>")
    return '<div class="row">' + "".join(parts) + "</div>"


def _sec_tilt(lens_dir, design):
    """Tilt tolerance and the traced tilt sequence (rotation parallax, §3.1)."""
    from .tilt_section import tilt_figures

    figs = tilt_figures(lens_dir, design)
    if not figs:
        return ""
    parts = [_plot(p, c.split(":")[0], _e(c), small=True) for _, p, c in figs]
    return ('<h3>rotation parallax (§3.1)</h3><div class="row">' + "".join(parts)
            + "</div>")


def _sun_image_row(design):
    """Give the sun's blur on the screen across the rows through the prisms, as a table row.

    The disc's diameter at z_h times the light-weighted mean of the magnification
    ``m_x`` of :func:`~anaglyph_caustics.simulation.screen.sun_image_magnification`
    (the mean index), or None where it cannot be said (no lit prism below the critical
    angle).
    """
    from ..simulation.parameters import SUN_DIAMETER
    from ..simulation.screen import sun_blur_diameter, sun_image_magnification

    active = np.asarray(design.active, bool)
    w = np.where(active, np.asarray(design.target_intensity, float), 0.0)
    m_x, _ = sun_image_magnification(np.where(active, design.alpha, 0.0), design.n_mean)
    ok = active & np.isfinite(m_x) & (w > 0)
    if not ok.any():
        return None
    m = float(np.sum(w[ok] * m_x[ok]) / np.sum(w[ok]))
    disc = sun_blur_diameter(float(design.screen_distance), SUN_DIAMETER)
    return ("sun's image across the rows (light-weighted)",
            f"{1e3 * m * disc:.2f} mm, {m:.2f} × the disc's {1e3 * disc:.2f} mm",
            "each prism magnifies the sun by cos α / (cos β cos²(β − α)); steep prisms "
            "blur the caustic")


def _sec_lens(design, geometry, run, lens):
    p = design.params
    rows = [
        ("image", f"{design.shape[1]} × {design.shape[0]}", "pixels"),
        ("pixel pitch on the screen p_s", _num(1e3 * p.setup.pixel_size), "mm"),
        ("row height (sheet thickness)", _num(1e3 * p.setup.pixel_height), "mm"),
        ("caustic image size", f"{_num(1e3 * p.setup.pixel_size * design.shape[1])} × "
         f"{_num(1e3 * p.setup.pixel_height * design.shape[0])}", "mm"),
        ("screen distance z_h", _num(1e3 * p.setup.screen_distance), "mm"),
        ("material", p.material.name, p.material.source),
        ("n at λ_cyan, λ_red, λ_mean", f"{design.n_cyan:.5f}, {design.n_red:.5f}, "
         f"{design.n_mean:.5f}", ""),
        ("prisms", int(design.active.sum()), ""),
    ]
    blur = _sun_image_row(design)
    if blur is not None:
        rows.append(blur)
    if geometry is not None:
        dims = lens_dimensions(geometry, p.material.density)
        rows += [
            ("lens width (x)", _num(1e3 * dims["width_m"]), "mm"),
            ("lens depth (y, the stacked rows)", _num(1e3 * dims["depth_m"]), "mm"),
            ("lens thickness (z)", _num(1e3 * dims["thickness_m"]), "mm"),
            ("height of the flat top above the screen", _num(1e3 * dims["z_top_m"]), "mm"),
            ("row count", dims["rows"], ""),
            ("volume", _num(1e6 * dims["volume_m3"]), "cm³"),
            ("mass", _num(1e3 * dims["mass_kg"]), f"g ({p.material.name}, "
             f"{p.material.density:g} kg/m³)"),
        ]
    else:
        rows.append(("geometry", "not in lens.json", ""))
    fab = run.get("fabrication") or lens.get("fabrication") or {}
    if isinstance(fab, dict):
        if fab.get("triangles") is not None:
            rows.append(("triangles of the solid", int(fab["triangles"]), ""))
        if isinstance(fab.get("volume_m3"), (int, float)):
            rows.append(("volume of the exported solid (mesh)", _num(1e6 * fab["volume_m3"]),
                         "cm³"))
        if fab.get("sheets") is not None:
            n = fab["sheets"] if isinstance(fab["sheets"], int) else len(fab["sheets"])
            rows.append(("laser-cutter sheets", n, ""))
        for note in fab.get("notes") or []:
            rows.append(("fabrication note", str(note), ""))
    reports = getattr(geometry, "reports", None) or {}
    rep_rows = []
    for k, v in _flatten(reports):
        if isinstance(v, (int, float, str)) and not isinstance(v, bool):
            unit, scale, shown = _unit_of(k.split(".")[0])
            conv = f" ({_num(v * scale)} {shown})" if shown and isinstance(v, float) else ""
            rep_rows.append((k, _num(v) + conv, unit))
    out = '<div class="row"><div>' + _table(rows, ("quantity", "value", "unit")) + "</div>"
    if rep_rows:
        out += "<div>" + _columns(rep_rows, ("geometry report", "value", "unit"), 2) + "</div>"
    return out + "</div>"


def _minutes(seconds):
    """``h:mm`` or ``m.m min`` of a duration in seconds."""
    if seconds >= 3600:
        return f"{int(seconds // 3600)} h {int(round(seconds % 3600 / 60)):02d} min"
    return f"{seconds / 60:.1f} min"


def _sec_fabrication(run, lens):
    """Process, cutting time per row and in total, bill of material (``fabrication``)."""
    fab = run.get("fabrication") or lens.get("fabrication") or {}
    if not isinstance(fab, dict) or "bill_of_material" not in fab:
        return _missing("No cutting time or bill of material in this lens folder; design "
                        "the lens again to get them.")
    bom = fab.get("bill_of_material") or {}
    cut = fab.get("cutting") or {}
    grid = fab.get("grid") or {}
    rows = [("process", fab.get("process") or "none (ideal outline)", "")]
    if fab.get("kerf_mm") is not None:
        rows.append(("kerf compensated in the cut paths", _num(fab["kerf_mm"]),
                     "mm (outlines offset by half of it)"))
    if grid.get("grid_m"):
        rows.append(("coordinate grid of the files", _num(1e6 * grid["grid_m"]),
                     "µm" + ("" if grid.get("on_grid") else " (not reached, see the notes)")))
    if fab.get("float32_degenerate_facets") is not None:
        rows.append(("facets of zero area in float32 (STL readers)",
                     int(fab["float32_degenerate_facets"]), ""))
    if bom.get("sheets") is not None:
        w, h = bom["sheet_size_mm"]
        rows.append(("sheets", f"{bom['sheets']} × {_num(w)} × {_num(h)} × "
                     f"{_num(bom['sheet_thickness_mm'])}", "mm (count × w × h × thickness)"))
        rows.append(("sheet area bought", _num(bom["sheet_area_m2"]), "m²"))
        rows.append(("area of the cut parts", _num(bom["parts_area_m2"]), "m²"))
        rows.append(("mass of the sheets", _num(bom["sheet_mass_kg"]), "kg"))
    if bom.get("material_mass_kg") is not None:
        rows.append(("mass of the lens", _num(1e3 * bom["material_mass_kg"]), "g"))
    if bom.get("filament_volume_cm3") is not None:
        rows.append(("filament (100 % infill)", _num(bom["filament_volume_cm3"]),
                     f"cm³, {_num(1e3 * bom['filament_mass_kg'])} g, "
                     f"{_num(bom['filament_length_m'])} m of 1.75 mm"))
    per_row = ""
    if cut.get("total_path_mm") is not None:
        rows.append(("cutting path, all rows", _num(cut["total_path_mm"] / 1e3), "m"))
        if cut.get("total_seconds") is not None:
            rows.append(("cutting time, all rows", _minutes(cut["total_seconds"]),
                         f"at {_num(cut['speed_mm_s'])} mm/s (path / speed; no engraving, "
                         "no moves)"))
            secs = [t for t in cut["seconds"] if t is not None]
            if secs:
                rows.append(("cutting time per row (min / median / max)",
                             " / ".join(_minutes(t) for t in (min(secs), float(np.median(secs)),
                                                              max(secs))), ""))
            rr = [(r, _num(p / 1e3, 4), _num(t / 60, 3)) for r, p, t in
                  zip(cut["rows"], cut["path_mm"], cut["seconds"], strict=True)]
            per_row = ("<details><summary>cutting time of every row</summary>"
                       + _columns(rr, ("row", "path (m)", "time (min)"), 3) + "</details>")
        else:
            rows.append(("cutting time", "no estimate", "the process has no cutting speed"))
    return _table(rows, ("quantity", "value", "unit")) + per_row


def _sec_process(lens, geometry, as_fabricated=None):
    """Show the constrained design's costs and the as-fabricated outline beside the designed."""
    c = lens.get("constrained_design")
    if not isinstance(c, dict):
        return ""
    s2 = c.get("second_relaxation") or {}
    rows = [
        ("prisms narrower than the smallest feature, before", c.get("narrow_before"), ""),
        ("pixels whose light was merged into another", c.get("merged_pixels"), ""),
        ("prisms removed at the end (their light)",
         f"{c.get('removed_prisms')} ({_num(c.get('removed_light'))})", "pixel intensities"),
        ("rows relaxed a second time for the tool", s2.get("rows_relaxed_again"), ""),
        ("largest clearance that was missing",
         _num(1e3 * (s2.get("largest_missing_clearance_m") or 0.0)), "mm"),
        ("clearance left short", _num(1e3 * max(c.get("clearance_shortfall_m") or 0.0, 0.0)),
         "mm (0: every one kept)"),
        ("designed light kept", _num(100 * (c.get("light_kept") or 0.0)), "%"),
        ("intensity error against the unconstrained target",
         _num(100 * ((c.get("intensity_error_mean") or {})
                     .get("relative_l1_vs_original_target") or 0.0)),
         "% (relative L1 over 3 pixels of a row)"),
        ("mean |e_d| before → after", " → ".join(
            _num(100 * (c.get("disparity_error_mean") or {}).get(k, 0.0))
            for k in ("before", "after")), "% of max|D| (Eq. 11)"),
    ]
    out = ["<h3>What the process costs the design</h3>",
           "<p>The constrained design (docs/fabrication-process.md): no lit facet narrower "
           "than the tool makes, room for the tool at concave corners.</p>",
           _table(rows, ("quantity", "value", "unit"))]
    fab = (lens.get("geometry") or {}).get("as_fabricated")
    if isinstance(fab, dict) and geometry is not None and as_fabricated is not None:
        rep = (fab.get("reports") or {}).get("as_fabricated") or {}
        out.append(_table([
            ("facet length the tool removes",
             _num(100 * (rep.get("facet_length_removed_fraction") or 0.0)), "%"),
            ("concave corners rounded by the tool", rep.get("tool_fillets"), ""),
            ("convex edges rounded (melt, bead)", rep.get("edge_roundings"), ""),
            ("smallest concave radius", _num(1e3 * (rep.get("min_concave_radius_m") or 0.0)),
             "mm"),
        ], ("as fabricated", "value", "unit")))
        out.append(_plot(plots.plot_fabricated_profile(geometry, as_fabricated),
                         "a row as designed and as fabricated",
                         "One row's bottom as designed (grey) and as the tool leaves it "
                         "(red): fillets in the concave corners, rounded edges. The "
                         "simulation traces the red outline.", wide=True))
    return "".join(out)


def _sec_parameters(design, geometry, run, metrics):
    out = ["<p>Every parameter of the run, with its SI unit and the value in the units of "
           "the command line.</p>"]
    blocks = [("design", design.params.to_dict())]
    if geometry is not None and geometry.parameters:
        blocks.append(("geometry", geometry.parameters))
    fabp = (run.get("parameters") or {}).get("fabrication")
    if fabp:
        blocks.append(("fabrication", fabp))
    if metrics and isinstance(metrics.get("parameters"), dict):
        blocks.append(("simulation", metrics["parameters"]))
    out.append('<div class="row">')
    for name, d in blocks:
        out.append(f"<div><h3>{_e(name)}</h3>")
        out.append(_columns(_param_rows(d), ("parameter", "value", "unit", "in mm / ° / nm"), 2,
                            min_rows=12))
        out.append("</div>")
    out.append("</div>")
    if run.get("command"):
        shown = shlex.join(map(str, run["command"]))  # pasted into a shell, it runs as shown
        out.append("<h3>command</h3><p><code>" + _e(shown) + "</code></p>")
    if run.get("version"):
        out.append(f"<p>anaglyph-caustics {_e(run['version'])}, Python "
                   f"{_e(run.get('python', '?'))}</p>")
    if run.get("source"):
        src = {k: v for k, v in run["source"].items() if k != "info"}
        info = (run["source"].get("info") or {})
        src.update({k: info[k] for k in ("description", "credit", "cue_kind", "cue_unit")
                    if k in info})
        out.append(_table(_param_rows(src), ("input", "value", "unit", "")))
    return "".join(out)


def _not_simulated(lens_dir):
    name = _e(final_name(lens_dir))
    return _missing(f"not simulated yet: run <code>anaglyph-caustics simulate {name}</code>, "
                    f"then <code>anaglyph-caustics report {name}</code> again")


def _sec_caustic(lens_dir):
    parts = []
    prev = lens_dir / "preview.png"
    if prev.is_file():
        parts.append(_img_file(prev, "ideal caustic (preview)",
                               "Ideal caustic: each prism's red and cyan light placed where "
                               "the optics (Eqs. 1-5) say, beside the target.",
                               max_width=760))
    else:
        parts.append(_missing("preview.png is missing"))
    sim = lens_dir / "simulation" / "caustic.png"
    if sim.is_file():
        parts.append(_img_file(sim, "simulated caustic",
                               "Photon-traced caustic in sRGB, as it appears on a white "
                               "screen in sunlight" + _outline_note(lens_dir / "simulation")
                               + ".", max_width=380))
        parts.extend(_compared_caustics(lens_dir))
    else:
        parts.append(_not_simulated(lens_dir))
    return '<div class="row">' + "".join(parts) + "</div>"


_OUTLINE_WORDS = {"as_fabricated": "the outline the tool leaves (as fabricated)",
                  "as_designed": "the ideal outline (as designed)"}


def _outline_of(sim_dir):
    try:
        return json.loads((sim_dir / "metrics.json").read_text()).get("outline")
    except (OSError, ValueError):
        return None


def _outline_note(sim_dir):
    o = _outline_of(sim_dir)
    return f", traced through {_OUTLINE_WORDS[o]}" if o in _OUTLINE_WORDS else ""


def _compared_caustics(lens_dir):
    """Show the caustic of the other outline (``simulate --compare``), if it was traced."""
    out = []
    for name in ("simulation-as-designed", "simulation-as-fabricated"):
        f = lens_dir / name / "caustic.png"
        if f.is_file():
            out.append(_img_file(f, f"simulated caustic ({name})",
                                 "The same photons" + _outline_note(lens_dir / name)
                                 + f" ({name}/).", max_width=380))
    return out


def _sec_comparison(metrics):
    """Set both outlines' errors side by side (``simulate --compare``)."""
    comp = (metrics or {}).get("comparison")
    if not isinstance(comp, dict) or len(comp) < 2:
        return ""
    names = [k for k in ("as_fabricated", "as_designed") if k in comp]
    keys = [k for k in comp[names[0]] if k in comp[names[1]]]
    rows = []
    for k in keys:
        vals = [comp[n][k] for n in names]
        if all(isinstance(v, dict) for v in vals):
            rows.append((f"{k} (mean)", *[_num(v.get("mean")) for v in vals]))
        else:
            rows.append((k, *[_num(v) for v in vals]))
    return ("<h3>as fabricated against as designed (what the tool costs)</h3>"
            + _table(rows, ("metric", *[n.replace("_", " ") for n in names])))


def _sec_views(lens_dir):
    sim = lens_dir / "simulation"
    if not sim.is_dir():
        return _not_simulated(lens_dir)
    items = [
        ("view_red.png", "view through the red filter (left eye)"),
        ("view_cyan.png", "view through the cyan filter (right eye)"),
        ("anaglyph.png", "anaglyph: look at it through red/cyan glasses, red on the left eye"),
        ("parallax.gif", "parallax: the caustic as the screen moves away from the lens"),
    ]
    parts = []
    for name, caption in items:
        f = sim / name
        parts.append(_img_file(f, name, caption, max_width=275) if f.is_file()
                     else _missing(f"{name} missing"))
    return '<div class="row">' + "".join(parts) + "</div>"


def _sec_errors(lens_dir, design, metrics):
    act = design.active
    out = ["<h3>design (ideal prisms)</h3>", '<div class="row">']
    out.append(_plot(plots.plot_image(100 * design.intensity_error, cmap="magma",
                                      title="intensity error e_i = 1 - I_o/I (Eq. 10)",
                                      unit="%", mask=act), "design intensity error",
                     small=True))
    out.append(_plot(plots.plot_image(100 * design.disparity_error, cmap="coolwarm",
                                      title="disparity error e_d (Eq. 11, rel. to max|D|)",
                                      unit="% of max |D|", symmetric=True, mask=act),
                     "design disparity error", small=True))
    out.append("</div>")
    stats = ("mean", "p95", "max")
    si = abs_summary(design.intensity_error, act, empty=0.0)
    sd = abs_summary(design.disparity_error, act, empty=0.0)
    out.append(_table([
        ("|e_i| intensity (Eq. 10)", *[f"{100 * si[k]:.3f} %" for k in stats]),
        ("|e_d| disparity (Eq. 11)", *[f"{100 * sd[k]:.3f} %" for k in stats]),
    ], ("error over the prisms' pixels", "mean", "95th percentile", "maximum")))
    out.append("<h3>simulation (photon traced)</h3>")
    sim = lens_dir / "simulation"
    if not sim.is_dir():
        out.append(_not_simulated(lens_dir))
        return "".join(out)
    maps = sorted(p for p in sim.glob("*.png") if "error" in p.name or p.name == "screen_depth.png")
    out.append('<div class="row">')
    for p in maps:
        out.append(_img_file(p, p.name, p.name, plot=True, half=True))
    if metrics:
        m = {k: v for k, v in metrics.items() if k not in ("parameters", "files", "folder")}
        rows = [(k, _num(v)) for k, v in _flatten(m)
                if isinstance(v, (int, float)) and not isinstance(v, bool)]
        out.append(_columns(rows, ("metric (metrics.json)", "value"), 2))
    else:
        out.append(_missing("simulation/metrics.json is missing"))
    out.append("</div>")
    out.append(_importance_note(metrics))
    out.append(_ghost_note(metrics))
    out.append(_sec_comparison(metrics))
    return "".join(out)


def _sec_sweep(lens_dir):
    sw = lens_dir / "sweep"
    if not (sw / "sweep.png").is_file():
        return ""
    parts = ['<h3>parameter sweep (S × ω^l, cf. Fig. 14)</h3><div class="row">',
             _img_file(sw / "sweep.png", "sweep", "Ideal caustics over S and ω^l, with their "
                       "mean errors (sweep/sweep.png).", plot=True, half=True)]
    if (sw / "sweep_errors.png").is_file():
        parts.append(_img_file(sw / "sweep_errors.png", "sweep errors",
                               "Mean errors against S for each ω^l.", plot=True, half=True))
    return "".join(parts) + "</div>"


def _sec_refinement(lens_dir):
    f = lens_dir / "refinement" / "error_vs_round.png"
    if not f.is_file():
        return ""
    return ('<h3>traced refinement</h3><div class="row">'
            + _img_file(f, "refinement", "Errors of the traced lens against the round of "
                        "refinement (refinement/refinement.json holds every round).",
                        plot=True, half=True) + "</div>")


def _sec_plots(design, geometry):
    p = design.params
    out = ['<div class="row">']
    out.append(_plot(plots.plot_relaxation_history(design.history), "relaxation history",
                     "Overlapping prism pairs and the mean local errors over the relaxation "
                     "iterations, as in the paper's Fig. 9."))
    act = design.active
    out.append(_plot(plots.plot_parallax_vs_disparity(
        design.n_cyan, design.n_red, p.setup.screen_distance, p.max_angle,
        disparity=design.designed_disparity[act], parallax=design.designed_parallax[act]),
        "parallax vs disparity",
        "Parallax motion per unit change of screen distance against disparity (Fig. 7 right); "
        "the design's pixels as dots."))
    out.append(_plot(plots.plot_disparity_vs_alpha(
        design.n_cyan, design.n_red, p.setup.screen_distance, p.max_angle,
        material=p.material.name), "disparity vs alpha",
        "Disparity against facet angle for this material and these glasses; disparity grows "
        "steeply towards total internal reflection."))
    out.append("</div>")
    if geometry is not None and len(geometry.rows):
        out.append(_plot(plots.plot_row_profiles(geometry), "row profiles", wide=True,
                         caption=
                         "A few row outlines to scale: light enters the flat top and leaves "
                         "through the facets (blue); the zigzag (red) returns light by total "
                         "internal reflection."))
    else:
        out.append(_missing("no geometry in lens.json: no row profiles to draw"))
    return "".join(out)


def _importance_note(metrics) -> str:
    """Say how to read the photon counts of an importance-sampled simulation (if it is)."""
    w = ((metrics or {}).get("parameters") or {}).get("fill_weight", 1.0)
    if not isinstance(w, (int, float)) or w >= 1:
        return ""
    return (f"<p>Importance-sampled emission (fill_weight {_num(w)}): the zigzag fill was "
            f"sampled with {_num(w)} times the photon density of the facets, each of its "
            f"photons carrying 1/{_num(w)} of the energy. <code>photons.*</code> count the "
            "traced photons; the fractions (<code>light_throughput</code>, "
            "<code>direct_fraction</code>, <code>stray_light_fraction</code>) and every "
            "picture are energy-weighted, as uniform emission would give them.</p>")


def _ghost_note(metrics) -> str:
    """Say that the pictures hold the direct light only, if the simulation left ghosts out."""
    if ((metrics or {}).get("parameters") or {}).get("ghost_light", True) is not False:
        return ""
    return ("<p><strong>Direct light only</strong> (<code>--no-ghost-light</code>): the "
            "pictures and screen metrics leave out the light that reached the screen by any "
            "other path than top, one facet, screen; a real lens casts it too. The "
            "fractions count it.</p>")


def _file_use(rel: str) -> str:
    if rel in FILE_USES:
        return FILE_USES[rel]
    if rel.startswith("rows-sheet") and rel.endswith(".svg"):
        return "laser cutter: one sheet of rows.svg on its own, to cut sheet by sheet"
    if rel.startswith("inputs/"):
        return "the input arrays the design used (NumPy .npy), to reproduce the run"
    if rel.startswith("simulation/"):
        return "simulation output"
    if rel.startswith("sweep/"):
        return "parameter sweep output"
    return ""


def _sec_files(lens_dir):
    rows = []
    arrays = {}
    for f in sorted(lens_dir.rglob("*")):
        if not f.is_file() or f.name.startswith("."):
            continue
        rel = f.relative_to(lens_dir).as_posix()
        if rel == REPORT_FILE:
            continue
        if f.suffix == ".npy":  # per-pixel arrays: one line per folder
            n, size = arrays.get(f.parent, (0, 0))
            arrays[f.parent] = (n + 1, size + f.stat().st_size)
            continue
        rows.append((rel, f.stat().st_size, _file_use(rel)))
    for folder, (n, size) in sorted(arrays.items()):
        rel = folder.relative_to(lens_dir).as_posix()
        use = ("the input arrays the design used, to reproduce the run" if rel == "inputs"
               else "per-pixel arrays (NumPy .npy): measured intensity, disparity, parallax, "
                    "error maps, the screen image")
        rows.append((f"{rel}/*.npy ({n} files)", size, use))
    return ("<p>All fabrication files are in millimetres. See <code>docs/building-a-lens.md"
            "</code> for the whole build.</p>" + _table(rows, ("file", "bytes", "use")))


def build_report_html(lens_dir) -> str:
    """Build the report of a lens folder as one HTML string (deterministic).

    Parameters
    ----------
    lens_dir : str, Path or LensFolder
        A folder written by ``anaglyph-caustics design`` (simulation optional), or what
        :func:`~anaglyph_caustics.exchange.lens_folder.read_lens_folder` read from one.

    Returns
    -------
    str
        Self-contained HTML5 (inline CSS, images as data URIs, no script).
    """
    lens_dir, lens, design, geometry, as_fabricated, run, metrics = _load(lens_dir)
    body = {
        "inputs": _sec_inputs(design) + _sec_input_sources(lens_dir, lens, design),
        "lens": _sec_lens(design, geometry, run, lens),
        "parameters": _sec_parameters(design, geometry, run, metrics),
        "caustic": _sec_caustic(lens_dir),
        "views": _sec_views(lens_dir),
        "errors": _sec_errors(lens_dir, design, metrics),
        "plots": _sec_plots(design, geometry) + _sec_sweep(lens_dir)
        + _sec_tilt(lens_dir, design) + _sec_refinement(lens_dir),
        "files": _sec_files(lens_dir),
        "fabrication": _sec_fabrication(run, lens) + _sec_process(lens, geometry, as_fabricated),
    }
    nav = "".join(f'<a href="#{k}">{_e(t)}</a>' for k, t, _ in _SECTIONS)
    secs = "".join(f'<section id="{k}"{" class=" + chr(34) + "wide" + chr(34) if w else ""}>'
                   f"<h2>{_e(t)}</h2>{body[k]}</section>" for k, t, w in _SECTIONS)
    title = f"Anaglyph caustic lens — {final_name(lens_dir)}"
    return (
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
        f"<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
        f"<title>{_e(title)}</title><style>{_CSS}</style></head><body>"
        f"<header><h1>{_e(title)}</h1><p>A lens of prisms whose sunlight caustic is a "
        "red/cyan stereoscopic image (Lancelle et al., <i>Anaglyph Caustics with Motion "
        "Parallax</i>, CGF 2016). Look at the anaglyph with red/cyan glasses, red filter on "
        f"the left eye.</p><nav>{nav}</nav></header><main>{secs}</main></body></html>\n"
    )


def write_report(lens_dir) -> Path:
    """Write ``report.html`` into a lens folder, atomically.

    Parameters
    ----------
    lens_dir : str, Path or LensFolder
        A folder written by ``anaglyph-caustics design``, or what
        :func:`~anaglyph_caustics.exchange.lens_folder.read_lens_folder` read from one;
        works without a simulation (those sections then say how to run it).

    Returns
    -------
    Path
        ``lens_dir/report.html``.
    """
    text = build_report_html(lens_dir)
    path = Path(getattr(lens_dir, "path", lens_dir)) / REPORT_FILE
    with atomic_file(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path
