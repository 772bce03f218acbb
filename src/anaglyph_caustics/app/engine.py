"""The app's engine: one :class:`Session` per browser tab, on the package's own pipeline.

Nothing here knows about HTTP. A session holds the inputs of one tab, its current design
and geometry, and a working folder of its own; every step calls the functions the command
line calls (``inputs.resolve_inputs``, ``design.design``, ``design.relax_again``,
``exchange.preview.ideal_caustic``, ``geometry.build_geometry``, ``simulation.tracer.trace``,
``simulation.run.analyse``, ``api._write_lens``, ``report.write_report``), so the app and
the command line cannot drift apart.

Units: the page speaks millimetres and degrees, as the command line does; they are
converted to SI (metres, radians) by :func:`parameters_from_form` before anything else.
"""

from __future__ import annotations

import base64
import dataclasses
import functools
import io
import math
import secrets
import shutil
import threading
import time
import zipfile
from pathlib import Path

import numpy as np

from .._choices import check_cue_kind
from ..errors import InputError
from ..inputs import resolve_inputs

__all__ = [
    "MAX_UPLOAD_BYTES",
    "MAX_PIXELS",
    "MAX_EXAMPLE_WIDTH",
    "UPLOAD_EXTENSIONS",
    "PARAMETERS",
    "parameter_spec",
    "parameters_from_form",
    "Session",
    "TraceSettings",
    "ENGINE_LOCK",
    "warm_up",
]

#: Largest upload, bytes per file.
MAX_UPLOAD_BYTES = 16 * 1024 * 1024
#: Largest image, pixels (width × height), of an upload or an example: the live preview
#: stays interactive up to about this size on a 2-core machine.
MAX_PIXELS = 400 * 300
#: Widest built-in example the page offers, pixels.
MAX_EXAMPLE_WIDTH = 400
#: Extensions an upload may have (those of :mod:`anaglyph_caustics.inputs`).
UPLOAD_EXTENSIONS = (".png", ".tif", ".tiff", ".npy", ".pfm")
#: File types of an uploaded stereo pair's views (photographs).
STEREO_EXTENSIONS = (".png", ".tif", ".tiff", ".jpg", ".jpeg")
#: The numba kernels are parallel and not re-entrant across threads: every call into the
#: engine that may run one holds this lock.
ENGINE_LOCK = threading.RLock()

_MATERIALS = ("pmma", "pmma-sultanova", "polycarbonate", "n-bk7")
_PROFILES = ("planar", "single-curved", "double-curved")
_ALIGNMENTS = ("common-height", "threshold", "thick")


@functools.lru_cache(maxsize=1)
def _design_help() -> dict:
    from ..cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")  # noqa: SLF001
    return {a.dest: " ".join((a.help or "").split())
            for a in sub.choices["design"]._actions}  # noqa: SLF001


def _cli_help(dest: str) -> str:
    """Return the ``design`` command's help text of option ``dest`` (one source of truth)."""
    return _design_help()[dest]


def _defaults():
    from ..geometry import GeometryParameters
    from ..parameters import DesignParameters, Setup

    dp, sp, gp = DesignParameters(), Setup(), GeometryParameters()
    return {
        "screen_distance_mm": sp.screen_distance * 1e3,
        # for an example the CLI makes the caustic as wide as the screen distance (§6.1)
        "caustic_width_mm": sp.screen_distance * 1e3,
        "overall_intensity": dp.overall_intensity,
        "error_balance": dp.error_balance,
        "max_angle_deg": math.degrees(dp.max_angle),
        "material": dp.material if isinstance(dp.material, str) else dp.material.name,
        "profile": gp.profile,
        "alignment": gp.alignment,
        "intensity_encoding": dp.intensity_encoding,
        "process": "none",
    }


