"""The ``anaglyph-caustics`` command line.

Commands: ``design``, ``simulate``, ``report``, ``sweep``, ``demo``, ``examples``,
``serve`` (the browser app, :mod:`anaglyph_caustics.app`). Users
type millimetres, nanometres and degrees; everything is converted to SI (metres,
radians) before it reaches the library. Exit codes: 0 success, 2 bad input (an
:class:`~anaglyph_caustics.errors.InputError`, a command-line error, or a problem of the
system such as a read-only folder), 1 internal error, 130 Ctrl-C, 143 SIGTERM.
Errors are one line on stderr, ``anaglyph-caustics: error: ...``, with a traceback only
under ``--verbose``. See ``docs/cli.md``.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import errno
import functools
import math
import shlex
import signal
import sys
import time
import traceback
import warnings
from pathlib import Path

from ._choices import CUE_KINDS, DEFAULT_FORMATS, FORMATS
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
    """Default of a dataclass field, or None if the class has no such field."""
    mod = __import__(f"anaglyph_caustics.{module}", fromlist=[cls_name])
    for f in dataclasses.fields(getattr(mod, cls_name)):
        if f.name == field_name:
            if f.default is not dataclasses.MISSING:
                return f.default
            if f.default_factory is not dataclasses.MISSING:
                return f.default_factory()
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
    with contextlib.suppress(ValueError):
        return int(text.strip())  # exact, however large ("99999999999999999999999")
    try:
        f = float(text)  # 1e6, 2e9
        v = int(f)
    except (ValueError, OverflowError):
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if v != f:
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


#: Most screens of a parallax sequence (each is one frame of parallax.gif and one
#: screen-sized array of the tracer).
MAX_SCREENS = 1000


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
        if n > MAX_SCREENS:
            raise argparse.ArgumentTypeError(
                f"screen range {text!r}: COUNT must be at most {MAX_SCREENS} (frames of the "
                "parallax sequence)")
        vals = [a] if n == 1 else [a + (b - a) * i / (n - 1) for i in range(n)]
    else:
        vals = _float_list(t)
        if len(vals) > MAX_SCREENS:
            raise argparse.ArgumentTypeError(
                f"give at most {MAX_SCREENS} screen distances, not {len(vals)}")
    if any(v <= 0 for v in vals):
        raise argparse.ArgumentTypeError(f"screen distances {text!r} must be positive millimetres")
    return [v * 1e-3 for v in vals]


def parse_tilts_deg(text):
    """Parse ``--tilts``: ``"-2,0,2"`` or a range ``"START:STOP:COUNT"``, degrees → radians."""
    t = text.strip()
    try:
        if ":" in t:
            a, b, n = t.split(":")
            n = int(n)
            if n < 2:
                raise ValueError
            a, b = float(a), float(b)
            vals = [a + (b - a) * i / (n - 1) for i in range(n)]
        else:
            vals = [float(v) for v in t.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a list of tilts in degrees (-2,0,2) or a range START:STOP:COUNT "
            "(-2:2:5)") from None
    if len(vals) < 2 or not all(math.isfinite(v) and abs(v) <= 30 for v in vals):
        raise argparse.ArgumentTypeError(
            f"{text!r}: give at least two tilts within ±30 degrees, e.g. -2,0,2")
    return tuple(math.radians(v) for v in vals)


def _formats(text):
    t = text.strip().lower()
    if t == "":
        raise argparse.ArgumentTypeError(
            f"give at least one format from {','.join(FORMATS)}, or all / none")
    if t == "all":
        return FORMATS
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
                           else "the example's own width") + "); also the width a stereo "
                        "pair is resized to and a scene is rendered at (default 200)")
    _add_sources(p)


def _add_sources(p):
    g = p.add_argument_group("other inputs: a stereo photo pair or a 3-D model")
    g.add_argument("--stereo", nargs=2, metavar=("LEFT", "RIGHT"),
                   help="two photos taken a small step apart sideways (PNG/TIFF/JPEG, same "
                        "size, rows aligned): the left one is the intensity, its disparity is "
                        "estimated by semi-global matching (default: none)")
    g.add_argument("--rectify", action="store_true",
                   help="with --stereo, rectify a hand-held pair from its feature matches first "
                        "(default off)")
    g.add_argument("--crop-overlap", action="store_true",
                   help="with --stereo, crop the left columns the right photo does not see "
                        "(default off)")
    g.add_argument("--scene", metavar="MODEL",
                   help="a 3-D model (OBJ, PLY, STL, OFF, GLB/glTF) or the built-in scene "
                        "'shapes': its shaded intensity and depth map are rendered (default: "
                        "none)")
    g.add_argument("--camera", type=_float_list, metavar="AZ,EL[,FOV]",
                   help="with --scene, camera azimuth about the up axis (y) and elevation, and "
                        "horizontal field of view, degrees (default 0,30,50; the model is framed "
                        "automatically)")
    g.add_argument("--light-deg", type=_float_list, metavar="AZ,EL",
                   help="with --scene, direction of the light from the camera's view: azimuth to "
                        "the right and elevation, degrees (default -35,45: upper left; write "
                        "--light-deg=-35,45 when the first value is negative)")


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
    g.add_argument("--design-wavelengths", choices=("fixed", "filters"),
                   help="fixed: λ_cyan, λ_red as given (or the F and C lines); filters: the "
                        "wavelengths of the mean refractive index of the sunlight each filter "
                        "passes (default or --filter-*-csv curves), so the designed disparity "
                        "is the one seen through the glasses (default fixed)")
    _add_filters(g)
    g.add_argument("--mode", choices=("anaglyph", "parallax", "blend", "rotation"),
                   help="what the prisms reproduce: disparity through the glasses, parallax "
                        "motion without glasses (§3.1), or a blend of both angles "
                        f"(default {_fmt(_dp('mode'))})")
    g.add_argument("--blend-weight", type=_finite, metavar="W",
                   help="in blend mode, weight of the parallax angle, 0..1 "
                        f"(default {_fmt(_dp('blend_weight'))})")
    g.add_argument("--cue-kind", choices=CUE_KINDS,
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
    g = p.add_argument_group("depth compression, occlusions, flat areas (paper §6.3)")
    g.add_argument("--depth-mapping", choices=("linear", "compress", "log"),
                   help="curve from scene depth to disparity: linear, or compressive "
                        "(tanh sigmoid or logarithmic) to spend less disparity on the nearest and "
                        "farthest parts, whose rainbows blur most ([DRE*12], [CHA*14]; default "
                        f"{_fmt(_dp('depth_mapping'))})")
    g.add_argument("--depth-strength", type=_finite, metavar="K",
                   help="strength k > 0 of the compressive depth mapping "
                        f"(default {_fmt(_dp('depth_strength'))})")
    g.add_argument("--occlusion", choices=("none", "offset", "background"),
                   help="offset: move every pixel by a·d/2 along x, near parts to the left, so "
                        "the background missing at vertical depth edges is missing in the right "
                        "eye only; background: a second prism row per image row (each half "
                        "the row height) adds the hidden background beside near objects, at "
                        "half the brightness overall "
                        f"(default {_fmt(_dp('occlusion'))})")
    g.add_argument("--occlusion-amount", type=_finite, metavar="A",
                   help="a in [0, 1]: of the occlusion offset, or the share of each gap the "
                        f"background layer fills (default {_fmt(_dp('occlusion_amount'))})")
    g.add_argument("--texture", type=_finite, metavar="AMOUNT",
                   help="add high frequencies, up to this relative amount 0..1, to flat "
                        "intensity areas so they carry a depth cue "
                        f"(default {_fmt(_dp('texture'))}: off)")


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


def _with_process(process, names):
    """Stage names, with the constrained design when a process is given."""
    if process is not None:
        names.insert(names.index("geometry"), "constrained design")
        if not process.is_ideal:
            names.insert(names.index("geometry") + 1, "as-fabricated outline")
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


def _add_process(p):
    g = p.add_argument_group(
        "fabrication process (paper §5; each option overrides the preset's value)")
    from .process import PROCESS_NAMES

    g.add_argument("--process", choices=PROCESS_NAMES,
                   help="design for what this tool can make: laser (0.15 mm beam, 4 mm "
                        "acrylic rows, as in the paper), mill (1 mm end mill), print (0.4 mm "
                        "nozzle, 250 × 210 mm bed) or ideal; see docs/fabrication-process.md "
                        "(default: none, the ideal lens with square pixels)")
    g.add_argument("--caustic-width-mm", type=_finite, metavar="MM",
                   help="width of the caustic on the wall with --process, mm; the image is "
                        "resampled to rows as high as the sheet (default: pixel size × width)")
    g.add_argument("--sheet-thickness-mm", type=_finite, metavar="MM",
                   help="thickness of the sheet the rows are cut from = row height, mm "
                        "(laser and mill: one of the stock thicknesses; default 4)")
    g.add_argument("--stock-mm", type=_float_list, metavar="LIST",
                   help="sheet thicknesses you can buy, mm (default 2,3,4,5,6,8,10)")
    g.add_argument("--tool-radius-mm", type=_finite, metavar="MM",
                   help="radius of the beam, end mill or nozzle, mm (default the preset's: laser "
                        "0.15, mill 0.5, print 0.2)")
    g.add_argument("--edge-radius-mm", type=_finite, metavar="MM",
                   help="radius to which the process rounds convex edges (laser melt), mm "
                        "(default laser 0.05, mill 0, print 0.2)")
    g.add_argument("--min-wall-mm", type=_finite, metavar="MM",
                   help="thinnest wall that survives, mm; thinner long fins are removed "
                        "(default laser 0.3, mill 0.5, print 0.8)")
    g.add_argument("--cutting-speed-mm-s", type=_finite, metavar="MM/S",
                   help="speed of the tool along its path, mm/s, for the time estimate "
                        "(default laser 5, mill 10)")
    g.add_argument("--layer-height-mm", type=_finite, metavar="MM",
                   help="layer height of a printer, mm (default print 0.1)")
    g.add_argument("--bed-mm", type=_finite, nargs=3, metavar=("X", "Y", "Z"),
                   help="build volume of a printer, mm (default print 250 210 220)")


def process_parameters(args):
    """``FabricationProcess`` from parsed arguments (mm → m); None without ``--process``."""
    names = ("caustic_width_mm", "sheet_thickness_mm", "stock_mm", "tool_radius_mm",
             "edge_radius_mm", "min_wall_mm", "cutting_speed_mm_s", "layer_height_mm",
             "bed_mm")
    if getattr(args, "process", None) is None:
        given = [n for n in names if getattr(args, n, None) is not None]
        if given:
            flag = "--" + given[0].replace("_", "-")
            raise _UsageError(f"{flag} needs --process laser, mill, print or ideal")
        return None
    from .process import get_process

    mm = functools.partial(_metres, args)

    return get_process(
        args.process,
        sheet_thickness=mm("sheet_thickness_mm"),
        stock_thicknesses=None if args.stock_mm is None else tuple(v * 1e-3 for v in
                                                                  args.stock_mm),
        tool_radius=mm("tool_radius_mm"), edge_radius=mm("edge_radius_mm"),
        min_wall=mm("min_wall_mm"), cutting_speed=mm("cutting_speed_mm_s"),
        layer_height=mm("layer_height_mm"),
        bed_size=None if args.bed_mm is None else tuple(v * 1e-3 for v in args.bed_mm),
        min_feature=mm("min_feature_mm"),
        kerf=mm("kerf_mm"))


def _caustic_width(args):
    v = getattr(args, "caustic_width_mm", None)
    return None if v is None else v * 1e-3


def _add_fabrication(p):
    g = p.add_argument_group("fabrication files (millimetres)")
    sw, sh = _fp("sheet_width_mm"), _fp("sheet_height_mm")
    default_sheet = f"{_fmt(sw)} × {_fmt(sh)} mm" if sw is not None else "library default"
    g.add_argument("--sheet-mm", type=_finite, nargs=2, metavar=("W", "H"),
                   help=f"laser-cutter sheet width and height, mm (default {default_sheet})")
    g.add_argument("--kerf-mm", type=_finite, metavar="MM",
                   help="cut width to compensate (half of it offsets each outline), mm; 0 "
                        "writes the outlines as designed (default: the process's kerf, "
                        "0.3 mm for laser, 1 mm for mill, 0 for print and ideal)")
    g.add_argument("--bolt-diameter-mm", type=_finite, metavar="MM",
                   help="diameter of the holes for the bolts that hold the stacked rows, mm; 0 "
                        f"for no holes (default {_fmt(_fp('bolt_diameter_mm'), 1, 'mm')})")
    g.add_argument("--formats", type=_formats, metavar="LIST",
                   help=f"fabrication files to write, comma-separated from {','.join(FORMATS)}, "
                        f"or all / none (default {','.join(DEFAULT_FORMATS)})")


def _add_filters(g):
    g.add_argument("--filters", choices=("wratten", "narrowband"),
                   help="the glasses' filters: wratten, Wratten #25 / #44A-shaped curves; "
                        "narrowband, 10 nm interference band-pass filters on the C and F "
                        "lines (656.3 / 486.1 nm), which keep the prisms' dispersion from "
                        "spreading each pixel over the filter's band (default wratten; a "
                        "--filter-*-csv replaces that colour's curve)")
    for colour, default in (("red", "Wratten #25"), ("cyan", "Wratten #44A")):
        g.add_argument(f"--filter-{colour}-csv", metavar="CSV",
                       help=f"the {colour} filter's measured transmittance, a CSV of "
                            f"'wavelength_nm, transmittance' rows (fractions or percent; "
                            f"default a {default}-shaped curve)")


def _filter_curves(args):
    """Read ``(filter_red, filter_cyan)`` from ``--filter-*-csv`` (None = the default curve)."""
    paths = (getattr(args, "filter_red_csv", None), getattr(args, "filter_cyan_csv", None))
    named = getattr(args, "filters", None)
    if paths == (None, None) and named in (None, "wratten"):
        return None, None
    from .simulation.spectra import FILTER_SETS, FilterCurve

    base = (None, None) if named in (None, "wratten") else FILTER_SETS[named]
    return tuple(b if p is None else FilterCurve.from_csv(p) for p, b in zip(paths, base,
                                                                            strict=True))


def _add_simulation(p, *, demo=False):
    g = p.add_argument_group("simulation (photon tracing)")
    if not demo:  # the demo takes the filters from its design options
        _add_filters(g)
    ph = _sp("photons")
    g.add_argument("--photons", type=_count, metavar="N",
                   help="number of photons traced (default "
                        + (f"{_demo_const('DEMO_PHOTONS')} for the demo" if demo else _fmt(ph))
                        + ")")
    g.add_argument("--photons-ok", action="store_true",
                   help="trace more than the bound on --photons (hours or more) anyway "
                        "(default off: such counts are refused with an estimate of the time)")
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
    g.add_argument("--fill-weight", type=_finite, metavar="W",
                   help="photon density over the zigzag fill relative to that over the "
                        "facets, in (0, 1]; those photons carry 1/W times the energy, so the "
                        "pictures keep their expectation with fewer photons wasted (default "
                        + (f"{_demo_const('DEMO_FILL_WEIGHT')} for the demo" if demo
                           else f"{_fmt(_sp('fill_weight'))}: uniform") + ")")
    g.add_argument("--supersample", type=int, metavar="N",
                   help="screen bins per pixel along x and y; the screen-space disparity "
                        "(metrics.json 'screen') wants at least 4, fewer alias the prisms' "
                        f"spots (default {_fmt(_sp('supersample'))})")
    g.add_argument("--material-floor", action="store_true", default=None,
                   help="also measure the floors of the screen disparity that the material "
                        "and the prisms set: the stereo matcher on ideal views spread by each "
                        "filter's dispersion, and on ideal views blurred by the sun's image "
                        "through each prism (metrics.json 'screen'; default off)")
    g.add_argument("--no-ghost-light", dest="ghost_light", action="store_false", default=None,
                   help="leave out of the pictures and metrics the light that reaches the "
                        "screen by any other path than top, one facet, screen (reflections "
                        "inside the lens, light through the fill): the direct light's "
                        "caustic, to see what the ghost light does (default: all light)")


def _rp(name):
    return _field_default("refine", "RefineParameters", name)


def _add_refine(p):
    g = p.add_argument_group("traced refinement (beyond the paper; off by default)")
    g.add_argument("--refine", type=_count, metavar="N",
                   help="refine the design against its own photon-traced caustic for up to N "
                        "rounds (each: trace, measure every prism behind the real filters, "
                        "correct the widths, angles and landing points the design aims "
                        "for, relax again); "
                        "stops early when a round improves less than its photon noise "
                        "(default off)")
    g.add_argument("--refine-photons", type=_count, metavar="N",
                   help=f"photons traced per refinement round (default {_fmt(_rp('photons'))})")
    g.add_argument("--refine-seed", type=_count, metavar="S",
                   help="seed of the first refinement round; round k uses S + k "
                        f"(default {_fmt(_rp('seed'))})")


def refine_parameters(args, *, rounds_name="refine"):
    """``RefineParameters`` from parsed arguments; None if no refinement was asked for."""
    rounds = getattr(args, rounds_name, None)
    if rounds is None:
        return None
    if rounds < 1:
        raise InputError(f"--{rounds_name} must be at least 1 round, got {rounds}")
    return _make("refine:RefineParameters", rounds=rounds,
                 photons=getattr(args, "refine_photons", None),
                 seed=getattr(args, "refine_seed", None))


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
        epilog="Exit codes: 0 success, 2 bad input, 1 internal error, 130 interrupted, "
               "143 terminated. "
               f"Start with `{PROG} demo`.",
    )
    from . import __version__

    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser("design", help="design a lens: lens.json, preview and fabrication files",
                       description="Design a lens from INTENSITY DISPARITY (or --example NAME) "
                                   "and write its folder: lens.json (+ its arrays in lens.npz), "
                                   "preview.png, history.json, "
                                   "rows.svg/dxf, lens.stl/3mf (lens.ply/obj with --formats "
                                   "all), run.json.")
    _add_inputs(p)
    _add_output(p, required=True)
    _add_design(p)
    _add_geometry(p)
    _add_postprocess(p)
    _add_process(p)
    _add_refine(p)
    _add_fabrication(p)
    _common(p)

    p = sub.add_parser("simulate", help="photon-trace a lens folder into LENS_DIR/simulation",
                       description="Trace sunlight through the lens of LENS_DIR and write "
                                   "simulation/: caustic, views through each filter, anaglyph, "
                                   "parallax animation, error maps, metrics.json.")
    p.add_argument("lens_dir", metavar="LENS_DIR", help="a folder written by design")
    _add_simulation(p)
    p.add_argument("--tilts", type=parse_tilts_deg, metavar="DEG",
                   help="also trace the lens tilted about the prisms' axis (the sun off the "
                        "normal), degrees: a list -2,0,2 or a range START:STOP:COUNT, into "
                        "LENS_DIR/tilt/ (rotation parallax, §3.1; default: none; write "
                        "--tilts=-2:2:5 when the first value is negative)")
    g = p.add_argument_group("cluster (needs the [cluster] extra, dask.distributed)")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="trace on the Dask cluster whose scheduler is at ADDRESS, e.g. "
                        "tcp://10.0.0.5:8786; the result is the same as without one "
                        "(default: trace here)")
    g.add_argument("--unit-photons", type=_count, metavar="N",
                   help="photons per unit of work on the cluster (default 5e+06)")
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

    p = sub.add_parser("export", help="write more fabrication files of a lens folder",
                       description="Write fabrication files of the lens in LENS_DIR, each in "
                                   "the format its name ends in (.stl, .3mf, .ply, .obj: the "
                                   "solid; .svg, .dxf: the rows on sheets), with the bytes "
                                   "design writes for the lens: for example the lens.ply and "
                                   "lens.obj that design leaves out unless --formats all. A file "
                                   "that exists is kept unless --force.")
    p.add_argument("lens_dir", metavar="LENS_DIR", help="a folder written by design")
    p.add_argument("files", metavar="FILE", nargs="+",
                   help="the files to write, e.g. LENS_DIR/lens.obj")
    p.add_argument("--force", action="store_true",
                   help="replace files that exist (each only once its new one is complete)")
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
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="relax the cells on the Dask cluster whose scheduler is at ADDRESS "
                        "(needs the [cluster] extra); the result is the same as without one "
                        "(default: here)")
    _add_output(p)
    _add_design(p)
    _common(p)

    p = sub.add_parser("demo", help="design, fabrication files, simulation and report at once",
                       description="The whole pipeline on a built-in example (motorcycle by "
                                   "default) or your own INTENSITY DISPARITY pair: design, the "
                                   "fabrication files, simulation, report. Open report.html.")
    _add_inputs(p, demo=True)
    _add_output(p, default="anaglyph-demo")
    _add_design(p, demo=True)
    _add_geometry(p)
    _add_postprocess(p)
    _add_process(p)
    _add_refine(p)
    _add_fabrication(p)
    _add_simulation(p, demo=True)
    _common(p)

    p = sub.add_parser("refine", help="refine a lens folder against its traced caustic",
                       description="Design LENS_DIR again from its own inputs and recorded "
                                   "parameters, refined over up to N rounds of photon "
                                   "tracing (see design --refine), and replace the folder; "
                                   "the rounds go into LENS_DIR/refinement/. Run simulate "
                                   "and report again afterwards.")
    p.add_argument("lens_dir", metavar="LENS_DIR", help="a folder written by design")
    p.add_argument("--rounds", type=_count, metavar="N", default=_rp("rounds"),
                   help=f"most refinement rounds (default {_fmt(_rp('rounds'))})")
    p.add_argument("--photons", dest="refine_photons", type=_count, metavar="N",
                   help=f"photons traced per round (default {_fmt(_rp('photons'))})")
    p.add_argument("--seed", dest="refine_seed", type=_count, metavar="S",
                   help="seed of the first round; round k uses S + k "
                        f"(default {_fmt(_rp('seed'))})")
    _add_filters(p.add_argument_group("filters of the glasses"))
    _common(p)

    p = sub.add_parser("examples", help="list the built-in examples",
                       description="List the built-in examples with a description.")
    _common(p)

    p = sub.add_parser("serve", help="the browser app: design a lens by eye",
                       description="Start the local web app (one page: inputs, parameters, "
                                   "live design preview, traced preview, the lens in 3-D, "
                                   "files to download) and print its address. Needs the "
                                   "[app] extra. Stop it with Ctrl+C.")
    p.add_argument("--host", default="127.0.0.1",
                   help="interface to listen on (default 127.0.0.1: only this computer; "
                        "0.0.0.0 opens it to the network)")
    p.add_argument("--port", type=_count, default=8765,
                   help="TCP port (default 8765; 0 picks a free one)")
    p.add_argument("--open", action="store_true",
                   help="open the page in the default web browser")
    _common(p)
    return parser


# --------------------------------------------------------------------------------------
# from arguments to parameter objects (SI)


def _given(args, name):
    return getattr(args, name, None) is not None


def _metres(args, name):
    """Return the option ``name`` (a ``--...-mm`` value) in metres; None if not given."""
    v = getattr(args, name, None)
    return None if v is None else v * 1e-3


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

    mm = functools.partial(_metres, args)

    setup = _make(Setup, screen_distance=mm("screen_distance_mm"),
                  pixel_size=mm("pixel_size_mm"), row_height=mm("row_height_mm"))
    g_kw = {}
    if _given(args, "lambda_cyan_nm"):
        g_kw["wavelength_cyan"] = args.lambda_cyan_nm * 1e-9
    if _given(args, "lambda_red_nm"):
        g_kw["wavelength_red"] = args.lambda_red_nm * 1e-9
    glasses = Glasses(**g_kw)
    if getattr(args, "design_wavelengths", None) == "filters":
        if g_kw:
            raise InputError("--design-wavelengths filters sets λ_cyan and λ_red itself; "
                             "leave out --lambda-cyan-nm and --lambda-red-nm")
        from .materials import get_material
        from .simulation.spectra import glasses_from_filters

        fr, fc = _filter_curves(args)
        glasses = glasses_from_filters(get_material(args.material or _dp("material")),
                                       fr, fc, spectrum=getattr(args, "spectrum", None)
                                       or _sp("spectrum"))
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
        depth_mapping=getattr(args, "depth_mapping", None),
        depth_strength=getattr(args, "depth_strength", None),
        occlusion=getattr(args, "occlusion", None),
        occlusion_amount=getattr(args, "occlusion_amount", None),
        texture=getattr(args, "texture", None),
    )


def geometry_parameters(args):
    """``GeometryParameters`` from parsed arguments (mm → m); None if none was given."""
    mm = functools.partial(_metres, args)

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


def simulation_parameters(args, *, photons_default=None, fill_weight_default=None):
    """``SimulationParameters`` from parsed arguments (degrees, mm → SI)."""
    from .simulation import SimulationParameters

    photons = args.photons if args.photons is not None else photons_default
    if photons is not None and photons < 1:
        raise InputError(f"--photons must be at least 1, got {photons}")
    fr, fc = _filter_curves(args)
    return _make(SimulationParameters, photons=photons, seed=args.seed,
                 filter_red=fr, filter_cyan=fc,
                 sun_diameter=None if args.sun_deg is None else math.radians(args.sun_deg),
                 spectrum=args.spectrum,
                 screen_distances=None if args.screens is None else tuple(args.screens),
                 side_faces=args.side_faces,
                 fill_weight=(fill_weight_default if getattr(args, "fill_weight", None) is None
                              else args.fill_weight),
                 supersample=getattr(args, "supersample", None),
                 outline=getattr(args, "outline", None),
                 material_floor=getattr(args, "material_floor", None),
                 ghost_light=getattr(args, "ghost_light", None))


def source_arguments(args) -> dict:
    """Build the stereo/scene keyword arguments of ``api.design_lens`` from parsed arguments."""
    kw = {}
    stereo = getattr(args, "stereo", None)
    scene = getattr(args, "scene", None)
    if stereo is not None:
        kw["stereo"] = tuple(stereo)
        if args.rectify or args.crop_overlap:
            from .stereo import StereoParameters

            kw["stereo_params"] = StereoParameters(rectify=args.rectify, crop=args.crop_overlap)
    elif args.rectify or args.crop_overlap:
        raise InputError("--rectify and --crop-overlap need --stereo LEFT RIGHT")
    if scene is not None:
        kw["scene"] = scene
        if args.camera is not None:
            from .scene import Camera

            if len(args.camera) not in (2, 3):
                raise InputError(f"--camera takes AZ,EL or AZ,EL,FOV in degrees, got {args.camera}")
            az, el, *fov = args.camera
            kw["camera"] = _make(Camera, azimuth=math.radians(az), elevation=math.radians(el),
                                 fov=math.radians(fov[0]) if fov else None)
        if args.light_deg is not None:
            from .scene import SceneParameters

            if len(args.light_deg) != 2:
                raise InputError(f"--light-deg takes AZ,EL in degrees, got {args.light_deg}")
            kw["scene_params"] = SceneParameters(light_azimuth=math.radians(args.light_deg[0]),
                                                 light_elevation=math.radians(args.light_deg[1]))
    elif args.camera is not None or args.light_deg is not None:
        raise InputError("--camera and --light-deg need --scene MODEL")
    return kw


def _with_refine(args, names):
    if getattr(args, "refine", None) is None:
        return names
    i = names.index("geometry") + 1
    return names[:i] + ["refinement"] + names[i:]


def _refine_simulation(args):
    """Build the simulation settings of the refinement's traces: the filters given, if any."""
    fr, fc = _filter_curves(args)
    if fr is None and fc is None:
        return None
    return _make("simulation:SimulationParameters", filter_red=fr, filter_cyan=fc)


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
    from .stages import Stages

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
    if args.command == "serve":
        from .app import serve

        serve(args.host, args.port, open_browser=args.open, quiet=args.quiet,
              log_level="info" if args.verbose else "warning")
        return
    check_options(args)
    t0 = time.perf_counter()
    if args.command == "design":
        intensity, disparity = _images(args)
        dp = design_parameters(args)
        proc = process_parameters(args)
        names = _with_postprocess(args, ["read inputs", "design", "geometry",
                                         "fabrication files", "preview", "lens.json"])
        stages = _make_stages(args, _with_refine(args, _with_process(proc, names)))
        try:
            folder = api.design_lens(
                intensity, disparity, example=args.example, width=args.width,
                out=args.output, params=dp, cue_kind=args.cue_kind,
                geometry=geometry_parameters(args), fabrication=fabrication_parameters(args),
                postprocess=postprocess_parameters(args), process=proc,
                caustic_width=_caustic_width(args), refine=refine_parameters(args),
                refine_simulation=_refine_simulation(args),
                formats=args.formats, overwrite=args.force, stages=stages,
                command=command_line, example_pixel_size=args.pixel_size_mm is None,
                **source_arguments(args))
        finally:
            stages.close()
        if not args.quiet:
            print(_summary(Path(folder), stages, "preview.png (then run "
                           f"`{shlex.join([PROG, 'simulate', str(folder)])}` and "
                           f"`{shlex.join([PROG, 'report', str(folder)])}`)",
                           time.perf_counter() - t0), file=out)
    elif args.command == "simulate":
        sp = simulation_parameters(args)
        stages = _make_stages(args, ["simulation"])
        stages.close()  # the tracer shows its own progress bar
        bar = sys.stderr.isatty() and not args.quiet
        from .lens import Lens

        metrics = Lens.load(args.lens_dir).simulate(
            sp, progress=bar, stages=stages, tilts=args.tilts, scheduler=args.scheduler,
            unit_photons=args.unit_photons, compare=args.compare,
            eta=None if (bar or args.quiet) else _print_eta)
        if not args.quiet:
            folder = Path(args.lens_dir) / "simulation"
            print(_summary(folder, stages, "anaglyph.png (then "
                           f"`{shlex.join([PROG, 'report', str(args.lens_dir)])}`)",
                           time.perf_counter() - t0), file=out)
            if args.verbose:
                print(metrics, file=out)
    elif args.command == "refine":
        rp = refine_parameters(args, rounds_name="rounds")
        stages = _make_stages(args, ["read inputs", "design", "geometry", "refinement",
                                     "fabrication files", "preview", "lens.json"])
        try:
            folder = api.refine(args.lens_dir, params=rp, simulation=_refine_simulation(args),
                                stages=stages, command=command_line)
        finally:
            stages.close()
        if not args.quiet:
            print(_summary(Path(folder), stages, "refinement/error_vs_round.png (then run "
                           f"`{PROG} simulate {folder}` and `{PROG} report {folder}`)",
                           time.perf_counter() - t0), file=out)
    elif args.command == "report":
        stages = _make_stages(args, ["report"])
        try:
            from .lens import Lens

            path = Lens.load(args.lens_dir).report(stages=stages)
        finally:
            stages.close()
        if not args.quiet:
            print(f"Wrote {path} ({_size(path.stat().st_size)}); open it in a web browser "
                  f"[{stages.times.get('report', 0.0):.2f} s]", file=out)
    elif args.command == "export":
        files = [Path(f) for f in args.files]
        there = [str(f) for f in files if f.exists()]
        if there and not args.force:
            verb = "exists" if len(there) == 1 else "exist"
            raise _UsageError(f"{', '.join(there)} already {verb}; give --force to replace "
                              "what is there, or other names")
        stages = _make_stages(args, ["export"])
        try:
            from .lens import Lens

            lens = Lens.load(args.lens_dir)
            with stages.stage("export"):
                written = lens.export_files(files)
        finally:
            stages.close()
        if not args.quiet:
            sizes = ", ".join(f"{w} ({_size(w.stat().st_size)})" for w in written)
            print(f"Wrote {sizes} [{stages.times.get('export', 0.0):.2f} s]", file=out)
    elif args.command == "sweep":
        imgs = list(args.images or [])
        lens_dir = None
        if len(imgs) == 1:
            lens_dir, intensity, disparity = imgs[0], None, None
        else:
            intensity, disparity = _images(args)
        if (lens_dir is None and args.example is None and intensity is None
                and args.stereo is None and args.scene is None):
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
                               stages=stages, scheduler=args.scheduler,
                               **source_arguments(args))
        finally:
            stages.close()
        if not args.quiet:
            print(_summary(Path(folder), stages, "sweep.png", time.perf_counter() - t0),
                  file=out)
    elif args.command == "demo":
        intensity, disparity = _images(args)
        dp = design_parameters(args)
        proc = process_parameters(args)
        sp = simulation_parameters(args, photons_default=api.DEMO_PHOTONS,
                                   fill_weight_default=api.DEMO_FILL_WEIGHT)
        names = _with_postprocess(args, ["read inputs", "design", "geometry",
                                         "fabrication files", "preview", "simulation",
                                         "lens.json", "report"])
        stages = _make_stages(args, _with_refine(args, _with_process(proc, names)))
        try:
            folder = api.demo(
                args.output, example=args.example, intensity=intensity, disparity=disparity,
                width=args.width, params=dp, cue_kind=args.cue_kind,
                geometry=geometry_parameters(args), fabrication=fabrication_parameters(args),
                postprocess=postprocess_parameters(args), process=proc,
                caustic_width=_caustic_width(args), refine=refine_parameters(args),
                formats=args.formats, simulation=sp, overwrite=args.force, stages=stages,
                command=command_line, example_pixel_size=args.pixel_size_mm is None,
                **source_arguments(args))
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
    received = []  # the signals that arrived (SIGINT, SIGTERM)
    previous = _catch_signals(received)
    try:
        parser = build_parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # --help and --version
            return int(exc.code or 0)
        if args.command is None:
            parser.print_help(sys.stderr)
            return EXIT_INPUT
        with warnings.catch_warnings():
            # a library warning (overflow, a huge image, an empty slice) is detail for -v;
            # without it, stderr holds the stage lines and at most one error line
            if not verbose:
                warnings.simplefilter("ignore")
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
        return _interrupted(received)
    except MemoryError as exc:
        if verbose:
            traceback.print_exc()
        print(f"{PROG}: error: this machine ran out of memory ({exc or 'MemoryError'}); use a "
              "smaller image, fewer screens or fewer photons per batch", file=sys.stderr)
        return EXIT_INPUT
    except OSError as exc:
        if received:  # a signal that landed in a system call
            return _interrupted(received)
        if exc.errno not in _SYSTEM_ERRNOS:
            return _internal(exc, verbose)
        if verbose:
            traceback.print_exc()
        where = f" {exc.filename}" if exc.filename else ""
        print(f"{PROG}: error: cannot access{where} ({exc.strerror}); check the path, its "
              "permissions and the free space", file=sys.stderr)
        return EXIT_INPUT
    except Exception as exc:  # internal error
        if received or _caused_by_interrupt(exc):
            # Ctrl-C inside compiled code can surface as another exception (numba's
            # SystemError "returned a result with an exception set")
            return _interrupted(received)
        return _internal(exc, verbose)
    finally:
        _restore_signals(previous)


