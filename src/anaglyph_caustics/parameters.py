"""Frozen parameter dataclasses, one per stage of the pipeline.

Lengths are metres and angles radians (SI) everywhere inside the package; the command
line converts from the millimetres and degrees that users type. Every dataclass has a
``to_dict`` that goes into ``lens.json`` so that a run can be reproduced from its folder.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, cast

from .errors import InputError
from .materials import Glasses, Material, get_material

if TYPE_CHECKING:
    import numpy as np

__all__ = ["Setup", "DesignParameters", "MODES"]

MODES = ("anaglyph", "parallax", "blend", "rotation")


#: Smallest pixel pitch and row height, metres: a prism narrower than 10 µm spreads light
#: by diffraction (angle ≈ λ/width ≈ 0.05 rad) more than the design's refraction steers it.
MIN_PIXEL_SIZE = 10e-6


def _finite_positive(name, value, unit):
    if isinstance(value, bool) or not (
        isinstance(value, (int, float)) and math.isfinite(value) and value > 0
    ):
        of = f" of {unit}" if unit else ""
        raise InputError(f"{name} must be a positive number{of}, got {value!r}")


@dataclass(frozen=True)
class Setup:
    """The physical arrangement of sun, lens and screen (paper, Fig. 3).

    Parameters
    ----------
    screen_distance : float
        z_h, height of the prisms' lowest points above the screen, metres (default 0.2 m,
        the paper's z_p ≈ 20 cm).
    pixel_size : float
        p_s, horizontal pitch of the caustic's pixels on the screen, metres (default 1 mm).
    row_height : float or None
        Vertical pitch of the caustic's pixels, which is also the height of one lens row
        (the sheet thickness when rows are laser-cut), metres; ``None`` means square
        pixels, ``row_height = pixel_size``.

    Notes
    -----
    Coordinates: the screen is the plane z = 0, light comes from +z travelling towards
    -z, x is to the viewer's right and y up. Pixel (row r, column c) of an H × W image has
    its centre at ``x = (c + 1/2 - W/2) p_s``, ``y = (H/2 - r - 1/2) row_height``: the image
    is centred on the origin and row 0 is at the top.

    Examples
    --------
    >>> from anaglyph_caustics import Setup
    >>> s = Setup(screen_distance=0.2, pixel_size=1e-3)
    >>> s.pixel_height  # square pixels unless row_height is given
    0.001
    """

    screen_distance: float = 0.2
    pixel_size: float = 1e-3
    row_height: float | None = None

    def __post_init__(self):
        _finite_positive("screen distance", self.screen_distance, "metres")
        _finite_positive("pixel size", self.pixel_size, "metres")
        if self.row_height is not None:
            _finite_positive("row height", self.row_height, "metres")
        for name, v in (("pixel size", self.pixel_size), ("row height", self.pixel_height)):
            if v < MIN_PIXEL_SIZE:
                raise InputError(
                    f"{name} {v * 1e3:.3g} mm is below {MIN_PIXEL_SIZE * 1e3:g} mm, where a "
                    "prism diffracts light more than it refracts it; use larger pixels"
                )

    @property
    def pixel_height(self) -> float:
        """Vertical pixel pitch = lens row height, metres."""
        return self.pixel_size if self.row_height is None else self.row_height

    def pixel_centres(self, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """``(x, y)`` centres of the pixel columns (W,) and rows (H,), metres."""
        import numpy as np

        h, w = shape
        x = (np.arange(w) + 0.5 - w / 2) * self.pixel_size
        y = (h / 2 - np.arange(h) - 0.5) * self.pixel_height
        return x, y

    def to_dict(self) -> dict:
        """JSON-ready description, with the conventions spelled out."""
        return {
            "screen_distance_m": self.screen_distance,
            "pixel_size_m": self.pixel_size,
            "row_height_m": self.pixel_height,
            "screen_plane": "z = 0",
            "light_direction": [0.0, 0.0, -1.0],
            "axes": "x right, y up, z from the screen towards the lens and the sun",
        }


@dataclass(frozen=True)
class DesignParameters:
    """Everything that controls the lens design (paper §3, §3.1, §4).

    Parameters
    ----------
    material : str or Material
        Preset name (``pmma``, ``pmma-sultanova``, ``polycarbonate``, ``n-bk7``), a
        refractiveindex.info entry ``shelf/book/page``, or a :class:`Material`.
    glasses : Glasses
        Design wavelengths λ_cyan, λ_red.
    setup : Setup
        Screen distance and pixel pitch.
    mode : {"anaglyph", "parallax", "blend", "rotation"}
        What the second image controls: disparity through the glasses (Eqs. 1-5), parallax
        motion without glasses (§3.1, Eq. 9 corrected), a weighted blend of both angles,
        or parallax under a slight tilt of the lens (§3.1, rotation; see
        :func:`anaglyph_caustics.optics.rotation_parallax`).
    blend_weight : float
        In ``blend`` mode, the weight of the parallax angle (0 = anaglyph, 1 = parallax).
    overall_intensity : float
        S, the global intensity (Eq. 7): at S = 1 the brightest pixel gets as much light
        as the screen next to the lens. Larger S means wider prisms, more overlaps.
    error_balance : float
        ω^l in (0, 1): each relaxation step of s scales both prisms by (ω^l)^(s/p_s). Close
        to 1 favours moving (disparity error), small favours shrinking (intensity error).
    max_angle : float
        Largest |α|, radians (default 40°, the paper's limit; must stay below the critical
        angle of λ_cyan, ≈ 41.9° in PMMA).
    step_cap : float
        Largest relaxation move per step, in pixels (default 0.48; see
        :mod:`anaglyph_caustics.relaxation` for why the paper's "max" is read as a cap).
    max_disparity : float or None
        Largest |disparity| on the screen, metres; ``None`` means the widest range the
        maximum angle allows.
    max_disparity_fraction : float or None
        Alternative to ``max_disparity``: the largest |disparity| as a fraction of d_tm.
    screen_depth : float
        Where the screen plane lies in the scene's depth range: 0 = at the nearest point,
        1 = at the farthest, 0.5 (default) = half way.
    rescale : bool
        If a requested disparity range is unreachable, shrink it to the reachable one
        instead of refusing.
    max_iterations : int
        Safeguard on relaxation iterations per row; overlaps left then are resolved by
        scaling alone (reported in the history).
    intensity_encoding : {"linear", "srgb"}
        How the intensity image's values map to light on the wall: ``"linear"`` (default,
        as in the paper: the value is the wanted irradiance relative to the brightest
        pixel) or ``"srgb"`` (the values are a photograph's sRGB code values, decoded to
        linear light first, so that the caustic looks like the photograph).
    depth_mapping : {"linear", "compress", "log"}
        Depth compression of §6.3 ([DRE*12], [CHA*14]): the curve that maps the depth
        fraction to disparity (:mod:`anaglyph_caustics.remedies`; default linear).
    depth_strength : float
        k > 0 of the compressive curves (default 2).
    occlusion : {"none", "offset", "background"}
        §6.3's fixes for the background missing at depth edges (default none):
        ``offset``, the disparity-dependent x-offset that moves near parts left;
        ``background``, a separate layer of background pixels: each image row becomes two
        prism rows of half the row height, the image's and the layer's
        (:func:`anaglyph_caustics.targets.with_background_layer`; the design's
        ``params`` then hold the halved row height).
    occlusion_amount : float
        a in [0, 1]: of the offset Δx = a d / 2 (default 1: the red view shows the input
        image undistorted), or the share of each gap that the background layer fills
        (default 1: all of it).
    texture : float
        A in [0, 1]: high frequencies added to flat intensity areas (§6.3; default 0).
    texture_seed : int
        Seed of the texture pattern (default 0).

    Examples
    --------
    >>> from anaglyph_caustics import DesignParameters, Setup
    >>> p = DesignParameters(setup=Setup(screen_distance=0.5, pixel_size=0.5e-3))
    >>> p.material.name, p.setup.screen_distance
    ('pmma', 0.5)
    >>> p.replace(overall_intensity=1.5).overall_intensity
    1.5
    """

    material: str | Material = "pmma"
    glasses: Glasses = field(default_factory=Glasses)
    setup: Setup = field(default_factory=Setup)
    mode: str = "anaglyph"
    blend_weight: float = 0.5
    overall_intensity: float = 1.0
    error_balance: float = 0.9
    max_angle: float = math.radians(40.0)
    step_cap: float = 0.48
    max_disparity: float | None = None
    max_disparity_fraction: float | None = None
    screen_depth: float = 0.5
    rescale: bool = False
    max_iterations: int = 20000
    intensity_encoding: str = "linear"
    depth_mapping: str = "linear"
    depth_strength: float = 2.0
    occlusion: str = "none"
    occlusion_amount: float = 1.0
    texture: float = 0.0
    texture_seed: int = 0

    def __post_init__(self):
        object.__setattr__(self, "material", get_material(self.material))
        if self.mode not in MODES:
            raise InputError(f"mode {self.mode!r} is unknown; use one of {', '.join(MODES)}")
        if not 0.0 <= self.blend_weight <= 1.0:
            raise InputError(f"blend weight must lie in [0, 1], got {self.blend_weight}")
        _finite_positive("overall intensity S", self.overall_intensity, "")
        if not (0.0 < self.error_balance < 1.0):
            raise InputError(
                f"error balance ω^l must lie strictly between 0 and 1, got {self.error_balance}"
            )
        _finite_positive("step cap", self.step_cap, "pixels")
        n_c, _, _ = self.glasses.indices(self.material)
        crit = math.asin(1.0 / n_c)
        if not (0.0 < self.max_angle < crit):
            raise InputError(
                f"maximum angle {math.degrees(self.max_angle):.2f}° must lie between 0° and the "
                f"critical angle {math.degrees(crit):.2f}° of {self.material.name} at "
                f"{self.glasses.wavelength_cyan * 1e9:.1f} nm; lower it"
            )
        if self.max_disparity is not None and self.max_disparity_fraction is not None:
            raise InputError(
                "give the maximum disparity either in metres or as a fraction of d_tm, not both"
            )
        if self.max_disparity is not None:
            _finite_positive("maximum disparity", self.max_disparity, "metres")
        if self.max_disparity_fraction is not None:
            _finite_positive("maximum disparity fraction", self.max_disparity_fraction, "d_tm")
        if not 0.0 <= self.screen_depth <= 1.0:
            raise InputError(
                "screen depth must lie in [0, 1] (0 = nearest, 1 = farthest), "
                f"got {self.screen_depth}"
            )
        if self.intensity_encoding not in ("linear", "srgb"):
            raise InputError(
                f"intensity encoding {self.intensity_encoding!r} is unknown; use linear or srgb"
            )
        n = self.max_iterations
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise InputError(f"max iterations must be a whole number of at least 1, got {n!r}")
        from .limits import check_memory

        # the relaxation keeps a history of three numbers per iteration run (relax_rows;
        # it grows with the iterations done, up to this)
        check_memory(f"the relaxation history of up to {n} iterations", 24.0 * (n + 1),
                     "lower the maximum number of iterations")
        from .remedies import DEPTH_MAPPINGS, OCCLUSION_MODES

        if self.depth_mapping not in DEPTH_MAPPINGS:
            raise InputError(f"depth mapping {self.depth_mapping!r} is unknown; use one of "
                             f"{', '.join(DEPTH_MAPPINGS)}")
        _finite_positive("depth mapping strength", self.depth_strength, "(dimensionless)")
        if self.depth_strength > 10:
            raise InputError(
                f"depth mapping strength must be at most 10, got {self.depth_strength}")
        if self.occlusion not in OCCLUSION_MODES:
            raise InputError(f"occlusion fix {self.occlusion!r} is unknown; use one of "
                             f"{', '.join(OCCLUSION_MODES)}")
        if not 0.0 <= self.occlusion_amount <= 1.0:
            raise InputError("occlusion amount a of the offset or the background layer "
                             f"(--occlusion-amount) must lie in [0, 1], got "
                             f"{self.occlusion_amount}")
        if not 0.0 <= self.texture <= 1.0:
            raise InputError(f"texture amount must lie in [0, 1], got {self.texture}")

    @property
    def _material(self) -> Material:
        # ``material`` is a Material once __post_init__ has looked a name up
        return cast(Material, self.material)

    @property
    def indices(self) -> tuple[float, float, float]:
        """``(n_cyan, n_red, n_mean)`` of the material at the design wavelengths."""
        return self.glasses.indices(self._material)

    def replace(self, **changes: Any) -> DesignParameters:
        """Return a copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """JSON-ready description of every parameter, with units."""
        return {
            "material": self._material.to_dict(),
            "glasses": self.glasses.to_dict(),
            "setup": self.setup.to_dict(),
            "mode": self.mode,
            "blend_weight": self.blend_weight,
            "overall_intensity_S": self.overall_intensity,
            "error_balance_omega_l": self.error_balance,
            "max_angle_rad": self.max_angle,
            "step_cap_pixels": self.step_cap,
            "max_disparity_m": self.max_disparity,
            "max_disparity_fraction_of_dtm": self.max_disparity_fraction,
            "screen_depth": self.screen_depth,
            "rescale": self.rescale,
            "max_iterations": int(self.max_iterations),
            "intensity_encoding": self.intensity_encoding,
            "depth_mapping": self.depth_mapping,
            "depth_strength": self.depth_strength,
            "occlusion": self.occlusion,
            "occlusion_amount": self.occlusion_amount,
            "texture": self.texture,
            "texture_seed": int(self.texture_seed),
        }

    @classmethod
    def from_dict(cls, d: dict) -> "DesignParameters":
        """Inverse of :meth:`to_dict`."""
        g = d["glasses"]
        s = d["setup"]
        return cls(
            material=Material.from_dict(d["material"]),
            glasses=Glasses(
                g["wavelength_cyan_m"], g["wavelength_red_m"], g.get("source", "fixed")
            ),
            setup=Setup(s["screen_distance_m"], s["pixel_size_m"], s["row_height_m"]),
            mode=d["mode"],
            blend_weight=d["blend_weight"],
            overall_intensity=d["overall_intensity_S"],
            error_balance=d["error_balance_omega_l"],
            max_angle=d["max_angle_rad"],
            step_cap=d["step_cap_pixels"],
            max_disparity=d["max_disparity_m"],
            max_disparity_fraction=d["max_disparity_fraction_of_dtm"],
            screen_depth=d["screen_depth"],
            rescale=d["rescale"],
            max_iterations=d["max_iterations"],
            intensity_encoding=d.get("intensity_encoding", "linear"),
            depth_mapping=d.get("depth_mapping", "linear"),
            depth_strength=d.get("depth_strength", 2.0),
            occlusion=d.get("occlusion", "none"),
            occlusion_amount=d.get("occlusion_amount", 1.0),
            texture=d.get("texture", 0.0),
            texture_seed=d.get("texture_seed", 0),
        )
