"""Parameters of the row outlines (paper §3 Figs. 5-6, §4 post-processing, Fig. 10).

All lengths in metres (SI); the fabrication files convert to millimetres.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from ..errors import InputError

__all__ = ["GeometryParameters", "PROFILES", "ALIGNMENTS"]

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
    """

    profile: str = "single-curved"
    subdivisions: int = 8
    alignment: str = "common-height"
    thickness_threshold: float = 3e-3
    zigzag_tooth: float = 0.5e-3
    min_thickness: float = 2e-3
    min_feature: float = 0.15e-3
    end_margin: float = 5e-3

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

    def replace(self, **changes) -> "GeometryParameters":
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
        )