def _internal(exc, verbose) -> int:
    """Report an internal error (a bug): one line, the traceback under --verbose."""
    if verbose:
        traceback.print_exc()
    msg = " ".join(f"{type(exc).__name__}: {exc}".split())
    print(f"{PROG}: error: internal error ({msg}); rerun with --verbose for the traceback "
          "and report it", file=sys.stderr)
    return EXIT_INTERNAL


# --------------------------------------------------------------------------------------
# signals: SIGTERM (timeout, CI cancel, docker stop) is handled like Ctrl-C, so that every
# temporary folder is removed on the way out


#: errno values of OSError that are the user's or the system's, not a bug (exit 2).
_SYSTEM_ERRNOS = frozenset(
    getattr(errno, name) for name in (
        "EACCES", "EPERM", "EROFS", "ENOSPC", "EDQUOT", "ENOTDIR", "EISDIR", "ENAMETOOLONG",
        "ELOOP", "EMFILE", "ENFILE", "EXDEV", "ENOENT", "EEXIST", "ENOTEMPTY", "EBUSY", "EIO",
    ) if hasattr(errno, name)
)


class _Terminated(KeyboardInterrupt):
    """Raised by the SIGTERM handler: unwinds like Ctrl-C, so clean-up code runs."""


def _catch_signals(received):
    """Install handlers for SIGINT and SIGTERM that record the signal and unwind."""

    def on_signal(signum, frame):
        received.append(signum)
        if signum == signal.SIGTERM:
            raise _Terminated()
        raise KeyboardInterrupt()

    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            previous[sig] = signal.signal(sig, on_signal)
        except (ValueError, OSError):  # not the main thread: leave the handlers alone
            pass
    return previous


