"""The ``anaglyph-caustics`` command line.

Commands: ``design``, ``simulate``, ``report``, ``sweep``, ``demo``, ``examples``. Users
type millimetres, nanometres and degrees; everything is converted to SI (metres,
radians) before it reaches the library. Exit codes: 0 success, 2 bad input (an
:class:`~anaglyph_caustics.errors.InputError` or a command-line error), 1 internal error.
Errors are one line on stderr, ``anaglyph-caustics: error: ...``, with a traceback only
under ``--verbose``. See ``docs/cli.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
import traceback
from pathlib import Path

from .errors import InputError

__all__ = ["main", "build_parser", "PROG"]

PROG = "anaglyph-caustics"

EXIT_OK, EXIT_INTERNAL, EXIT_INPUT = 0, 1, 2


class _UsageError(Exception):
    """A command-line usage error (exit code 2)."""


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line and do not exit by themselves."""

    def error(self, message):  # noqa: D102
        raise _UsageError(f"{message} (see {self.prog} --help)")


# --------------------------------------------------------------------------------------
# defaults, read from the dataclasses so that --help never disagrees with the library


def _field_default(module, cls_name, field_name):
    """Default of a dataclass field, or None if the class or field is not available."""
    try:
        mod = __import__(f"anaglyph_caustics.{module}", fromlist=[cls_name])
        cls = getattr(mod, cls_name)
        for f in dataclasses.fields(cls):
            if f.name == field_name:
                if f.default is not dataclasses.MISSING:
                    return f.default
                if f.default_factory is not dataclasses.MISSING:
                    return f.default_factory()
    except Exception:  # the stage may not be importable: help then says "library default"
        return None
    return None


def _fmt(value, scale=1.0, unit="", digits=6):
    if value is None:
        return "library default"
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, (int, float)):
        v = value * scale
        s = f"{v:.{digits}g}"
        return f"{s} {unit}".strip()
    if isinstance(value, (tuple, list)):
        return " ".join(_fmt(v, scale, "", digits) for v in value) + (f" {unit}" if unit else "")
    return str(value)


def _dp(name):
    return _field_default("parameters", "DesignParameters", name)


def _setup(name):
    return _field_default("parameters", "Setup", name)


def _gp(name):
    return _field_default("geometry", "GeometryParameters", name)


def _fp(name):
    return _field_default("exchange.fabrication", "FabricationParameters", name)


def _sp(name):
    return _field_default("simulation", "SimulationParameters", name)


# --------------------------------------------------------------------------------------
# argument types


def _finite(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return v


def _count(text):
    try:
        v = int(float(text))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if v != float(text):
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number")
    return v


def _float_list(text):
    try:
        vals = [float(t) for t in text.replace(";", ",").split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a comma-separated list of numbers, e.g. 0.5,1,2"
        ) from None
    if not vals or not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(f"{text!r} must hold finite numbers, e.g. 0.5,1,2")
    return vals


def parse_screens_mm(text):
    """Parse ``--screens``: ``"150,200,250"`` or a range ``"START:STOP:COUNT"`` (mm).

    Returns
    -------
    list of float
        Screen distances, metres.
    """
    t = text.strip()
    if ":" in t:
        parts = t.split(":")
        if len(parts) != 3:
            raise argparse.ArgumentTypeError(
                f"screen range {text!r} must be START:STOP:COUNT in mm, e.g. 180:220:9"
            )
        try:
            a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"screen range {text!r} must be START:STOP:COUNT in mm, e.g. 180:220:9"
            ) from None
        if n < 1 or not (math.isfinite(a) and math.isfinite(b)):
            raise argparse.ArgumentTypeError(f"screen range {text!r}: COUNT must be at least 1")
        vals = [a] if n == 1 else [a + (b - a) * i / (n - 1) for i in range(n)]
    else:
        vals = _float_list(t)
    if any(v <= 0 for v in vals):
        raise argparse.ArgumentTypeError(f"screen distances {text!r} must be positive millimetres")
    return [v * 1e-3 for v in vals]


#: Fabrication file formats (``exchange.FORMATS``).
FORMATS = ("svg", "dxf", "stl", "3mf", "ply", "obj")


