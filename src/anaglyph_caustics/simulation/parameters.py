"""Parameters of the photon-traced simulation, one frozen dataclass.

All lengths in metres, angles in radians, wavelengths in metres.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from ..errors import InputError
from .spectra import SPECTRA, FilterCurve

__all__ = ["SimulationParameters", "SIDE_FACES", "SUN_DIAMETER", "OUTLINES", "select_outline"]

#: Mean angular diameter of the sun, 0.533° in radians (physical-data.md).
SUN_DIAMETER = math.radians(0.533)
#: Models of the rows' side faces (the planes y = y_min, y_max of every row).
SIDE_FACES = ("sheet", "glued")
#: Which row outlines of a lens to trace (``None``: the as-fabricated one when the lens has it).
OUTLINES = ("as-fabricated", "as-designed")


def _number(name, value, *, low=None, strict=True, unit=""):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"{name} must be a finite number{unit}, got {value!r}")
    if low is not None and (value <= low if strict else value < low):
        rel = "greater than" if strict else "at least"
        raise InputError(f"{name} must be {rel} {low}{unit}, got {value!r}")
    return float(value)


def _integer(name, value, low):
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise InputError(f"{name} must be an integer of at least {low}, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class SimulationParameters:
    """Everything that controls one photon-tracing run.

    Parameters
    ----------
    photons : int
        Number of photons emitted (default 20 000 000).
    seed : int
        Seed of the counter-based random streams: the same seed gives identical results
        whatever the number of threads.
    sun_diameter : float
        Angular diameter of the sun disc, radians (default 0.533° = 9.30e-3 rad; 0 gives
        parallel light along -z).
    sun_tilt : float
        Angle of the sun's centre from the lens normal in the x-z plane, radians, positive
        when the light travels towards +x (default 0: the sun straight above). Equal to
        tilting the lens and its screen together by -sun_tilt about the prisms' axis y
        (§3.1, rotation parallax).
    spectrum : {"astm-g173", "d65", "flat"}
        Spectral power distribution the photons' wavelengths are drawn from.
    wavelength_range : tuple of float
        ``(lo, hi)`` of the 1-nm wavelength grid, metres (default 400-700 nm).
    wavelengths : tuple of float or None
        Monochromatic passes: photons are split equally among these wavelengths (metres)
        instead of drawn from ``spectrum``. Used by the Mitsuba cross-check.
    side_faces : {"sheet", "glued"}
        ``"sheet"``: every row is a separate laser-cut sheet with polished side faces that
        reflect totally (a perfect mirror for the y-component). ``"glued"``: the rows form
        one solid; light in the glass crosses into the neighbouring row.
    max_bounces : int
        Most surface interactions of one photon before it counts as stray (default 32).
    supersample : int
        Screen bins per pixel along x and y (default 2).
    screen_distances : tuple of float or None
        Lens-to-screen distances, metres: every screen is the plane ``z = z_h - s`` below
        the lens's reference height z_h. ``None``: only the design distance (z = 0).
    edge_radius : float
        Radius of the rounded convex corners of the row outlines' bottoms, metres (0 =
        sharp), modelled by bending the normals (Fig. 12).
    ripple_amplitude : float
        Height amplitude A of a sinusoidal ripple along y on the facets, metres (0 = none);
        the facet normal gets the y-slope ``A 2π/P cos(2π y/P)``.
    ripple_period : float
        Period P of the ripple along y, metres.
    batch_size : int
        Photons traced per batch (default 500 000); memory does not grow with
        ``photons``.
    filter_red, filter_cyan : FilterCurve or None
        Transmittance of the glasses' filters; ``None`` uses the Wratten-shaped defaults
        of :mod:`~anaglyph_caustics.simulation.spectra`.
    fill_weight : float
        Photon density emitted over everything but the facets (the zigzag fill, steps),
        relative to that over the facets, in (0, 1]; those photons carry 1/fill_weight
        times more energy, so every image keeps its expectation (importance sampling,
        :func:`~anaglyph_caustics.simulation.tracer.emission_cells`). Default 1: uniform
        emission. Light over the fill mostly goes back up, so a small value spends the
        photons where light reaches the screen. Below 1 every pixel's facets also get
        the same expected number of photons (the density over the facets is relative
        to their mean), and the sun direction, wavelength and first two Fresnel
        decisions are quasi-random (see ``docs/simulation.md``).
    outline : {"as-fabricated", "as-designed"} or None
        Which outline of a lens folder to trace: the one the process's tool leaves
        (``geometry.as_fabricated`` of ``lens.json``), or the ideal designed one. ``None``
        (default): the as-fabricated outline when the lens has one, else the designed
        one. Tracing an as-fabricated outline, leave ``edge_radius`` at 0: its edges are
        rounded in the outline itself.
    material_floor : bool
        Also measure the floors of the screen disparity that the material and the prisms
        set: the stereo matcher on ideal views spread by each filter's dispersion and on
        ideal views blurred by the sun's image through each prism
        (:func:`~anaglyph_caustics.simulation.screen.material_floor`), in
        ``metrics.json["screen"]``. A diagnostic of the measurement, off by default (it
        adds about 6 s to the analysis of the 200-px motorcycle at 4 bins per pixel).
    ghost_light : bool
        Default True. False leaves out of every image the photons that reach a screen by
        any other path than top → one facet → screen (reflections inside the lens,
        re-entry through a neighbouring prism, light through the zigzag fill or the
        steps): the caustic of the direct light alone, a diagnostic of what the ghost
        light does to the views and the screen metrics. The photon counts and the
        energy-weighted fates (``light_throughput``, ``stray_light_fraction``) still
        count those photons; the facet-labelled moments, which hold direct light only,
        do not change.

    Examples
    --------
    >>> from anaglyph_caustics import SimulationParameters
    >>> p = SimulationParameters(photons=1_000_000, seed=7)
    >>> p.replace(seed=8).seed, p.spectrum
    (8, 'astm-g173')
    """

    photons: int = 20_000_000
    seed: int = 0
    sun_diameter: float = SUN_DIAMETER
    spectrum: str = "astm-g173"
    wavelength_range: tuple = (400e-9, 700e-9)
    wavelengths: tuple | None = None
    side_faces: str = "sheet"
    max_bounces: int = 32
    supersample: int = 2
    screen_distances: tuple | None = None
    edge_radius: float = 0.0
    ripple_amplitude: float = 0.0
    ripple_period: float = 1e-3
    batch_size: int = 500_000
    filter_red: FilterCurve | None = None
    filter_cyan: FilterCurve | None = None
    sun_tilt: float = 0.0
    fill_weight: float = 1.0
    outline: str | None = None
    material_floor: bool = False
    ghost_light: bool = True

    def __post_init__(self):
        _integer("photons", self.photons, 1)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not (
            0 <= self.seed < 2**63
        ):
            raise InputError(
                f"seed must be a whole number from 0 to 2^63 - 1, got {self.seed!r}"
            )
        d = _number("sun diameter", self.sun_diameter, low=0.0, strict=False, unit=" radians")
        if d > math.radians(10.0):
            raise InputError(
                f"sun diameter {d} rad is over 10°; give it in radians (0.533° = 9.3e-3 rad)"
            )
        spec = str(self.spectrum).strip().lower()
        if spec not in SPECTRA:
            raise InputError(f"unknown spectrum {self.spectrum!r}; use one of {', '.join(SPECTRA)}")
        object.__setattr__(self, "spectrum", spec)
        try:
            lo, hi = (float(v) for v in self.wavelength_range)
        except (TypeError, ValueError) as exc:
            raise InputError("wavelength range must be a pair (lo, hi) of metres") from exc
        if not (0 < lo < hi < 1e-5) or hi - lo < 1e-9:
            raise InputError(
                f"wavelength range ({lo}, {hi}) must satisfy 0 < lo < hi, at least 1 nm wide, "
                "in metres (e.g. (400e-9, 700e-9))"
            )
        object.__setattr__(self, "wavelength_range", (lo, hi))
        if self.wavelengths is not None:
            try:
                ws = tuple(float(v) for v in self.wavelengths)
            except (TypeError, ValueError) as exc:
                raise InputError("wavelengths must be a sequence of metres or None") from exc
            if not ws or any(not (math.isfinite(w) and 0 < w < 1e-5) for w in ws):
                raise InputError(
                    f"wavelengths {self.wavelengths!r} must be a non-empty list of positive "
                    "metres (e.g. (486.1e-9, 656.3e-9))"
                )
            object.__setattr__(self, "wavelengths", ws)
        if self.side_faces not in SIDE_FACES:
            raise InputError(
                f"side faces {self.side_faces!r} unknown; use one of {', '.join(SIDE_FACES)}"
            )
        if self.outline is not None and self.outline not in OUTLINES:
            raise InputError(
                f"outline {self.outline!r} unknown; use one of {', '.join(OUTLINES)}"
            )
        _integer("max bounces", self.max_bounces, 2)
        _integer("supersample", self.supersample, 1)
        if self.screen_distances is not None:
            try:
                sd = tuple(float(v) for v in self.screen_distances)
            except (TypeError, ValueError) as exc:
                raise InputError("screen distances must be a sequence of metres or None") from exc
            if not sd or any(not (math.isfinite(s) and s > 0) for s in sd):
                raise InputError(
                    f"screen distances {self.screen_distances!r} must be positive metres"
                )
            object.__setattr__(self, "screen_distances", sd)
        _number("edge radius", self.edge_radius, low=0.0, strict=False, unit=" m")
        _number("ripple amplitude", self.ripple_amplitude, low=0.0, strict=False, unit=" m")
        _number("ripple period", self.ripple_period, low=0.0, unit=" m")
        _integer("batch size", self.batch_size, 1)
        t = _number("sun tilt", self.sun_tilt, unit=" radians")
        if abs(t) > math.radians(30.0):
            raise InputError(f"sun tilt {t} rad is over 30°; give it in radians (2° = 0.0349 rad)")
        fw = _number("fill weight", self.fill_weight, low=0.0)
        if fw > 1.0:
            raise InputError(
                f"fill weight {fw} must lie in (0, 1]: the photon density over the fill "
                "relative to that over the facets"
            )
        object.__setattr__(self, "fill_weight", float(fw))
        if not isinstance(self.material_floor, bool):
            raise InputError(f"material_floor must be True or False, got {self.material_floor!r}")
        if not isinstance(self.ghost_light, bool):
            raise InputError(f"ghost_light must be True or False, got {self.ghost_light!r}")
        for name in ("filter_red", "filter_cyan"):
            f = getattr(self, name)
            if f is not None and not isinstance(f, FilterCurve):
                raise InputError(f"{name} must be a FilterCurve or None, got {type(f).__name__}")

    def replace(self, **changes: object) -> "SimulationParameters":
        """Return a copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """JSON-ready description of every parameter, with units in the keys."""
        return {
            "photons": int(self.photons),
            "seed": int(self.seed),
            "sun_diameter_rad": self.sun_diameter,
            "spectrum": self.spectrum,
            "wavelength_range_m": list(self.wavelength_range),
            "wavelengths_m": None if self.wavelengths is None else list(self.wavelengths),
            "side_faces": self.side_faces,
            "max_bounces": int(self.max_bounces),
            "supersample": int(self.supersample),
            "screen_distances_m": (
                None if self.screen_distances is None else list(self.screen_distances)
            ),
            "edge_radius_m": self.edge_radius,
            "ripple_amplitude_m": self.ripple_amplitude,
            "ripple_period_m": self.ripple_period,
            "batch_size": int(self.batch_size),
            "filter_red": None if self.filter_red is None else self.filter_red.to_dict(),
            "filter_cyan": None if self.filter_cyan is None else self.filter_cyan.to_dict(),
            "sun_tilt_rad": self.sun_tilt,
            "fill_weight": self.fill_weight,
            "outline": self.outline,
            "material_floor": bool(self.material_floor),
            "ghost_light": bool(self.ghost_light),
        }

    @classmethod
    def from_dict(cls, d: dict) -> "SimulationParameters":
        """Inverse of :meth:`to_dict`."""

        def curve(c):
            if c is None:
                return None
            return FilterCurve(tuple(c["wavelengths_m"]), tuple(c["transmittance"]), c["name"])

        return cls(
            photons=d["photons"],
            seed=d["seed"],
            sun_diameter=d["sun_diameter_rad"],
            spectrum=d["spectrum"],
            wavelength_range=tuple(d["wavelength_range_m"]),
            wavelengths=None if d["wavelengths_m"] is None else tuple(d["wavelengths_m"]),
            side_faces=d["side_faces"],
            max_bounces=d["max_bounces"],
            supersample=d["supersample"],
            screen_distances=(
                None if d["screen_distances_m"] is None else tuple(d["screen_distances_m"])
            ),
            edge_radius=d["edge_radius_m"],
            ripple_amplitude=d["ripple_amplitude_m"],
            ripple_period=d["ripple_period_m"],
            batch_size=d["batch_size"],
            filter_red=curve(d["filter_red"]),
            filter_cyan=curve(d["filter_cyan"]),
            sun_tilt=d.get("sun_tilt_rad", 0.0),
            fill_weight=d.get("fill_weight", 1.0),
            outline=d.get("outline"),
            material_floor=d.get("material_floor", False),
            ghost_light=d.get("ghost_light", True),
        )


def select_outline(outline, geometry, as_fabricated):
    """Pick the outline to trace and its name, ``"as_fabricated"`` or ``"as_designed"``.

    Parameters
    ----------
    outline : {"as-fabricated", "as-designed"} or None
        :attr:`SimulationParameters.outline`; ``None`` takes the as-fabricated outline
        when there is one.
    geometry, as_fabricated : LensGeometry, LensGeometry or None
        The designed rows and the as-fabricated ones (``None``: the lens has none).

    Returns
    -------
    (str, LensGeometry)

    Raises
    ------
    InputError
        ``"as-fabricated"`` asked of a lens without an as-fabricated outline.
    """
    if outline == "as-designed":
        return "as_designed", geometry
    if as_fabricated is not None:
        return "as_fabricated", as_fabricated
    if outline == "as-fabricated":
        raise InputError(
            "this lens has no as-fabricated outline (it was designed without a fabrication "
            "process); design it with --process, or simulate with --outline as-designed"
        )
    return "as_designed", geometry
