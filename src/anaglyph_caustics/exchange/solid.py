"""The triangle mesh of a solid as the fabrication path holds it: two arrays, nothing else.

Building, checking, putting on the grid and writing the solid (:mod:`.mesh`, :mod:`.grid`,
:mod:`.pieces`, :mod:`.mesh_io`) need only its corners and triangles, so they pass a
:class:`SolidMesh` and the files are written without importing trimesh (about half a
second of start-up). :meth:`SolidMesh.to_trimesh` gives the ``trimesh.Trimesh`` of the
same arrays to a caller that wants trimesh's analysis (``Lens.solid``, the tests).
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["SolidMesh"]


@dataclasses.dataclass(frozen=True, eq=False)
class SolidMesh:
    """Corners and triangles of a closed triangle mesh.

    The arrays are taken as they are when they already have the dtype (no copy): whoever
    builds a :class:`SolidMesh` hands them over.

    Parameters
    ----------
    vertices : ndarray of shape (V, 3), float64
        Corners ``(x, y, z)``, C-contiguous; metres unless the builder says otherwise.
    faces : ndarray of shape (F, 3), int64
        Corner indices of every triangle, C-contiguous, counter-clockwise seen from
        outside.
    """

    vertices: np.ndarray
    faces: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "vertices", np.ascontiguousarray(self.vertices,
                                                                  dtype=np.float64))
        object.__setattr__(self, "faces", np.ascontiguousarray(self.faces, dtype=np.int64))

    def to_trimesh(self):
        """Return the ``trimesh.Trimesh`` of these arrays (not processed, not validated).

        Returns
        -------
        trimesh.Trimesh
            Same vertices (V, 3) and faces (F, 3); trimesh may share the arrays.
        """
        import trimesh

        return trimesh.Trimesh(vertices=self.vertices, faces=self.faces, process=False,
                               validate=False)