#: The parameters the page shows: name → (label, unit, kind, range or choices, CLI option
#: whose help text is the hover explanation, or an explanation of its own).
PARAMETERS = {
    "screen_distance_mm": ("screen distance z_h", "mm", "number", (20.0, 2000.0, 1.0),
                           "screen_distance_mm"),
    "caustic_width_mm": ("caustic width on the wall", "mm", "number", (5.0, 2000.0, 1.0),
                         "the width W·p_s of the caustic image on the screen, mm; the pixel "
                         "size p_s is this divided by the image width (the command line's "
                         "default for an example: as wide as the screen distance, §6.1)"),
    "overall_intensity": ("S, overall intensity", "", "range", (0.1, 4.0, 0.05),
                          "overall_intensity"),
    "error_balance": ("ω^l, error balance", "", "range", (0.5, 0.995, 0.005), "error_balance"),
    "max_angle_deg": ("maximum angle", "°", "number", (5.0, 42.0, 0.5), "max_angle_deg"),
    "material": ("material", "", "select", _MATERIALS, "material"),
    "profile": ("prism profile", "", "select", _PROFILES, "profile"),
    "alignment": ("alignment", "", "select", _ALIGNMENTS, "alignment"),
    "intensity_encoding": ("intensity encoding", "", "select", ("linear", "srgb"),
                           "intensity_encoding"),
    "process": ("fabrication process", "", "select", ("none", "laser", "mill", "print"),
                "process"),
}


def parameter_spec() -> list:
    """List the parameters for the page: name, label, unit, kind, range, default, help."""
    d = _defaults()
    out = []
    for name, (label, unit, kind, rng, helper) in PARAMETERS.items():
        text = _cli_help(helper) if helper in (
            "screen_distance_mm", "overall_intensity", "error_balance", "max_angle_deg",
            "material", "profile", "alignment", "intensity_encoding", "process") else helper
        item = {"name": name, "label": label, "unit": unit, "kind": kind,
                "default": d[name], "help": text}
        if kind == "select":
            item["choices"] = list(rng)
        else:
            item["min"], item["max"], item["step"] = rng
        out.append(item)
    return out


def _number(form, name, lo, hi):
    v = form.get(name)
    try:
        v = float(v)
    except (TypeError, ValueError):
        raise InputError(f"{name.replace('_', ' ')} must be a number, got {v!r}") from None
    if not (math.isfinite(v) and lo <= v <= hi):
        raise InputError(f"{name.replace('_', ' ')} must lie between {lo:g} and {hi:g}, got {v:g}")
    return v


def _choice(form, name, choices):
    v = form.get(name)
    if v not in choices:
        raise InputError(f"{name.replace('_', ' ')} must be one of {', '.join(choices)}, got {v!r}")
    return v


def parameters_from_form(form: dict, width_px: int):
    """Design and geometry parameters (SI) from the page's values (mm, degrees).

    Parameters
    ----------
    form : dict
        Values by the names of :data:`PARAMETERS`; missing ones take their defaults.
    width_px : int
        Width W of the input image, pixels (sets the pixel size from the caustic width).

    Returns
    -------
    DesignParameters, GeometryParameters

    Raises
    ------
    InputError
        A value outside its range or an unknown choice.
    """
    from ..geometry import GeometryParameters
    from ..parameters import DesignParameters, Setup

    f = {**_defaults(), **{k: v for k, v in (form or {}).items() if k in PARAMETERS}}
    num = {k: _number(f, k, *PARAMETERS[k][3][:2])
           for k, spec in PARAMETERS.items() if spec[2] in ("number", "range")}
    sel = {k: _choice(f, k, PARAMETERS[k][3])
           for k, spec in PARAMETERS.items() if spec[2] == "select"}
    z_h = num["screen_distance_mm"] * 1e-3
    pixel = num["caustic_width_mm"] * 1e-3 / int(width_px)
    dp = DesignParameters(
        material=sel["material"], setup=Setup(z_h, pixel), overall_intensity=num[
            "overall_intensity"], error_balance=num["error_balance"],
        max_angle=math.radians(num["max_angle_deg"]),
        intensity_encoding=sel["intensity_encoding"])
    gp = GeometryParameters(profile=sel["profile"], alignment=sel["alignment"])
    return dp, gp


def process_from_form(form: dict):
    """Return the page's fabrication process (a preset) and caustic width (m), or None."""
    from ..process import get_process

    f = {**_defaults(), **{k: v for k, v in (form or {}).items() if k in PARAMETERS}}
    name = _choice(f, "process", PARAMETERS["process"][3])
    if name == "none":
        return None, None
    return get_process(name), _number(f, "caustic_width_mm",
                                      *PARAMETERS["caustic_width_mm"][3][:2]) * 1e-3


# ------------------------------------------------------------------------------ images