def _restore_signals(previous):
    for sig, handler in previous.items():
        with contextlib.suppress(ValueError, OSError, TypeError):
            signal.signal(sig, handler)


def _caused_by_interrupt(exc) -> bool:
    """Whether a KeyboardInterrupt is in ``exc``'s chain of causes."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def _clear_unhandled_interrupt_flag() -> None:
    """Undo CPython's note that a KeyboardInterrupt went unhandled.

    When a KeyboardInterrupt passes through code that CPython runs with ``PyRun_*``
    (module code that imports run that way), CPython notes it and, at exit, kills the
    process with SIGINT instead of returning the exit code, although this function's
    caller handled it. Running one statement through ``PyRun_SimpleString`` resets that
    note (``run_eval_code_obj`` clears it before it runs).
    """
    with contextlib.suppress(Exception):
        import ctypes

        ctypes.pythonapi.PyRun_SimpleString(b"pass")


def _interrupted(received) -> int:
    """Exit code and line of an interrupted run: 130 for Ctrl-C, 143 for SIGTERM."""
    _clear_unhandled_interrupt_flag()
    term = signal.SIGTERM in received
    print(f"{PROG}: {'terminated' if term else 'interrupted'}; nothing was written "
          "(temporary files removed)", file=sys.stderr)
    return 128 + signal.SIGTERM if term else 130


# --------------------------------------------------------------------------------------
# checks of the values users type, before any work: named by their flag and in the unit
# the user typed them in (the library checks them again in SI)

_INF = math.inf
#: dest → (flag text, lowest, highest, lowest allowed?, highest allowed?, unit, what it is).
_RANGES = {
    "width": ("--width", 2, 20000, True, True, "px", "the example's width"),
    "screen_distance_mm": ("--screen-distance-mm", 0, 1e5, False, True, "mm",
                           "the screen distance z_h"),
    "pixel_size_mm": ("--pixel-size-mm", 0.01, 1000, True, True, "mm", "the pixel size"),
    "row_height_mm": ("--row-height-mm", 0.01, 1000, True, True, "mm", "the row height"),
    "max_angle_deg": ("--max-angle-deg", 0, 90, False, False, "°", "the largest facet angle"),
    "max_disparity_mm": ("--max-disparity-mm", 0, _INF, False, False, "mm",
                         "the largest disparity"),
    "max_disparity_fraction": ("--max-disparity-fraction", 0, _INF, False, False, "",
                               "a fraction of d_tm"),
    "screen_depth": ("--screen-depth", 0, 1, True, True, "", "0 nearest, 1 farthest"),
    "overall_intensity": ("--intensity", 0, _INF, False, False, "", "S, e.g. 1"),
    "error_balance": ("--error-balance", 0, 1, False, False, "", "ω^l, e.g. 0.9"),
    "step_cap": ("--step-cap", 0, _INF, False, False, "px", "pixels per step, e.g. 0.48"),
    "max_iterations": ("--max-iterations", 1, _INF, True, False, "", "a whole number"),
    "lambda_cyan_nm": ("--lambda-cyan-nm", 200, 2500, True, True, "nm", "a wavelength"),
    "lambda_red_nm": ("--lambda-red-nm", 200, 2500, True, True, "nm", "a wavelength"),
    "blend_weight": ("--blend-weight", 0, 1, True, True, "", "the parallax weight"),
    "subdivisions": ("--subdivisions", 1, 1000, True, True, "", "pieces per prism"),
    "thickness_threshold_mm": ("--thickness-threshold-mm", 0, _INF, False, False, "mm",
                               "a thickness"),
    "tooth_mm": ("--tooth-mm", 0, _INF, False, False, "mm", "the zigzag tooth width"),
    "min_thickness_mm": ("--min-thickness-mm", 0, _INF, False, False, "mm", "a thickness"),
    "min_feature_mm": ("--min-feature-mm", 0, _INF, True, False, "mm", "the cutter's feature"),
    "end_margin_mm": ("--end-margin-mm", 0, _INF, False, False, "mm", "the end margin"),
    "swap_angle_deg": ("--swap-angle-deg", 0, 90, False, False, "°", "the paper uses 5°"),
    "max_disparity_error": ("--max-disparity-error", 0, _INF, False, False, "",
                            "a fraction of max|D|, the paper uses 0.2"),
    "min_prism_width_mm": ("--min-prism-width-mm", 0, _INF, True, False, "mm", "e.g. 0.3"),
    "dark_threshold": ("--dark-threshold", 0, 1, False, True, "", "an intensity in (0, 1]"),
    "kerf_mm": ("--kerf-mm", 0, 2, True, True, "mm", "the laser's cut width, 0.1-0.5 mm usual"),
    "bolt_diameter_mm": ("--bolt-diameter-mm", 0, _INF, True, False, "mm", "0 for no holes"),
    "photons": ("--photons", 1, _INF, True, False, "", "a whole number"),
    "seed": ("--seed", 0, 2**63 - 1, True, True, "", "a whole number"),
    "sun_deg": ("--sun-deg", 0, 10, True, True, "°", "the sun's diameter, 0.533° mean"),
}


def _range_text(lo, hi, lo_ok, hi_ok, unit):
    u = f" {unit}" if unit and unit != "°" else unit

    def num(v):
        return f"{v:g}" if isinstance(v, float) else str(v)

    if hi == _INF:
        return f"{'at least' if lo_ok else 'greater than'} {num(lo)}{u}"
    if lo_ok and hi_ok:
        return f"from {num(lo)} to {num(hi)}{u}"
    if hi_ok:
        return f"greater than {num(lo)} and at most {num(hi)}{u}"
    if lo_ok:
        return f"at least {num(lo)} and below {num(hi)}{u}"
    return f"between {num(lo)} and {num(hi)}{u}, both excluded"


def check_options(args) -> None:
    """Refuse option values out of range, naming the flag and the unit the user typed.

    Raises
    ------
    InputError
        For the first value out of its range, an empty ``-o``, or a photon count past
        :data:`~anaglyph_caustics.limits.MAX_PHOTONS` without ``--photons-ok``.
    """
    if getattr(args, "output", None) is not None and not str(args.output).strip():
        raise InputError("-o is empty; give the folder to write, e.g. -o my-lens")
    for dest, (flag, lo, hi, lo_ok, hi_ok, unit, what) in _RANGES.items():
        v = getattr(args, dest, None)
        if v is None:
            continue
        low = v < lo if lo_ok else v <= lo
        high = v > hi if hi_ok else v >= hi
        if low or high:
            shown = f"{v:g}" if isinstance(v, float) else str(v)
            raise InputError(f"{flag} must be {_range_text(lo, hi, lo_ok, hi_ok, unit)} "
                             f"({what}), got {shown}")
    for flag, values in (("--sheet-mm", getattr(args, "sheet_mm", None)),):
        if values is not None and any(v <= 0 for v in values):
            raise InputError(f"{flag} W H must be positive millimetres, got "
                             f"{' '.join(f'{v:g}' for v in values)}")
    photons = getattr(args, "photons", None)
    if photons is not None and not getattr(args, "photons_ok", False):
        from .limits import MAX_PHOTONS, NOMINAL_PHOTON_RATE, format_duration

        if photons > MAX_PHOTONS:
            raise InputError(
                f"--photons {photons:.3g} would take about "
                f"{format_duration(photons / NOMINAL_PHOTON_RATE)} at "
                f"{NOMINAL_PHOTON_RATE:.0e} photons/s; give at most {MAX_PHOTONS:.0e}, or add "
                "--photons-ok to trace them anyway"
            )


def _print_eta(seconds) -> None:
    """Print the tracer's estimate of the time left, when it is long enough to matter."""
    if seconds >= 30:
        from .limits import format_duration

        print(f"tracing: about {format_duration(seconds)} left (estimated from the first "
              "batch)", file=sys.stderr, flush=True)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