def _formats(text):
    t = text.strip().lower()
    if t in ("all", ""):
        return None
    if t == "none":
        return ()
    names = tuple(s.strip() for s in t.split(",") if s.strip())
    bad = [n for n in names if n not in FORMATS]
    if bad:
        raise argparse.ArgumentTypeError(
            f"unknown format(s) {', '.join(bad)}; choose from {','.join(FORMATS)}, all or none")
    return names


# --------------------------------------------------------------------------------------
# the parser


def _common(p):
    g = p.add_argument_group("output and messages")
    g.add_argument("-q", "--quiet", action="store_true",
                   help="print nothing on success (errors still go to stderr)")
    g.add_argument("-v", "--verbose", action="store_true",
                   help="more detail, and a full traceback on errors")
    return g


def _demo_const(name):
    from . import api

    return getattr(api, name)


def _add_inputs(p, *, demo=False):
    p.add_argument("images", nargs="*", metavar="IMAGE",
                   help="INTENSITY DISPARITY: the intensity image (PNG/TIFF 8/16 bit or float "
                        ".npy, normalised to [0, 1]) and the disparity/depth/parallax image "
                        "(same formats or Middlebury .pfm, any unit), same size"
                   + ("; default: the built-in example" if demo else ""))
    p.add_argument("--example", metavar="NAME", default="motorcycle" if demo else None,
                   help="use a built-in example instead of the two images (list them with "
                        f"`{PROG} examples`)" + ("; default: motorcycle" if demo else ""))
    p.add_argument("--width", type=_count, metavar="PX",
                   default=None,
                   help="resize the example to this width, pixels (default: "
                        + (f"{_demo_const('DEMO_WIDTH')} for the demo" if demo
                           else "the example's own width") + ")")


def _add_design(p, *, demo=False):
    g = p.add_argument_group("design (paper §3-§4)")
    g.add_argument("--screen-distance-mm", type=_finite, metavar="MM",
                   help="z_h: height of the prisms' lowest points above the screen, mm "
                        f"(default {_fmt(_setup('screen_distance'), 1e3, 'mm')})")
    g.add_argument("--pixel-size-mm", type=_finite, metavar="MM",
                   help="p_s: pixel pitch of the caustic on the screen, mm (default "
                        f"{_fmt(_setup('pixel_size'), 1e3, 'mm')}; for a built-in example, "
                        "screen distance / width, so the caustic is as wide as the screen "
                        "distance)")
    g.add_argument("--row-height-mm", type=_finite, metavar="MM",
                   help="vertical pixel pitch = height of one lens row = sheet thickness when "
                        "laser-cut, mm (default: the pixel size, square pixels)")
    g.add_argument("--max-angle-deg", type=_finite, metavar="DEG",
                   help="largest facet angle |α|, degrees, below the critical angle "
                        f"(default {_fmt(_dp('max_angle'), 180 / math.pi, 'degrees', 4)})")
    g.add_argument("--max-disparity-mm", type=_finite, metavar="MM",
                   help="largest |disparity| on the screen, mm (default: the widest range the "
                        "maximum angle allows)")
    g.add_argument("--max-disparity-fraction", type=_finite, metavar="F",
                   help="largest |disparity| as a fraction of d_tm (Eq. 6) instead of mm "
                        "(default: as above; the paper warns that results blur beyond 0.3)")
    g.add_argument("--screen-depth", type=_finite, metavar="F",
                   help="where the screen plane lies in the scene's depth: 0 nearest, 1 farthest "
                        f"(default {_fmt(_dp('screen_depth'))})")
    g.add_argument("--intensity", dest="overall_intensity", type=_finite, metavar="S",
                   help="S, the overall intensity (Eq. 7): 1 = the brightest pixel as bright as "
                        "the sunlit screen; larger is brighter but more overlaps "
                        f"(default {_fmt(_dp('overall_intensity'))})")
    g.add_argument("--error-balance", type=_finite, metavar="W",
                   help="ω^l in (0, 1): each relaxation move of s scales both prisms by "
                        "(ω^l)^(s/p_s); near 1 favours disparity errors, small favours intensity "
                        f"errors (default {_fmt(_dp('error_balance'))})")
    g.add_argument("--step-cap", type=_finite, metavar="PX",
                   help="largest relaxation move per step, pixels "
                        f"(default {_fmt(_dp('step_cap'))})")
    g.add_argument("--max-iterations", type=_count, metavar="N",
                   help="safeguard on relaxation iterations per row "
                        f"(default {_fmt(_dp('max_iterations'))})")
    g.add_argument("--material", metavar="NAME",
                   help="lens material: pmma (Szczurowski), pmma-sultanova, polycarbonate, "
                        "n-bk7, or a refractiveindex.info entry shelf/book/page "
                        "(default pmma)")
    g.add_argument("--lambda-cyan-nm", type=_finite, metavar="NM",
                   help="λ_cyan, design wavelength of the cyan filter, nm (default 486.1, the "
                        "Fraunhofer F line, the cyan filter's centroid under sunlight)")
    g.add_argument("--lambda-red-nm", type=_finite, metavar="NM",
                   help="λ_red, design wavelength of the red filter, nm (default 656.3, the "
                        "Fraunhofer C line, near the red filter's centroid)")
    g.add_argument("--mode", choices=("anaglyph", "parallax", "blend"),
                   help="what the prisms reproduce: disparity through the glasses, parallax "
                        "motion without glasses (§3.1), or a blend of both angles "
                        f"(default {_fmt(_dp('mode'))})")
    g.add_argument("--blend-weight", type=_finite, metavar="W",
                   help="in blend mode, weight of the parallax angle, 0..1 "
                        f"(default {_fmt(_dp('blend_weight'))})")
    g.add_argument("--cue-kind", choices=("disparity", "depth", "parallax"),
                   help="what the second image holds (default disparity, or the example's kind)")
    g.add_argument("--intensity-encoding", choices=("linear", "srgb"),
                   help="linear: the intensity values are the wanted light on the wall (as in "
                        "the paper); srgb: they are a photograph's sRGB values, decoded to "
                        "linear light first so the caustic looks like the photo "
                        + ("(default srgb for the demo, whose pictures are photographs)" if demo
                           else f"(default {_fmt(_dp('intensity_encoding'))})"))
    g.add_argument("--rescale", action="store_true",
                   help="shrink an unreachable disparity range to the reachable one instead of "
                        "refusing (default off)")


