"""Fabrication processes: what a laser cutter, a mill or a printer can make (paper §5).

A :class:`FabricationProcess` describes the tool that will make the lens. The design
stage reads it (rows as thick as the sheet, no lit facet narrower than the smallest
feature, room for the tool at concave corners, no thin slivers), the geometry stage
builds the outline the tool really leaves (``geometry.as_fabricated``), the fabrication
files compensate the kerf and stay within the process's resolution, and the report
estimates the cutting time and the bill of material.

Presets (:data:`PROCESSES`), each overridable field by field:

``laser``
    A CO₂ laser cutting rows from cast acrylic sheet, as the paper's prototypes (§5): beam
    radius 0.15 mm ("the laser radius which is around 0.15 mm on the Epilog Helix"),
    rows cut from 4 mm sheet ("We apply this strategy to 4 mm acrylic glass"). The kerf
    is the beam's diameter. Melting rounds the convex edges ("the melting of the surface,
    causing rounded edges"); the paper gives no radius, so the preset's 0.05 mm, a third
    of the beam radius, is an estimate to replace by a measured one. The cutting speed,
    5 mm/s, is a typical vector-cutting speed of a 40 W CO₂ laser through 4 mm cast
    acrylic; at it a row path of 1.8 m takes the paper's "around 6 minutes to cut".
``mill``
    Profile milling of the same rows from sheet with a 1 mm end mill (radius 0.5 mm),
    the smallest end mill commonly used on acrylic on hobby and prototyping CNC routers;
    the thinnest wall it leaves standing is taken as 0.5 mm, and the feed as 10 mm/s
    (600 mm/min, the usual order for a 1 mm two-flute cutter in acrylic). Milled edges
    are sharp (edge radius 0).
``print``
    A fused-filament printer with the common 0.4 mm nozzle (the smallest feature is one
    extrusion width; bead corners are rounded by the nozzle radius, concave and convex
    alike), 0.1 mm layers, and the 250 × 210 × 220 mm build volume of the Prusa MK4
    class of printers. The lens is printed standing on its side, its rows stacked in
    the layer direction, so that every row profile lies in a layer and the layers do
    not staircase the facets; a lens wider than the bed is split into pieces.
``ideal``
    No tool: the outline as designed, sharp corners, square pixels by default.

All lengths are metres (SI); the command line takes millimetres (``--…-mm``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from .errors import InputError

__all__ = ["FabricationProcess", "PROCESSES", "PROCESS_NAMES", "get_process",
           "SEGMENT_TOLERANCE_MAX"]

#: The largest segment tolerance a process may have, metres (1 µm): no outline segment is
#: shorter, so that float32 mesh files stay free of degenerate facets.
SEGMENT_TOLERANCE_MAX = 1e-6

#: Stock thicknesses of cast acrylic (PMMA) sheet, metres.
ACRYLIC_STOCK = (2e-3, 3e-3, 4e-3, 5e-3, 6e-3, 8e-3, 10e-3)


def _length(name, value, *, zero_ok=True, upper=1.0):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"process {name} must be a finite number of metres, got {value!r}")
    if value < 0 or (value == 0 and not zero_ok):
        raise InputError(f"process {name} must be {'non-negative' if zero_ok else 'positive'} "
                         f"metres, got {value!r}")
    if value > upper:
        raise InputError(f"process {name} {value * 1e3:g} mm is larger than {upper * 1e3:g} mm; "
                         "give it in millimetres on the command line (--…-mm)")
    return float(value)


@dataclass(frozen=True)
class FabricationProcess:
    """The tool that makes the lens, and its limits.

    Parameters
    ----------
    name : {"laser", "mill", "print", "ideal"}
        The preset this process started from.
    tool_radius : float
        Radius of the tool that cuts the outline from the air side (laser beam, end mill,
        nozzle), metres. Concave corners of the material come out rounded by it, notches
        narrower than its diameter are not cut.
    edge_radius : float
        Radius to which convex edges of the material come out rounded (laser melt,
        nozzle bead), metres; 0 keeps them sharp.
    min_feature : float
        Narrowest lit facet the process makes faithfully, metres.
    min_wall : float
        Thinnest wall of material that survives making and handling, metres; longer
        slivers thinner than this are removed from the design (Fig. 11).
    kerf : float
        Width of material the tool removes along a cut path, metres (0 for processes that
        add material). The 2-D cut files offset every outline by half of it.
    sheet_thickness : float or None
        Thickness of the sheet each row is cut from, which is the row height and the
        caustic's pixel height on the wall, metres; ``None`` leaves the row height to the
        design (square pixels).
    stock_thicknesses : tuple of float
        Sheet thicknesses on offer, metres (a sheet thickness must be one of them).
    cutting_speed : float
        Speed of the tool along its path, m/s, for the time estimate (0: no estimate).
    layer_height : float
        Layer height of a printer, metres (0 for cutting processes). Row heights are
        rounded to whole layers.
    bed_size : tuple of float or None
        ``(x, y, z)`` build volume of a printer, metres; a lens wider than the bed is split
        into pieces that fit.
    segment_tolerance : float
        Shortest outline segment, metres (at most :data:`SEGMENT_TOLERANCE_MAX`, 1 µm):
        shorter ones are merged into their neighbours, and vertices are written no finer
        than it.

    Examples
    --------
    >>> from anaglyph_caustics.process import get_process
    >>> laser = get_process("laser")
    >>> round(laser.tool_radius * 1e3, 6), laser.replace(tool_radius=0.1e-3).tool_radius
    (0.15, 0.0001)
    """

    name: str = "ideal"
    tool_radius: float = 0.0
    edge_radius: float = 0.0
    min_feature: float = 0.0
    min_wall: float = 0.0
    kerf: float = 0.0
    sheet_thickness: float | None = None
    stock_thicknesses: tuple = ACRYLIC_STOCK
    cutting_speed: float = 0.0
    layer_height: float = 0.0
    bed_size: tuple | None = None
    segment_tolerance: float = SEGMENT_TOLERANCE_MAX

    def __post_init__(self):
        if self.name not in PROCESS_NAMES:
            raise InputError(
                f"fabrication process {self.name!r} is unknown; use one of "
                f"{', '.join(PROCESS_NAMES)}"
            )
        for f in ("tool_radius", "edge_radius", "min_feature", "min_wall", "kerf",
                  "layer_height"):
            object.__setattr__(self, f, _length(f.replace("_", " "), getattr(self, f),
                                                upper=0.01))
        stock = tuple(_length("stock thickness", float(t), zero_ok=False, upper=0.1)
                      for t in self.stock_thicknesses)
        if not stock:
            raise InputError("give at least one stock sheet thickness")
        object.__setattr__(self, "stock_thicknesses", tuple(sorted(set(stock))))
        if self.sheet_thickness is not None:
            t = _length("sheet thickness", self.sheet_thickness, zero_ok=False, upper=0.1)
            if self.name in ("laser", "mill") and not any(
                    abs(t - s) <= 1e-9 for s in self.stock_thicknesses):
                have = ", ".join(f"{s * 1e3:g}" for s in self.stock_thicknesses)
                raise InputError(
                    f"sheet thickness {t * 1e3:g} mm is not a stock thickness ({have} mm); "
                    "pick one of them or give --stock-mm with the sheets you have"
                )
            object.__setattr__(self, "sheet_thickness", t)
        v = self.cutting_speed
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                math.isfinite(v) and 0 <= v <= 10.0):
            raise InputError(f"cutting speed must be 0 to 10 000 mm/s, got {v!r} m/s")
        object.__setattr__(self, "cutting_speed", float(v))
        if self.bed_size is not None:
            bed = tuple(_length("bed size", float(b), zero_ok=False, upper=5.0)
                        for b in self.bed_size)
            if len(bed) != 3:
                raise InputError(f"bed size needs three lengths (x, y, z), got {self.bed_size!r}")
            object.__setattr__(self, "bed_size", bed)
        tol = _length("segment tolerance", self.segment_tolerance, zero_ok=False, upper=0.01)
        if tol > SEGMENT_TOLERANCE_MAX * (1 + 1e-12):
            raise InputError(
                f"segment tolerance {tol * 1e6:g} µm is above 1 µm; give at most 0.001 mm"
            )
        object.__setattr__(self, "segment_tolerance", tol)
        if self.min_feature < 2 * self.edge_radius * (1 - 1e-12) and self.edge_radius > 0:
            raise InputError(
                f"minimum feature {self.min_feature * 1e3:g} mm is narrower than the rounded "
                f"edge's diameter {2 * self.edge_radius * 1e3:g} mm; raise it or lower the "
                "edge radius"
            )

    @property
    def is_ideal(self) -> bool:
        """True when no tool shapes the outline (no radius, no edge rounding)."""
        return self.tool_radius == 0 and self.edge_radius == 0

    def replace(self, **changes: object) -> "FabricationProcess":
        """Return a copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """JSON-ready description, lengths in metres."""
        return {
            "name": self.name,
            "tool_radius_m": self.tool_radius,
            "edge_radius_m": self.edge_radius,
            "min_feature_m": self.min_feature,
            "min_wall_m": self.min_wall,
            "kerf_m": self.kerf,
            "sheet_thickness_m": self.sheet_thickness,
            "stock_thicknesses_m": list(self.stock_thicknesses),
            "cutting_speed_m_s": self.cutting_speed,
            "layer_height_m": self.layer_height,
            "bed_size_m": None if self.bed_size is None else list(self.bed_size),
            "segment_tolerance_m": self.segment_tolerance,
        }

    @classmethod
    def from_dict(cls, d: dict) -> "FabricationProcess":
        """Inverse of :meth:`to_dict`."""
        if not isinstance(d, dict):
            raise InputError("the fabrication process must be a JSON object; design again")
        try:
            bed = d.get("bed_size_m")
            return cls(
                name=d["name"],
                tool_radius=d["tool_radius_m"],
                edge_radius=d["edge_radius_m"],
                min_feature=d["min_feature_m"],
                min_wall=d["min_wall_m"],
                kerf=d["kerf_m"],
                sheet_thickness=d.get("sheet_thickness_m"),
                stock_thicknesses=tuple(d.get("stock_thicknesses_m", ACRYLIC_STOCK)),
                cutting_speed=d.get("cutting_speed_m_s", 0.0),
                layer_height=d.get("layer_height_m", 0.0),
                bed_size=None if bed is None else tuple(bed),
                segment_tolerance=d.get("segment_tolerance_m", SEGMENT_TOLERANCE_MAX),
            )
        except KeyError as exc:
            raise InputError(f"the fabrication process lacks {exc}; design the lens again") from exc


