"""Row outlines: the lens as a stack of 2-D profiles extruded along y (paper §4, Fig. 3).

Every row of the lens is a simple polygon in the x-z plane (metres, screen at z = 0),
extruded over ``[y_min, y_max]``. Its top is flat (light enters it perpendicularly); its
bottom carries the prism facets, vertical segments and the light-blocking zigzag fill.
The tracer, the exporters and ``lens.json`` all read this structure.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "RowProfile",
    "LensGeometry",
    "SEG_TOP",
    "SEG_FACET",
    "SEG_VERTICAL",
    "SEG_ZIGZAG",
    "SEG_SIDE",
    "SEG_OTHER",
    "SEGMENT_KIND_NAMES",
]

#: Segment kinds of a row outline.
SEG_TOP = 0  # the flat top where light enters
SEG_FACET = 1  # a prism facet (or one planar piece of a curved prism) that serves a pixel
SEG_VERTICAL = 2  # a vertical step between prisms aligned to z_h (Fig. 10a/b)
SEG_ZIGZAG = 3  # a tooth flank of the 45° light-blocking fill
SEG_SIDE = 4  # the left or right end of the row
SEG_OTHER = 5  # any other bottom segment (e.g. a flat stretch kept for strength)
SEGMENT_KIND_NAMES = {
    SEG_TOP: "top",
    SEG_FACET: "facet",
    SEG_VERTICAL: "vertical",
    SEG_ZIGZAG: "zigzag",
    SEG_SIDE: "side",
    SEG_OTHER: "other",
}


@dataclass(frozen=True)
class RowProfile:
    """The outline of one lens row.

    Attributes
    ----------
    row : int
        Image row index (0 = top row of the image).
    vertices : ndarray of shape (N, 2)
        ``(x, z)`` of the polygon's corners, metres, counter-clockwise seen from +y
        (x to the right, z up), not closed (the last vertex connects to the first).
    segment_kind : ndarray of shape (N,), int8
        Kind of segment ``i`` from ``vertices[i]`` to ``vertices[(i + 1) % N]``
        (``SEG_*`` constants).
    segment_pixel : ndarray of shape (N,), int32
        For facet segments, the image column of the pixel they serve; -1 otherwise.
    y_min, y_max : float
        Extent of the row's extrusion, metres.
    """

    row: int
    vertices: np.ndarray
    segment_kind: np.ndarray
    segment_pixel: np.ndarray
    y_min: float
    y_max: float

    @property
    def area(self) -> float:
        """Signed area of the outline (positive for counter-clockwise), m²."""
        x, z = self.vertices[:, 0], self.vertices[:, 1]
        return 0.5 * float(np.dot(x, np.roll(z, -1)) - np.dot(np.roll(x, -1), z))

    @property
    def height(self) -> float:
        """Extrusion length y_max - y_min, metres."""
        return self.y_max - self.y_min


@dataclass(frozen=True)
class LensGeometry:
    """All rows of a lens, plus summary numbers.

    Attributes
    ----------
    rows : tuple of RowProfile
        One per image row that has at least one prism (rows without any prism still get
        a plain block so that the stack stays whole).
    z_top : float
        Height of the flat top above the screen, metres.
    parameters : dict
        The geometry parameters used (JSON-ready).
    reports : dict
        Measured properties: subdivision disparity error, smallest feature, thickness...
    """

    rows: tuple
    z_top: float
    parameters: dict = field(default_factory=dict)
    reports: dict = field(default_factory=dict)

    def flat_arrays(self):
        """Concatenated outlines for numba kernels.

        Returns
        -------
        vertices : ndarray of shape (M, 2)
        kind : ndarray of shape (M,), int8
        pixel : ndarray of shape (M,), int32
        start : ndarray of shape (R + 1,), int64
            Row ``k`` owns ``vertices[start[k]:start[k + 1]]``.
        row_index : ndarray of shape (R,), int32
            The image row of each outline.
        y_range : ndarray of shape (R, 2)
        """
        verts = np.concatenate([r.vertices for r in self.rows]).astype(np.float64)
        kind = np.concatenate([r.segment_kind for r in self.rows]).astype(np.int8)
        pix = np.concatenate([r.segment_pixel for r in self.rows]).astype(np.int32)
        counts = np.array([len(r.vertices) for r in self.rows], dtype=np.int64)
        start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        row_index = np.array([r.row for r in self.rows], dtype=np.int32)
        y_range = np.array([[r.y_min, r.y_max] for r in self.rows], dtype=np.float64)
        return verts, kind, pix, start, row_index, y_range