def _add_geometry(p):
    g = p.add_argument_group("geometry (paper §4, Figs. 5, 6, 8, 10)")
    g.add_argument("--profile", choices=("planar", "single-curved", "double-curved"),
                   help="prism shape (Fig. 5): planar, single-curved (slightly convex, made of "
                        "planar pieces; the paper's choice) or double-curved "
                        f"(default {_fmt(_gp('profile'))})")
    g.add_argument("--subdivisions", type=_count, metavar="N",
                   help="planar pieces per curved prism "
                        f"(default {_fmt(_gp('subdivisions'))})")
    g.add_argument("--alignment", choices=("common-height", "threshold", "thick"),
                   help="common-height: every prism's lowest point at z_h, vertical steps "
                        "between (Fig. 10a); threshold: steps only where a group grows thicker "
                        "than --thickness-threshold-mm (10b); thick: no steps (10c) "
                        f"(default {_fmt(_gp('alignment'))})")
    g.add_argument("--thickness-threshold-mm", type=_finite, metavar="MM",
                   help="for --alignment threshold, largest thickness of a group of prisms, mm "
                        f"(default {_fmt(_gp('thickness_threshold'), 1e3, 'mm')})")
    g.add_argument("--tooth-mm", type=_finite, metavar="MM",
                   help="largest width of a tooth of the 45° light-blocking zigzag fill, mm "
                        f"(default {_fmt(_gp('zigzag_tooth'), 1e3, 'mm')})")
    g.add_argument("--min-thickness-mm", type=_finite, metavar="MM",
                   help="solid material kept above the highest point of every row, mm "
                        f"(default {_fmt(_gp('min_thickness'), 1e3, 'mm')})")
    g.add_argument("--min-feature-mm", type=_finite, metavar="MM",
                   help="smallest feature the cutter makes (laser beam), mm "
                        f"(default {_fmt(_gp('min_feature'), 1e3, 'mm')})")
    g.add_argument("--end-margin-mm", type=_finite, metavar="MM",
                   help="solid beyond the outermost prisms at both row ends (room for bolt "
                        f"holes), mm (default {_fmt(_gp('end_margin'), 1e3, 'mm')})")


