"""Resource bounds: work whose memory would not fit is refused before it starts.

The large arrays of a run grow with a few inputs, and each is estimated from them before
it is allocated:

==========================  ==================================================  ==========
array                       grows with                                          bytes
==========================  ==================================================  ==========
relaxation history          ``max_iterations``                                  24 (N + 1)
row outlines (vertices)     image rows × lens width / zigzag tooth; the lens    21 per
                            width grows with the pixel size and with the        vertex
                            screen distance (prisms sit up to z_h tan δ_max
                            beside their pixel)
tracer screens              screens × screen bins × channels; the bins grow     8 per bin
                            with the image and, on screens away from z_h, with  and channel
                            the spread |s − z_h| tan δ_max / pixel size
tracer batch buffers        ``batch_size``                                      105 each
==========================  ==================================================  ==========

A run whose estimate exceeds :func:`memory_budget` (half the machine's physical memory)
is refused with :class:`~anaglyph_caustics.errors.InputError`, naming the size it would
need and what to change.
"""

from __future__ import annotations

import math
import os

from .errors import InputError

__all__ = [
    "memory_budget",
    "format_bytes",
    "check_memory",
    "design_memory",
    "lens_width_bound",
    "MAX_PHOTONS",
    "NOMINAL_PHOTON_RATE",
    "format_duration",
]

#: Photon counts above this are refused by the command line unless ``--photons-ok`` is
#: given: about 17 minutes at :data:`NOMINAL_PHOTON_RATE`, hours on a laptop.
MAX_PHOTONS = 10_000_000_000
#: Photons per second used for time estimates before a run has measured its own rate
#: (the tracer's order of magnitude on two cores, ``docs/benchmarks.md``).
NOMINAL_PHOTON_RATE = 10_000_000.0

#: Bytes per vertex of the row-outline buffers (x, z float64, kind int8, pixel int32).
_VERTEX_BYTES = 21


def memory_budget() -> int:
    """Bytes a run may plan to allocate: half the physical memory (8 GiB if unknown)."""
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        total = 16 << 30
    return int(total) // 2


def format_bytes(n: float) -> str:
    """``n`` bytes as a short human-readable size (``"105.3 GiB"``)."""
    n = float(n)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.3g} EiB"  # pragma: no cover


def format_duration(seconds: float) -> str:
    """Format a duration: ``"40 s"``, ``"12 min"``, ``"3.5 h"``, ``"20 days"``, ``"3 years"``."""
    s = float(seconds)
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.0f} min"
    if s < 2 * 86400:
        return f"{s / 3600:.1f} h"
    if s < 2 * 365.25 * 86400:
        return f"{s / 86400:.0f} days"
    return f"{s / (365.25 * 86400):.3g} years"


def check_memory(what: str, nbytes: float, fix: str) -> None:
    """Refuse a run whose array ``what`` would need more than :func:`memory_budget`.

    Parameters
    ----------
    what : str
        The array, e.g. ``"the tracer's screens"``.
    nbytes : float
        Its estimated size, bytes (may be huge or infinite).
    fix : str
        What the user can change.

    Raises
    ------
    InputError
    """
    budget = memory_budget()
    if not math.isfinite(nbytes) or nbytes > budget:
        size = "an unbounded amount" if not math.isfinite(nbytes) else format_bytes(nbytes)
        raise InputError(
            f"{what} would need {size} of memory, more than the {format_bytes(budget)} "
            f"(half of this machine's memory) a run may use; {fix}"
        )


def lens_width_bound(width_px: int, params, end_margin: float = 0.0) -> float:
    """Upper estimate of the lens's width, metres, before the design is made.

    The prisms of a row lie within their pixels' span, widened on both sides by the
    largest sideways offset ``z_h tan δ_max`` of a prism from its pixel, δ_max the
    deviation of a facet at the largest angle (Snell's law at the exit facet, paper Eq. 1).
    """
    setup = params.setup
    n_c = params.indices[0]
    a = params.max_angle
    s = min(1.0, n_c * math.sin(a))
    deviation = math.asin(s) - a
    return (width_px * setup.pixel_size + 2.0 * setup.screen_distance * math.tan(deviation)
            + 2.0 * end_margin)


def design_memory(shape, params, geometry) -> None:
    """Refuse, before the design starts, a design whose arrays would not fit in memory.

    Parameters
    ----------
    shape : tuple of int
        ``(H, W)`` of the image.
    params : DesignParameters
    geometry : GeometryParameters
        For the zigzag tooth width, the end margin and the subdivisions.

    Raises
    ------
    InputError
    """
    h, w = (int(v) for v in shape)  # the relaxation history is checked by DesignParameters
    lens_w = lens_width_bound(w, params, geometry.end_margin)
    teeth = lens_w / geometry.zigzag_tooth
    vertices = h * (2.0 * teeth + 8.0) + 4.0 * h * w * (geometry.subdivisions + 2)
    check_memory(
        f"the row outlines of a lens about {lens_w:.3g} m wide",
        _VERTEX_BYTES * vertices,
        "lower --screen-distance-mm or --pixel-size-mm, or raise --tooth-mm",
    )