#: The presets, by name (see the module notes for where each number comes from).
PROCESSES = {
    "laser": dict(tool_radius=0.15e-3, edge_radius=0.05e-3, min_feature=0.15e-3,
                  min_wall=0.3e-3, kerf=0.3e-3, sheet_thickness=4e-3, cutting_speed=5e-3),
    "mill": dict(tool_radius=0.5e-3, edge_radius=0.0, min_feature=0.5e-3, min_wall=0.5e-3,
                 kerf=1.0e-3, sheet_thickness=4e-3, cutting_speed=10e-3),
    "print": dict(tool_radius=0.2e-3, edge_radius=0.2e-3, min_feature=0.4e-3,
                  min_wall=0.8e-3, kerf=0.0, sheet_thickness=None, cutting_speed=0.0,
                  layer_height=0.1e-3, bed_size=(0.25, 0.21, 0.22)),
    "ideal": dict(),
}
PROCESS_NAMES = tuple(PROCESSES)


def get_process(name="ideal", **overrides) -> FabricationProcess:
    """Return a preset process with some fields overridden.

    Parameters
    ----------
    name : str or FabricationProcess
        A preset name from :data:`PROCESSES`, or a process (returned with the overrides).
    **overrides
        Fields of :class:`FabricationProcess`; ``None`` values are ignored (the preset's
        value stays), so a command line can pass every option through.

    Returns
    -------
    FabricationProcess

    Examples
    --------
    >>> p = get_process("laser", sheet_thickness=3e-3)
    >>> p.tool_radius, p.sheet_thickness
    (0.00015, 0.003)
    """
    if isinstance(name, FabricationProcess):
        base = name
    else:
        if name not in PROCESSES:
            raise InputError(
                f"fabrication process {name!r} is unknown; use one of {', '.join(PROCESS_NAMES)}"
            )
        base = FabricationProcess(name=name, **PROCESSES[name])
    changes = {k: v for k, v in overrides.items() if v is not None}
    unknown = set(changes) - {f.name for f in dataclasses.fields(FabricationProcess)}
    if unknown:
        raise InputError(f"unknown process setting(s) {sorted(unknown)}")
    return base.replace(**changes) if changes else base