def _pp(name):
    from .postprocess import PostprocessParameters

    return getattr(PostprocessParameters(), name)


def _add_postprocess(p):
    g = p.add_argument_group("fabrication post-processing (paper §5, Fig. 11; off by default)")
    g.add_argument("--postprocess", action="store_true",
                   help="swap prisms between similar neighbours (Fig. 11a) and close small gaps "
                        "(Fig. 11b) for easier cutting, within a disparity-error limit "
                        "(default off)")
    g.add_argument("--no-swap", action="store_true",
                   help="with --postprocess, do not swap prisms (default: swap)")
    g.add_argument("--no-close-gaps", action="store_true",
                   help="with --postprocess, do not close small gaps (default: close)")
    g.add_argument("--merge-dark", action="store_true",
                   help="with --postprocess, merge runs of dark pixels of similar depth into one "
                        "brighter pixel before the design (§5 dithering; default off)")
    g.add_argument("--swap-angle-deg", type=_finite, metavar="DEG",
                   help="neighbours within this angle count as similar, degrees "
                        f"(default {_fmt(_pp('swap_angle_deg'))}°)")
    g.add_argument("--max-disparity-error", type=_finite, metavar="F",
                   help="largest disparity error a post-processing step may introduce, as a "
                        f"fraction of max|D| (default {_fmt(_pp('max_disparity_error'))})")
    g.add_argument("--min-prism-width-mm", type=_finite, metavar="MM",
                   help="gaps and prism groups narrower than this are closed, mm "
                        f"(default {_fmt(_pp('min_prism_width'), 1e3, 'mm')})")
    g.add_argument("--dark-threshold", type=_finite, metavar="I",
                   help="with --merge-dark, pixels darker than this intensity (0-1) are merged "
                        f"(default {_fmt(_pp('dark_threshold'))})")


def _with_postprocess(args, names):
    """Stage names, with the post-processing stage when it is asked for."""
    if getattr(args, "postprocess", False):
        names.insert(names.index("design") + 1, "post-processing")
    return names


def postprocess_parameters(args):
    """``PostprocessParameters`` from parsed arguments, or None without ``--postprocess``."""
    if not getattr(args, "postprocess", False):
        for flag in ("no_swap", "no_close_gaps", "merge_dark"):
            if getattr(args, flag, False):
                raise InputError(f"--{flag.replace('_', '-')} needs --postprocess")
        return None
    from .postprocess import PostprocessParameters

    mm = args.min_prism_width_mm
    return _make(PostprocessParameters, swap=False if args.no_swap else None,
                 close_gaps=False if args.no_close_gaps else None,
                 merge_dark=True if args.merge_dark else None,
                 swap_angle_deg=args.swap_angle_deg,
                 max_disparity_error=args.max_disparity_error,
                 min_prism_width=None if mm is None else mm * 1e-3,
                 dark_threshold=args.dark_threshold)


def _add_fabrication(p):
    g = p.add_argument_group("fabrication files (millimetres)")
    sw, sh = _fp("sheet_width_mm"), _fp("sheet_height_mm")
    default_sheet = f"{_fmt(sw)} × {_fmt(sh)} mm" if sw is not None else "library default"
    g.add_argument("--sheet-mm", type=_finite, nargs=2, metavar=("W", "H"),
                   help=f"laser-cutter sheet width and height, mm (default {default_sheet})")
    g.add_argument("--kerf-mm", type=_finite, metavar="MM",
                   help="laser kerf to compensate (half of it offsets each outline), mm "
                        f"(default {_fmt(_fp('kerf_mm'), 1, 'mm')})")
    g.add_argument("--bolt-diameter-mm", type=_finite, metavar="MM",
                   help="diameter of the holes for the bolts that hold the stacked rows, mm; 0 "
                        f"for no holes (default {_fmt(_fp('bolt_diameter_mm'), 1, 'mm')})")
    g.add_argument("--formats", type=_formats, metavar="LIST",
                   help=f"fabrication files to write, comma-separated from {','.join(FORMATS)}, "
                        "or all / none (default all)")


