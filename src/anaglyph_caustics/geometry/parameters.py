"""Parameters of the row outlines (paper §3 Figs. 5-6, §4 post-processing, Fig. 10).

All lengths in metres (SI); the fabrication files convert to millimetres.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from ..errors import InputError

if TYPE_CHECKING:
    from ..process import FabricationProcess

__all__ = ["GeometryParameters", "PROFILES", "ALIGNMENTS", "ZIGZAG_TOOL_FACTOR"]

#: Smallest zigzag tooth, in units of the tool's valley radius plus its tip radius
#: (:meth:`GeometryParameters.for_process`).
ZIGZAG_TOOL_FACTOR = 10.0

#: Prism shapes of Fig. 5: (a) planar, (b) single curved, (c) double curved.
PROFILES = ("planar", "single-curved", "double-curved")
#: Alignments of Fig. 10: (a) common height z_h, (b) vertical steps only above a
#: thickness threshold, (c) no vertical steps (thick lens).
ALIGNMENTS = ("common-height", "threshold", "thick")


def _length(name, value, *, allow_zero=False, allow_inf=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value):
        raise InputError(f"{name} must be a number of metres, got {value!r}")
    if math.isinf(value) and not (allow_inf and value > 0):
        raise InputError(f"{name} must be finite, got {value!r}; give it in metres")
    if value < 0 or (value == 0 and not allow_zero):
        rel = "non-negative" if allow_zero else "positive"
        raise InputError(f"{name} must be {rel} (metres), got {value!r}")
    return float(value)


@dataclass(frozen=True)
class GeometryParameters:
    """How the designed prisms become row outlines.

    Parameters
    ----------
    profile : {"planar", "single-curved", "double-curved"}
        Prism shape (Fig. 5). ``"single-curved"`` (default, the paper's choice for all its
        lenses but one) approximates a slightly convex bottom by ``subdivisions`` planar
        pieces whose centre rays all land on the pixel centre; ``"double-curved"`` chooses
        each piece's angle by least squares of the red and cyan landing errors (see
        ``docs/geometry.md``); ``"planar"`` keeps one facet per prism.
    subdivisions : int
        Planar pieces per curved prism (default 8). A prism is cut into fewer pieces where
        a piece would be narrower than ``min_feature``; prisms narrower than two features
        stay planar. Ignored for ``"planar"``.
    alignment : {"common-height", "threshold", "thick"}
        Fig. 10: (a) every prism's lowest point at z_h, vertical steps between prisms
        (default); (b) prisms joined continuously, with a vertical step back down only
        where a group would grow thicker than ``thickness_threshold``; (c) prisms joined
        continuously everywhere (thick lens).
    thickness_threshold : float
        Largest height span of a continuously joined group in alignment (b), metres
        (default 3 mm).
    zigzag_tooth : float
        Largest width of one 45° tooth of the light-blocking fill, metres (default 0.5 mm;
        the teeth are fitted exactly into every empty stretch).
    min_thickness : float
        Solid material above the highest point of the bottom, metres (default 2 mm).
    min_feature : float
        Smallest feature the cutter makes, metres (default 0.15 mm, the paper's laser).
        Zigzag teeth are merged so that none is narrower; empty stretches narrower than
        this become flat pieces (``SEG_OTHER``, which let light through: their total width
        is reported); every segment that is still shorter is counted in the reports.
    end_margin : float
        Zigzag-filled solid beyond the outermost prisms at both ends of every row,
        metres (default 5 mm), where bolt holes can go.
    segment_tolerance : float
        Shortest outline segment, metres (default 0: only the numerical tolerances of
        1 pm). Gaps between facets and vertical steps up to it are closed, and shorter
        segments left after that are merged into their neighbours, so that no segment is
        shorter (a fabrication process's tolerance, at most 1 µm).
    min_tooth : float
        Narrowest zigzag tooth, metres (default 0: ``min_feature``); a stretch narrower
        than this becomes a flat piece. A tool of radius r reaches into the valley
        pockets of a tooth only if the tooth is at least 4 r wide (each pocket's opening
        is half the tooth, the tool's diameter); in narrower gaps the tool would leave an
        arc that dips onto the facets beside them.
    min_wall : float
        Thinnest wall of material that survives making and handling, metres (default 0:
        no check). With the prisms' lowest points at z_h, a prism narrower than this
        whose neighbours both stand higher hangs down between two vertical steps as a
        thin fin; where the fin is longer than it is wide, the prism is raised until one
        of the steps vanishes, and its angle re-solved at the new height, which removes
        the long thin structure (paper §5, Fig. 11).

    Examples
    --------
    >>> from anaglyph_caustics import GeometryParameters
    >>> from anaglyph_caustics.process import get_process
    >>> g = GeometryParameters().for_process(get_process("laser"))
    >>> g.profile, g.min_feature >= 0.15e-3
    ('single-curved', True)
    """

    profile: str = "single-curved"
    subdivisions: int = 8
    alignment: str = "common-height"
    thickness_threshold: float = 3e-3
    zigzag_tooth: float = 0.5e-3
    min_thickness: float = 2e-3
    min_feature: float = 0.15e-3
    end_margin: float = 5e-3
    segment_tolerance: float = 0.0
    min_tooth: float = 0.0
    min_wall: float = 0.0

    def __post_init__(self):
        if self.profile not in PROFILES:
            raise InputError(
                f"prism profile {self.profile!r} is unknown; use one of {', '.join(PROFILES)}"
            )
        if self.alignment not in ALIGNMENTS:
            raise InputError(
                f"alignment {self.alignment!r} is unknown; use one of {', '.join(ALIGNMENTS)}"
            )
        s = self.subdivisions
        if isinstance(s, bool) or not isinstance(s, int) or not 1 <= s <= 1000:
            raise InputError(f"subdivisions must be an integer from 1 to 1000, got {s!r}")
        _length("thickness threshold", self.thickness_threshold, allow_inf=True)
        _length("zigzag tooth width", self.zigzag_tooth)
        _length("minimum thickness", self.min_thickness)
        _length("minimum feature size", self.min_feature, allow_zero=True)
        _length("end margin", self.end_margin)
        _length("segment tolerance", self.segment_tolerance, allow_zero=True)
        _length("minimum wall", self.min_wall, allow_zero=True)
        _length("minimum tooth", self.min_tooth, allow_zero=True)
        if self.segment_tolerance > 1e-6 * (1 + 1e-12):
            raise InputError(
                f"segment tolerance {self.segment_tolerance * 1e6:g} µm is above 1 µm; "
                "give at most 1e-6 m"
            )
        if self.zigzag_tooth < self.min_feature:
            raise InputError(
                f"zigzag tooth {self.zigzag_tooth * 1e3:.3f} mm is narrower than the minimum "
                f"feature {self.min_feature * 1e3:.3f} mm; use a tooth of at least the feature size"
            )
        if self.end_margin < self.min_feature:
            raise InputError(
                f"end margin {self.end_margin * 1e3:.3f} mm is narrower than the minimum feature "
                f"{self.min_feature * 1e3:.3f} mm; use at least the feature size"
            )

    def replace(self, **changes: object) -> "GeometryParameters":
        """Return a copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """JSON-ready description, lengths in metres."""
        return {
            "profile": self.profile,
            "subdivisions": int(self.subdivisions),
            "alignment": self.alignment,
            "thickness_threshold_m": (
                None if math.isinf(self.thickness_threshold) else self.thickness_threshold
            ),
            "zigzag_tooth_m": self.zigzag_tooth,
            "min_thickness_m": self.min_thickness,
            "min_feature_m": self.min_feature,
            "end_margin_m": self.end_margin,
            "segment_tolerance_m": self.segment_tolerance,
            "min_tooth_m": self.min_tooth,
            "min_wall_m": self.min_wall,
        }

    @classmethod
    def from_dict(cls, d: dict) -> "GeometryParameters":
        """Inverse of :meth:`to_dict`."""
        thr = d["thickness_threshold_m"]
        return cls(
            profile=d["profile"],
            subdivisions=int(d["subdivisions"]),
            alignment=d["alignment"],
            thickness_threshold=math.inf if thr is None else float(thr),
            zigzag_tooth=float(d["zigzag_tooth_m"]),
            min_thickness=float(d["min_thickness_m"]),
            min_feature=float(d["min_feature_m"]),
            end_margin=float(d["end_margin_m"]),
            segment_tolerance=float(d.get("segment_tolerance_m", 0.0)),
            min_tooth=float(d.get("min_tooth_m", 0.0)),
            min_wall=float(d.get("min_wall_m", 0.0)),
        )

    def for_process(self, process: FabricationProcess) -> "GeometryParameters":
        """Return these parameters fitted to a process (``process.FabricationProcess``).

        The smallest feature, the segment tolerance and the thinnest wall are the
        process's. The zigzag teeth are sized for the tool: a 45° tooth returns light by
        two total internal reflections, but the tool rounds its valleys (radius
        ``tool_radius``) and its tips (``edge_radius``), and on an arc of radius ρ the
        incidence of vertical light is below the critical angle θ_c over a width
        ``2 ρ sin θ_c``, through which light leaks to the screen. Teeth at least
        :data:`ZIGZAG_TOOL_FACTOR` (ρ_valley + ρ_tip) wide keep that below
        ``2 sin θ_c / 10`` ≈ 13 % of the fill's light in PMMA. Stretches narrower than
        four tool radii are flat (``min_tooth``).
        """
        if process is None or process.is_ideal and process.min_feature == 0:
            return self
        tooth = max(self.zigzag_tooth,
                    ZIGZAG_TOOL_FACTOR * (process.tool_radius + process.edge_radius))
        return self.replace(
            min_feature=max(self.min_feature, process.min_feature),
            zigzag_tooth=tooth,
            end_margin=max(self.end_margin, tooth),
            segment_tolerance=process.segment_tolerance,
            min_tooth=max(self.min_tooth, 4.0 * process.tool_radius),
            min_wall=process.min_wall,
        )