def _png(img) -> str:
    """Encode an (H, W) grey or (H, W, 3) image in [0, 1] as a ``data:image/png`` URL."""
    from PIL import Image

    a = np.nan_to_num(np.asarray(img, dtype=float), nan=0.0)
    a = (np.clip(a, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, format="PNG", compress_level=1)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _srgb(x):
    """Linear light in [0, 1] → sRGB display values (IEC 61966-2-1), as ``preview.png``."""
    from ..exchange.preview import _srgb_encode

    return _srgb_encode(x)


def _coloured(v, cmap, lim=None):
    """Colour-mapped (H, W, 3) of a signed map, symmetric limits; NaN shown grey."""
    import matplotlib

    v = np.asarray(v, dtype=float)
    ok = np.isfinite(v)
    if lim is None:
        lim = float(np.max(np.abs(v[ok]))) if ok.any() else 1.0
    lim = lim if lim > 0 else 1.0
    rgb = matplotlib.colormaps[cmap](np.clip(0.5 + 0.5 * np.where(ok, v, 0.0) / lim, 0, 1))[
        ..., :3]
    rgb[~ok] = 0.5
    return rgb, lim


def _range(a):
    a = np.asarray(a, dtype=float)
    ok = np.isfinite(a)
    if not ok.any():
        return [None, None]
    return [float(a[ok].min()), float(a[ok].max())]


# ------------------------------------------------------------------------------ uploads


def _image_size(path: Path, ext: str):
    """(H, W) of an image file from its header alone, or None if it cannot be told."""
    try:
        if ext == ".npy":
            arr = np.load(path, mmap_mode="r", allow_pickle=False)
            return tuple(int(s) for s in arr.shape[:2]) if arr.ndim >= 2 else None
        if ext == ".pfm":
            with open(path, "rb") as fh:
                fh.readline()
                w, h = (int(t) for t in fh.readline().split()[:2])
            return h, w
        from PIL import Image

        with Image.open(path) as im:
            w, h = im.size
        return h, w
    except Exception:  # unreadable headers are reported by the real reader below
        return None


def _check_pixels(hw, what):
    if hw is not None and hw[0] * hw[1] > MAX_PIXELS:
        raise InputError(
            f"the {what} image is {hw[1]}×{hw[0]} = {hw[0] * hw[1]} pixels, more than this "
            f"app designs interactively ({MAX_PIXELS}); resize it (e.g. to 400×300) and "
            "upload it again")


# ------------------------------------------------------------------------------ trace


@dataclasses.dataclass(frozen=True)
class TraceSettings:
    """How the traced preview runs.

    Attributes
    ----------
    photons : int
        Photons in all, over every batch.
    first_batch : int
        Photons of the first batch (its image should arrive within a second).
    max_batch : int
        Largest batch; batches double from ``first_batch`` up to this. A batch is the
        unit of cancellation: a new change waits at most one batch.
    seed : int
        Seed of the first batch; batch k uses ``seed + k``.
    screens : int
        Lens-to-screen distances traced (0.8 z_h to 1.2 z_h, the design distance added).
    supersample : int
        Screen bins per pixel along each axis (1: one bin per pixel, so that each bin
        gathers the most photons; the command line's default is 2).
    """

    photons: int = 4_000_000
    first_batch: int = 150_000
    max_batch: int = 400_000
    seed: int = 0
    screens: int = 5
    supersample: int = 1

    def batches(self):
        """Photon counts of the batches, in order (they sum to ``photons``)."""
        out, done, n = [], 0, self.first_batch
        while done < self.photons:
            c = min(n, self.photons - done)
            out.append(c)
            done += c
            n = min(2 * n, self.max_batch)
        return out


def _combine(acc, r):
    """Return the trace result of ``acc``'s photons and ``r``'s together (other seeds).

    Each batch's images and label moments are energies for its own ``energy_per_photon
    = irradiance · area / n``; the union of the photons, with ``irradiance · area /
    (n_a + n_r)`` each, is the photon-weighted mean of the two.
    """
    if acc is None:
        return r
    na, nr = acc.emitted, r.emitted
    n = na + nr
    wa, wr = na / n, nr / n
    counts = {k: getattr(acc, k) + getattr(r, k) for k in (
        "emitted", "to_screen_direct", "to_screen_ghost", "returned_up", "lost_side",
        "stray_max_bounces")}
    fates = {k: acc.weighted_fates.get(k, 0.0) + r.weighted_fates.get(k, 0.0)
             for k in set(acc.weighted_fates) | set(r.weighted_fates)}
    elapsed = acc.elapsed_s + r.elapsed_s
    return dataclasses.replace(
        acc,
        weighted_fates=fates,
        images=acc.images * wa + r.images * wr,
        label_moments=acc.label_moments * wa + r.label_moments * wr,
        energy_per_photon=acc.energy_per_photon * na / n,
        params=acc.params.replace(photons=n),
        elapsed_s=elapsed,
        photons_per_second=n / elapsed if elapsed > 0 else math.inf,
        **counts,
    )


# ------------------------------------------------------------------------------ session


class Session:
    """The work of one browser tab: inputs, design, geometry, traced result, files.

    Parameters
    ----------
    root : Path
        Folder under which the session makes its own working folder (removed by
        :meth:`close`).
    """

    def __init__(self, root: Path):
        self.id = secrets.token_urlsafe(18)
        self.folder = Path(root) / f"tab-{secrets.token_hex(8)}"
        self.folder.mkdir(mode=0o700)
        self._lock = threading.RLock()
        self.source = None            # dict: how the inputs came (example or upload)
        self.intensity = None         # (H, W) arrays of the inputs
        self.cue = None
        self.cue_kind = "disparity"
        self.cue_unit = ""
        self.design = None
        self.design_params = None
        self.geometry_params = None
        self.process = self.caustic_width = None
        self._geometry = None
        self.trace_result = None
        self.uploads = {}             # role → (path, original name)
        self.closed = False
        self.cancel_trace = lambda: None  # the server sets its trace runner's cancel here
        self._target_png = None

    # -------------------------------------------------------------- inputs
    def set_example(self, name: str, width: int | None = None) -> dict:
        """Load a built-in example at ``width`` pixels (default 200)."""
        width = 200 if width is None else width
        if isinstance(width, bool) or not isinstance(width, int) or not (
                16 <= width <= MAX_EXAMPLE_WIDTH):
            raise InputError(
                f"example width must be a whole number from 16 to {MAX_EXAMPLE_WIDTH} px, "
                f"got {width!r}")
        with ENGINE_LOCK:
            res = resolve_inputs(example=name, width=width)
        inten, cue = res.intensity, res.cue
        _check_pixels(inten.shape, "example")
        info = res.source.get("info") or {}
        return self._set_inputs(inten, cue, {"example": name, "width": width},
                                res.cue_kind, info.get("cue_unit", ""))

    def save_upload(self, role: str, filename: str, data: bytes) -> dict:
        """Keep an uploaded file in the working folder.

        ``role`` is "intensity" or "cue" (the two images of a design), or "left" or
        "right" (the views of a stereo pair). The file is stored under a fixed name (the
        role plus a whitelisted extension); the name the browser gave is used only in
        messages.
        """
        if role not in ("intensity", "cue", "left", "right"):
            raise InputError(f"unknown upload {role!r}; upload an intensity or a cue image, "
                             "or the left and right views of a stereo pair")
        name = Path(str(filename or "")).name[:120] or "(unnamed)"
        ext = Path(name).suffix.lower()
        if role in ("left", "right"):
            if ext not in STEREO_EXTENSIONS:
                raise InputError(f"{name}: the {role} view must be one of "
                                 f"{', '.join(STEREO_EXTENSIONS)}; convert it")
        elif ext not in UPLOAD_EXTENSIONS or (role == "intensity" and ext == ".pfm"):
            allowed = [e for e in UPLOAD_EXTENSIONS if role == "cue" or e != ".pfm"]
            raise InputError(
                f"{name}: the {role} image must be one of {', '.join(allowed)}; convert it")
        if len(data) > MAX_UPLOAD_BYTES:
            raise InputError(f"{name} is larger than {MAX_UPLOAD_BYTES >> 20} MiB; "
                             "give a smaller image")
        if not data:
            raise InputError(f"{name} is empty; choose the image file again")
        path = self.folder / f"upload-{role}{ext}"
        for old in self.folder.glob(f"upload-{role}.*"):
            old.unlink()
        path.write_bytes(data)
        self.uploads[role] = (path, name)
        return {"role": role, "name": name, "bytes": len(data)}

    def set_stereo(self, width: int | None = None) -> dict:
        """Load the uploaded stereo pair: the left view and its disparity (``stereo``).

        ``width`` resizes the result (pixels; default 200, as the command line's demo).
        """
        missing = [r for r in ("left", "right") if r not in self.uploads]
        if missing:
            raise InputError(f"upload the {' and the '.join(missing)} view first")
        width = 200 if width is None else width
        if isinstance(width, bool) or not isinstance(width, int) or not (
                16 <= width <= MAX_EXAMPLE_WIDTH):
            raise InputError(f"stereo width must be a whole number from 16 to "
                             f"{MAX_EXAMPLE_WIDTH} px, got {width!r}")
        (pl, nl), (pr, nr) = self.uploads["left"], self.uploads["right"]
        for p, n in ((pl, "left"), (pr, "right")):
            if p.suffix.lower() in (".png", ".tif", ".tiff"):
                _check_pixels(_image_size(p, p.suffix.lower()), f"{n} view")
        try:
            with ENGINE_LOCK:
                res = resolve_inputs(stereo=(pl, pr), width=width)
        except InputError as exc:  # name the user's files, not the working folder
            msg = str(exc)
            for p, n in ((pl, nl), (pr, nr)):
                msg = msg.replace(str(p.absolute()), n).replace(str(p), n)
            raise InputError(msg) from None
        _check_pixels(res.intensity.shape, "stereo pair")
        return self._set_inputs(res.intensity, res.cue, {"stereo": [nl, nr], "width": width},
                                res.cue_kind, "px of the pair")

    def set_uploaded(self, cue_kind: str = "disparity") -> dict:
        """Load the two uploaded images as the inputs (``cue_kind``: disparity or depth)."""
        check_cue_kind(cue_kind)
        missing = [r for r in ("intensity", "cue") if r not in self.uploads]
        if missing:
            raise InputError(f"upload the {' and the '.join(missing)} image first")
        (pi, ni), (pc, nc) = self.uploads["intensity"], self.uploads["cue"]
        _check_pixels(_image_size(pi, pi.suffix.lower()), "intensity")
        _check_pixels(_image_size(pc, pc.suffix.lower()), "cue")
        try:
            res = resolve_inputs(pi, pc, cue_kind=cue_kind)
            inten, cue = res.intensity, res.cue
        except InputError as exc:  # name the user's files, not the working folder
            msg = str(exc).replace(str(pi.absolute()), ni).replace(str(pi), ni)
            msg = msg.replace(str(pc.absolute()), nc).replace(str(pc), nc)
            raise InputError(msg) from None
        _check_pixels(inten.shape, "intensity")
        unit = {"disparity": "input units", "depth": "input depth units",
                "parallax": "input units"}[cue_kind]
        return self._set_inputs(inten, cue, {"upload": [ni, nc]}, cue_kind, unit)

    def _set_inputs(self, inten, cue, source, cue_kind, cue_unit) -> dict:
        with self._lock:
            self.intensity, self.cue = inten, cue
            self.source, self.cue_kind, self.cue_unit = source, cue_kind, cue_unit
            self.design = None
            self._geometry = None
            self.trace_result = None
        h, w = inten.shape
        crgb, _ = _coloured(cue - np.nanmedian(cue), "RdBu_r")
        return {
            "source": source, "width": w, "height": h, "cue_kind": cue_kind,
            "cue_unit": cue_unit,
            "intensity_range": _range(inten), "cue_range": _range(cue),
            "intensity_png": _png(inten), "cue_png": _png(crgb),
        }

    # -------------------------------------------------------------- design preview
    def update(self, form: dict) -> dict:
        """Design for the page's values and return the live preview (JSON-ready).

        Only S and ω^l changed: the stored targets are relaxed again
        (:func:`~anaglyph_caustics.design.relax_again`); anything else: a new design.
        """
        from .. import design as design_mod

        if self.intensity is None:
            raise InputError("choose an example or upload two images first")
        t0, c0 = time.perf_counter(), time.process_time()
        dp, gp = parameters_from_form(form, self.intensity.shape[1])
        proc, caustic_width = process_from_form(form)
        with ENGINE_LOCK:
            old = self.design
            same_targets = proc is None and self.process is None and old is not None and (
                old.params.replace(overall_intensity=dp.overall_intensity,
                                   error_balance=dp.error_balance) == dp)
            if same_targets:
                des = design_mod.relax_again(old, overall_intensity=dp.overall_intensity,
                                             error_balance=dp.error_balance)
            elif proc is None:
                des = design_mod.design(self.intensity, self.cue, dp, cue_kind=self.cue_kind)
            else:  # the command line's path: rows of the sheet, the constrained design
                from ..api import _process_grid
                from ..constrained import constrain

                pdp, inten, cue = _process_grid(dp, self.intensity, self.cue, proc,
                                                caustic_width)
                gp = gp.for_process(proc)
                des = design_mod.design(inten, cue, pdp, cue_kind=self.cue_kind)
                des, _ = constrain(des, proc, alignment=gp.alignment)
            t_design = time.perf_counter() - t0
            out = self._preview(des, same_targets)
        with self._lock:
            self.design, self.design_params, self.geometry_params = des, dp, gp
            self.process, self.caustic_width = proc, caustic_width
            self._geometry = None
            self.trace_result = None
        # wall seconds, and CPU seconds of the server process (all threads): on a busy
        # machine the second is the steadier figure
        out["seconds"] = {"design": t_design, "total": time.perf_counter() - t0,
                          "cpu": time.process_time() - c0}
        out["relaxed_again"] = bool(same_targets)
        return out

    def _preview(self, des, same_targets=False) -> dict:
        from ..caustic import ideal_caustic

        im = ideal_caustic(des, supersample=2)
        if not (same_targets and self._target_png):  # S and ω^l leave the target as it is
            self._target_png = _png(_srgb(im["target"]))
        red, cyan = _srgb(im["red"]), _srgb(im["cyan"])
        act = np.asarray(des.active, bool)
        ei = np.abs(des.intensity_error[act])
        ed = np.abs(des.disparity_error[act])
        ei_rgb, ei_lim = _coloured(np.where(act, des.intensity_error, np.nan), "RdBu_r")
        ed_rgb, ed_lim = _coloured(np.where(act, des.disparity_error, np.nan), "PuOr_r")
        st = des.history
        p = des.params
        w = des.shape[1]

        def q(a, k):
            return float(np.percentile(a, k)) if a.size else 0.0

        return {
            "images": {
                "red": _png(red),
                "cyan": _png(cyan),
                # the anaglyph is (red, cyan, cyan), each channel through the same transfer
                "anaglyph": _png(np.stack([red, cyan, cyan], axis=-1)),
                "target": self._target_png,
                "intensity_error": _png(ei_rgb),
                "disparity_error": _png(ed_rgb),
            },
            "figures": {
                "size_px": [w, des.shape[0]],
                "pixel_size_mm": p.setup.pixel_size * 1e3,
                "caustic_size_mm": [w * p.setup.pixel_size * 1e3,
                                    des.shape[0] * p.setup.pixel_height * 1e3],
                "overlaps_initial": int(st.overlaps[0]),
                "overlaps_final": int(st.overlaps[-1]),
                "iterations": len(st.overlaps) - 1,
                "mean_abs_intensity_error": float(ei.mean()) if ei.size else 0.0,
                "p95_abs_intensity_error": q(ei, 95),
                "mean_abs_disparity_error": float(ed.mean()) if ed.size else 0.0,
                "p95_abs_disparity_error": q(ed, 95),
                "intensity_error_scale": ei_lim,
                "disparity_error_scale": ed_lim,
                "active_fraction": float(act.mean()),
                "max_abs_target_disparity_mm": float(np.abs(des.target_disparity[act]).max()
                                                     * 1e3) if act.any() else 0.0,
                "screen_distance_mm": des.screen_distance * 1e3,
            },
        }

    def parallax(self, distance_mm: float) -> dict:
        """Return the ideal anaglyph with the lens ``distance_mm`` above the screen (JSON).

        The design's prisms, unchanged, with their lowest points at the new height: the
        landing positions of Eqs. 1-4 at that height (:func:`.caustic.ideal_caustic`).
        """
        from ..caustic import ideal_caustic
        from ..parameters import Setup

        des = self._need_design()
        s = _number({"d": distance_mm}, "d", 1.0, 10000.0) * 1e-3
        sp = des.params.setup
        moved = dataclasses.replace(des, params=des.params.replace(
            setup=Setup(s, sp.pixel_size, sp.row_height)))
        im = ideal_caustic(moved, supersample=2)
        return {"distance_mm": s * 1e3, "anaglyph": _png(_srgb(im["anaglyph"]))}

    def _need_design(self):
        if self.design is None:
            raise InputError("no design yet: choose an example or upload images first")
        return self.design

    # -------------------------------------------------------------- geometry and 3-D
    def geometry(self):
        """Return the row outlines of the current design (built once per design)."""
        from ..geometry import build_geometry

        des = self._need_design()
        with self._lock:
            if self._geometry is not None and self._geometry[0] is des:
                return self._geometry[1]
        with ENGINE_LOCK:
            g = build_geometry(des, self.geometry_params)
        with self._lock:
            if self.design is des:
                self._geometry = (des, g)
        return g

    def lens3d(self) -> bytes:
        """Return the lens for the 3-D view, binary (little-endian).

        ``uint32`` length L of a JSON header, the header (UTF-8, padded with spaces to a
        multiple of 4), then ``float32`` (x, z) pairs of every row outline, millimetres,
        with x = 0 at the lens's centre and z = 0 at its lowest point. The header gives
        every row's ``y0``, ``y1`` (mm), ``start`` and ``count`` (vertices) and the lens's
        dimensions, mass and sheet count.
        """
        import json

        from ..exchange.layout import layout_rows
        from ..exchange.mesh import expected_volume
        from ..materials import get_material

        g = self.geometry()
        with ENGINE_LOCK:
            sheets = layout_rows(g).n_sheets
        verts = [np.asarray(r.vertices, dtype=float) for r in g.rows]
        allv = np.concatenate(verts)
        x_mid = 0.5 * (allv[:, 0].min() + allv[:, 0].max())
        z_min = allv[:, 1].min()
        rows, start, parts = [], 0, []
        for r, v in zip(g.rows, verts, strict=True):
            v2 = np.column_stack([(v[:, 0] - x_mid) * 1e3, (v[:, 1] - z_min) * 1e3])
            parts.append(v2.astype("<f4"))
            rows.append({"row": int(r.row), "y0": r.y_min * 1e3, "y1": r.y_max * 1e3,
                         "start": start, "count": len(v)})
            start += len(v)
        y0 = min(r.y_min for r in g.rows)
        y1 = max(r.y_max for r in g.rows)
        volume = expected_volume(g)
        mat = get_material(self.design.params.material)
        density = float(getattr(mat, "density", 1180.0) or 1180.0)
        header = {
            "rows": rows,
            "size_mm": [float(np.ptp(allv[:, 0]) * 1e3), (y1 - y0) * 1e3,
                        float(np.ptp(allv[:, 1]) * 1e3)],
            "volume_cm3": volume * 1e6,
            "mass_g": volume * density * 1e3,
            "density_kg_m3": density,
            "sheets": int(sheets),
            "row_count": len(g.rows),
            "sheet_thickness_mm": self.design.params.setup.pixel_height * 1e3,
            "screen_distance_mm": self.design.screen_distance * 1e3,
            "profile": self.geometry_params.profile,
            "alignment": self.geometry_params.alignment,
        }
        hb = json.dumps(header).encode()
        hb += b" " * (-len(hb) % 4)
        return len(hb).to_bytes(4, "little") + hb + b"".join(p.tobytes() for p in parts)

    # -------------------------------------------------------------- traced preview
    def trace(self, settings: TraceSettings, cancelled, emit) -> None:
        """Trace the current lens in batches, calling ``emit(message)`` after each.

        Parameters
        ----------
        settings : TraceSettings
        cancelled : callable
            Returns True once the trace should stop (checked before every batch).
        emit : callable
            Called with JSON-ready dicts: ``{"type": "trace", "images": ..., "metrics":
            ..., "photons": n, "of": total, "done": bool, "elapsed_s": s}``.
        """
        from ..simulation import SimulationParameters
        from ..simulation.run import analyse, default_screen_distances, with_design_screen
        from ..simulation.tracer import TraceLens, trace

        t0 = time.perf_counter()
        des = self._need_design()
        geom = self.geometry()
        z_h = float(des.screen_distance)
        screens = with_design_screen(default_screen_distances(z_h, settings.screens), z_h)
        acc = None
        batches = settings.batches()
        for k, n in enumerate(batches):
            if cancelled():
                return
            params = SimulationParameters(photons=n, seed=settings.seed + k,
                                          screen_distances=screens, batch_size=n,
                                          supersample=settings.supersample)
            with ENGINE_LOCK:
                if cancelled():
                    return
                r = trace(TraceLens.from_design(des, geom), params)
                if cancelled():  # a change is waiting for the engine: no measurement
                    return
                acc = _combine(acc, r)
                images, _, metrics = analyse(acc, des, geom)
            done = k == len(batches) - 1
            if done and self.design is des:
                with self._lock:
                    self.trace_result = (des, geom, acc, images, metrics)
            frames = images["parallax_frames"][: len(screens)] if done else []
            emit({
                "type": "trace",
                "photons": int(acc.emitted), "of": int(settings.photons), "done": done,
                "batch": k + 1, "batches": len(batches),
                "elapsed_s": time.perf_counter() - t0,
                "images": {"caustic": _png(images["caustic"]),
                           "anaglyph": _png(images["anaglyph"])},
                "parallax": [{"distance_mm": z * 1e3, "png": _png(f)}
                             for z, f in zip(screens, frames, strict=False)],
                "metrics": _trace_figures(metrics),
            })

    # -------------------------------------------------------------- downloads
    def lens_zip(self) -> Path:
        """Write the lens folder and zip it; return the zip's path in the working folder.

        The folder holds every fabrication file, ``lens.json``, ``preview.png`` and the
        report.

        The folder is made by the command line's own writer (``api._write_lens``); when
        a finished traced preview of the same design exists, its ``simulation/`` folder
        is written too, so the report shows it.
        """
        from .. import api
        from .._atomic import atomic_folder
        from ..exchange.fabrication import FORMATS, FabricationParameters
        from ..report import write_report
        from ..simulation.run import write_simulation_folder

        des = self._need_design()
        src = self.source or {}
        sources = None
        if "example" in src:
            inten = disp = None
            example, width = src["example"], src["width"]
        elif "stereo" in src:
            inten = disp = example = None
            width = src["width"]
            sources = {"stereo": (self.uploads["left"][0], self.uploads["right"][0])}
        else:
            inten, disp = self.uploads["intensity"][0], self.uploads["cue"][0]
            example = width = None
        folder = self.folder / "lens"
        with ENGINE_LOCK, atomic_folder(folder, overwrite=True) as tmp:
            fabrication = FabricationParameters(formats=FORMATS)
            api._write_lens(  # noqa: SLF001
                tmp, inten, disp, example, width, self.design_params, self.cue_kind,
                self.geometry_params, fabrication, None, api.Stages(),
                ["anaglyph-caustics", "serve", "(browser app)"], False, None,
                sources=sources, process=self.process, caustic_width=self.caustic_width)
            tr = self.trace_result
            if tr is not None and tr[0] is des:
                _, _, acc, images, metrics = tr
                from ..simulation.run import analyse

                images, arrays, metrics = analyse(acc, des, tr[1])
                s = int(metrics["screens"]["design_index"])
                write_simulation_folder(tmp, images, arrays, metrics,
                                        screen_image=np.asarray(acc.images)[s])
            write_report(tmp)
        zpath = self.folder / "lens.zip"
        base = "lens-" + (src.get("example") or "upload")
        with zipfile.ZipFile(zpath, "w", compression=zipfile.ZIP_DEFLATED,
                             compresslevel=1) as zf:
            for p in sorted(folder.rglob("*")):
                if p.is_file():
                    zf.write(p, f"{base}/{p.relative_to(folder).as_posix()}")
        return zpath

    def close(self) -> None:
        """Remove the working folder (idempotent)."""
        self.closed = True
        shutil.rmtree(self.folder, ignore_errors=True)


def _trace_figures(m: dict) -> dict:
    keys = ("light_throughput", "stray_light_fraction", "intensity_error_target",
            "intensity_error_design", "intensity_correlation",
            "disparity_error_mean_percent_of_range", "disparity_valid_fraction",
            "disparity_measured_vs_designed_slope")
    out = {k: m.get(k) for k in keys}
    for k in ("intensity_error_target", "intensity_error_design"):
        if isinstance(out[k], dict):  # mean, p95, max, count of |error|
            out[k] = out[k].get("mean")
    out["photons_per_second"] = (m.get("tracer") or {}).get("photons_per_second")
    par = m.get("parallax") or {}
    out["parallax_measured_vs_designed_slope"] = par.get("measured_vs_designed_slope")
    return out


def warm_up() -> float:
    """Compile the numba kernels the app uses on a tiny lens; returns the seconds taken."""
    import tempfile

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="anaglyph-warm-") as d:
        s = Session(Path(d))
        s.set_example("circle", 16)
        s.update({"caustic_width_mm": 16.0})
        s.update({"caustic_width_mm": 16.0, "overall_intensity": 1.5})
        s.parallax(190.0)
        s.lens3d()
        s.trace(TraceSettings(photons=2000, first_batch=1000), lambda: False, lambda m: None)
        s.lens_zip()
        s.close()
    return time.perf_counter() - t0