def _add_simulation(p, *, demo=False):
    g = p.add_argument_group("simulation (photon tracing)")
    ph = _sp("photons")
    g.add_argument("--photons", type=_count, metavar="N",
                   help="number of photons traced (default "
                        + (f"{_demo_const('DEMO_PHOTONS')} for the demo" if demo else _fmt(ph))
                        + ")")
    g.add_argument("--seed", type=_count, metavar="S",
                   help=f"random seed, for a reproducible run (default {_fmt(_sp('seed'))})")
    g.add_argument("--sun-deg", type=_finite, metavar="DEG",
                   help="angular diameter of the sun, degrees; 0 for parallel light "
                        f"(default {_fmt(_sp('sun_diameter'), 180 / math.pi, 'degrees', 4)})")
    g.add_argument("--spectrum", choices=("astm-g173", "d65", "flat"),
                   help="light spectrum: ASTM G173 direct + circumsolar sunlight, CIE D65, or "
                        "flat (equal energy) "
                        f"(default {_fmt(_sp('spectrum'))})")
    g.add_argument("--screens", type=parse_screens_mm, metavar="MM",
                   help="lens-to-screen distances for the parallax sequence, mm: a list "
                        "180,200,220 or a range START:STOP:COUNT such as 180:220:9; the design "
                        "distance is always added (default: 9 screens from 0.8 to 1.2 times "
                        "the screen distance)")
    g.add_argument("--side-faces", choices=("sheet", "glued"),
                   help="row side faces: sheet = separate polished sheets (total internal "
                        "reflection), glued = one solid, light crosses into the next row "
                        f"(default {_fmt(_sp('side_faces'))})")


def _add_output(p, *, default=None, required=False):
    p.add_argument("-o", "--output", metavar="DIR", default=default, required=required,
                   help="folder to write" + (f" (default {default})" if default else ""))
    p.add_argument("--force", action="store_true",
                   help="replace an existing output folder (only once the new one is complete)")


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser of ``anaglyph-caustics`` (all commands)."""
    parser = _Parser(
        prog=PROG,
        description="Design prism lenses whose sunlight caustic is a red/cyan stereoscopic "
                    "image with motion parallax (Lancelle et al., CGF 2016). Lengths on the "
                    "command line are millimetres, wavelengths nanometres, angles degrees.",
        epilog="Exit codes: 0 success, 2 bad input, 1 internal error. "
               f"Start with `{PROG} demo`.",
    )
    from . import __version__

    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser("design", help="design a lens: lens.json, preview and fabrication files",
                       description="Design a lens from INTENSITY DISPARITY (or --example NAME) "
                                   "and write its folder: lens.json, preview.png, history.json, "
                                   "rows.svg/dxf, lens.stl/3mf/ply/obj, run.json.")
    _add_inputs(p)
    _add_output(p, required=True)
    _add_design(p)
    _add_geometry(p)
    _add_postprocess(p)
    _add_fabrication(p)
    _common(p)

    p = sub.add_parser("simulate", help="photon-trace a lens folder into LENS_DIR/simulation",
                       description="Trace sunlight through the lens of LENS_DIR and write "
                                   "simulation/: caustic, views through each filter, anaglyph, "
                                   "parallax animation, error maps, metrics.json.")
    p.add_argument("lens_dir", metavar="LENS_DIR", help="a folder written by design")
    _add_simulation(p)
    g = p.add_argument_group("outline")
    g.add_argument("--outline", choices=("as-fabricated", "as-designed"),
                   help="trace the outline the process's tool leaves, or the ideal designed "
                        "one (default: as-fabricated when the lens has one)")
    g.add_argument("--compare", action="store_true",
                   help="also trace the other outline into simulation-as-designed/ "
                        "(or simulation-as-fabricated/) and set both error sets side by "
                        "side in metrics.json and the report (default: only the chosen "
                        "outline)")
    _common(p)

    p = sub.add_parser("report", help="write LENS_DIR/report.html",
                       description="Write a self-contained report.html into LENS_DIR (works "
                                   "with or without a simulation).")
    p.add_argument("lens_dir", metavar="LENS_DIR", help="a folder written by design")
    _common(p)

    p = sub.add_parser("sweep", help="parameter study over S and ω^l (paper Fig. 14)",
                       description="Relax a design again over a grid of S and ω^l and write "
                                   "sweep.png (previews labelled with their errors), "
                                   "sweep_errors.png and sweep.json. Give LENS_DIR, or "
                                   "INTENSITY DISPARITY, or --example NAME.")
    _add_inputs(p)
    p.add_argument("--intensities", type=_float_list, metavar="LIST",
                   help="values of S, comma-separated (default 0.5,1,1.5,2)")
    p.add_argument("--error-balances", type=_float_list, metavar="LIST",
                   help="values of ω^l in (0, 1), comma-separated (default 0.5,0.8,0.9,0.97)")
    _add_output(p)
    _add_design(p)
    _common(p)

    p = sub.add_parser("demo", help="design, fabrication files, simulation and report at once",
                       description="The whole pipeline on a built-in example (motorcycle by "
                                   "default) or your own INTENSITY DISPARITY pair: design, every "
                                   "fabrication file, simulation, report. Open report.html.")
    _add_inputs(p, demo=True)
    _add_output(p, default="anaglyph-demo")
    _add_design(p, demo=True)
    _add_geometry(p)
    _add_postprocess(p)
    _add_fabrication(p)
    _add_simulation(p, demo=True)
    _common(p)

    p = sub.add_parser("examples", help="list the built-in examples",
                       description="List the built-in examples with a description.")
    _common(p)
    return parser


# --------------------------------------------------------------------------------------
# from arguments to parameter objects (SI)


def _given(args, name):
    return getattr(args, name, None) is not None


def _make(cls, **kw):
    """Build a parameter dataclass from the options the user gave (None = default)."""
    kw = {k: v for k, v in kw.items() if v is not None}
    if isinstance(cls, str):  # lazy: "module:Class", imported only when an option is given
        if not kw:
            return None
        mod, name = cls.split(":")
        cls = getattr(__import__(f"anaglyph_caustics.{mod}", fromlist=[name]), name)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(kw) - names
    if unknown:  # an interface mismatch: an internal error, not the user's fault
        raise RuntimeError(f"{cls.__name__} has no field(s) {', '.join(sorted(unknown))}")
    return cls(**kw)


def design_parameters(args):
    """:class:`DesignParameters` from parsed arguments (mm, nm, degrees → SI)."""
    from .materials import Glasses
    from .parameters import DesignParameters, Setup

    def mm(name):
        v = getattr(args, name, None)
        return None if v is None else v * 1e-3

    setup = _make(Setup, screen_distance=mm("screen_distance_mm"),
                  pixel_size=mm("pixel_size_mm"), row_height=mm("row_height_mm"))
    g_kw = {}
    if _given(args, "lambda_cyan_nm"):
        g_kw["wavelength_cyan"] = args.lambda_cyan_nm * 1e-9
    if _given(args, "lambda_red_nm"):
        g_kw["wavelength_red"] = args.lambda_red_nm * 1e-9
    glasses = Glasses(**g_kw)
    return _make(
        DesignParameters,
        material=args.material,
        glasses=glasses,
        setup=setup,
        mode=args.mode,
        blend_weight=args.blend_weight,
        overall_intensity=args.overall_intensity,
        error_balance=args.error_balance,
        max_angle=None if args.max_angle_deg is None else math.radians(args.max_angle_deg),
        step_cap=args.step_cap,
        max_disparity=mm("max_disparity_mm"),
        max_disparity_fraction=args.max_disparity_fraction,
        screen_depth=args.screen_depth,
        rescale=True if args.rescale else None,
        max_iterations=args.max_iterations,
        intensity_encoding=args.intensity_encoding
        or ("srgb" if getattr(args, "command", None) == "demo" else None),
    )


def geometry_parameters(args):
    """``GeometryParameters`` from parsed arguments (mm → m); None if none was given."""

    def mm(name):
        v = getattr(args, name, None)
        return None if v is None else v * 1e-3

    return _make("geometry:GeometryParameters", profile=args.profile,
                 subdivisions=args.subdivisions, alignment=args.alignment,
                 thickness_threshold=mm("thickness_threshold_mm"),
                 zigzag_tooth=mm("tooth_mm"), min_thickness=mm("min_thickness_mm"),
                 min_feature=mm("min_feature_mm"), end_margin=mm("end_margin_mm"))


def fabrication_parameters(args):
    """``FabricationParameters`` from parsed arguments (in millimetres); None if none given."""
    sheet = args.sheet_mm or (None, None)
    return _make("exchange.fabrication:FabricationParameters",
                 sheet_width_mm=sheet[0], sheet_height_mm=sheet[1],
                 kerf_mm=args.kerf_mm, bolt_diameter_mm=args.bolt_diameter_mm)


def simulation_parameters(args, *, photons_default=None):
    """``SimulationParameters`` from parsed arguments (degrees, mm → SI)."""
    from .simulation import SimulationParameters

    photons = args.photons if args.photons is not None else photons_default
    if photons is not None and photons < 1:
        raise InputError(f"--photons must be at least 1, got {photons}")
    return _make(SimulationParameters, photons=photons, seed=args.seed,
                 sun_diameter=None if args.sun_deg is None else math.radians(args.sun_deg),
                 spectrum=args.spectrum,
                 screen_distances=None if args.screens is None else tuple(args.screens),
                 side_faces=args.side_faces, outline=getattr(args, "outline", None))


def _images(args):
    imgs = list(args.images or [])
    if len(imgs) not in (0, 2):
        raise _UsageError(
            f"give two images, INTENSITY and DISPARITY, not {len(imgs)} "
            f"(see {PROG} {args.command} --help)"
        )
    return (imgs[0], imgs[1]) if imgs else (None, None)


# --------------------------------------------------------------------------------------
# output


def _size(n):
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} B"  # pragma: no cover


def _summary(folder: Path, stages, open_first: str, total: float) -> str:
    lines = [f"Wrote {folder}/"]
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            lines.append(f"  {str(p.relative_to(folder)):<28} {_size(p.stat().st_size):>10}")
    lines.append(f"Open first: {folder / open_first}")
    t = ", ".join(f"{k} {v:.2f} s" for k, v in stages.times.items())
    lines.append(f"Time: {t}; total {total:.2f} s")
    return "\n".join(lines)


def _cmd_examples(args, out):
    from .api import list_examples

    ex = list_examples()
    if not args.quiet:
        width = max(len(k) for k in ex) if ex else 0
        for k, v in ex.items():
            print(f"{k:<{width}}  {v}", file=out)


def _make_stages(args, names):
    from .api import Stages

    tty = sys.stderr.isatty()
    echo = None if args.quiet else (lambda s: print(s, file=sys.stderr, flush=True))
    return Stages(names, echo=echo, bar=(tty and not args.quiet and not args.verbose))


def _run(args, argv) -> None:
    from . import api

    out = sys.stdout
    command_line = [PROG, *argv]
    if args.command == "examples":
        _cmd_examples(args, out)
        return
    t0 = time.perf_counter()
    if args.command == "design":
        intensity, disparity = _images(args)
        dp = design_parameters(args)
        stages = _make_stages(args, _with_postprocess(args, [
            "read inputs", "design", "geometry", "fabrication files", "lens.json and preview"]))
        try:
            folder = api.design_lens(
                intensity, disparity, example=args.example, width=args.width,
                out=args.output, params=dp, cue_kind=args.cue_kind,
                geometry=geometry_parameters(args), fabrication=fabrication_parameters(args),
                postprocess=postprocess_parameters(args),
                formats=args.formats, overwrite=args.force, stages=stages,
                command=command_line, example_pixel_size=args.pixel_size_mm is None)
        finally:
            stages.close()
        if not args.quiet:
            print(_summary(Path(folder), stages, "preview.png (then run "
                           f"`{PROG} simulate {folder}` and `{PROG} report {folder}`)",
                           time.perf_counter() - t0), file=out)
    elif args.command == "simulate":
        sp = simulation_parameters(args)
        stages = _make_stages(args, ["simulation"])
        stages.close()  # the tracer shows its own progress bar
        metrics = api.simulate(args.lens_dir, sp,
                               progress=sys.stderr.isatty() and not args.quiet,
                               stages=stages, compare=args.compare)
        if not args.quiet:
            folder = Path(args.lens_dir) / "simulation"
            print(_summary(folder, stages, f"anaglyph.png (then `{PROG} report {args.lens_dir}`)",
                           time.perf_counter() - t0), file=out)
            if args.verbose:
                print(metrics, file=out)
    elif args.command == "report":
        stages = _make_stages(args, ["report"])
        try:
            path = api.report(args.lens_dir, stages=stages)
        finally:
            stages.close()
        if not args.quiet:
            print(f"Wrote {path} ({_size(path.stat().st_size)}); open it in a web browser "
                  f"[{stages.times.get('report', 0.0):.2f} s]", file=out)
    elif args.command == "sweep":
        imgs = list(args.images or [])
        lens_dir = None
        if len(imgs) == 1:
            lens_dir, intensity, disparity = imgs[0], None, None
        else:
            intensity, disparity = _images(args)
        if lens_dir is None and args.example is None and intensity is None:
            raise _UsageError(f"give LENS_DIR, INTENSITY DISPARITY or --example NAME "
                              f"(see {PROG} sweep --help)")
        if lens_dir is None and args.output is None:
            raise _UsageError(f"give -o DIR for the sweep's folder (see {PROG} sweep --help)")
        dp = design_parameters(args)
        stages = _make_stages(args, ["read inputs", "design", "sweep", "write"])
        try:
            folder = api.sweep(lens_dir, intensity=intensity, disparity=disparity,
                               example=args.example, width=args.width, params=dp,
                               cue_kind=args.cue_kind, out=args.output,
                               overall_intensities=args.intensities,
                               error_balances=args.error_balances, overwrite=args.force,
                               stages=stages)
        finally:
            stages.close()
        if not args.quiet:
            print(_summary(Path(folder), stages, "sweep.png", time.perf_counter() - t0),
                  file=out)
    elif args.command == "demo":
        intensity, disparity = _images(args)
        dp = design_parameters(args)
        sp = simulation_parameters(args, photons_default=api.DEMO_PHOTONS)
        stages = _make_stages(args, _with_postprocess(args, [
            "read inputs", "design", "geometry", "fabrication files", "lens.json and preview",
            "simulation", "report"]))
        try:
            folder = api.demo(
                args.output, example=args.example, intensity=intensity, disparity=disparity,
                width=args.width, params=dp, cue_kind=args.cue_kind,
                geometry=geometry_parameters(args), fabrication=fabrication_parameters(args),
                postprocess=postprocess_parameters(args),
                formats=args.formats, simulation=sp, overwrite=args.force, stages=stages,
                command=command_line, example_pixel_size=args.pixel_size_mm is None)
        finally:
            stages.close()
        if not args.quiet:
            print(_summary(Path(folder), stages, "report.html", time.perf_counter() - t0),
                  file=out)


def main(argv=None) -> int:
    """Run ``anaglyph-caustics`` with ``argv`` (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit code: 0 success, 2 bad input, 1 internal error.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    verbose = "-v" in argv or "--verbose" in argv
    try:
        parser = build_parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # --help and --version
            return int(exc.code or 0)
        if args.command is None:
            parser.print_help(sys.stderr)
            return EXIT_INPUT
        _run(args, argv)
        return EXIT_OK
    except _UsageError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except InputError as exc:
        if verbose:
            traceback.print_exc()
        msg = " ".join(str(exc).split())
        print(f"{PROG}: error: {msg}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; nothing was written", file=sys.stderr)
        return 130
    except Exception as exc:  # internal error
        if verbose:
            traceback.print_exc()
        msg = " ".join(f"{type(exc).__name__}: {exc}".split())
        print(f"{PROG}: error: internal error ({msg}); rerun with --verbose for the traceback "
              "and report it", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
