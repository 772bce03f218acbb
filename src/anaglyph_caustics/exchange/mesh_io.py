"""Writers for the lens solid: binary STL, 3MF, binary PLY and OBJ (millimetres).

Pure functions ``export_*(mesh) -> bytes`` on a :class:`trimesh.Trimesh` whose vertices
are in metres; every writer converts to millimetres, the unit all four files use. They
are written with numpy rather than trimesh's exporters, for speed and for bit-identical
output (the 3MF zip has fixed time stamps).

* STL: binary, 80-byte header, float32 normals and corners (float32 keeps ~15 nm at the
  lens's 200 mm distance from the screen plane).
* 3MF: core specification 1.x, ``unit="millimeter"``, one object of type "model",
  coordinates with 9 decimals (1 pm).
* PLY: ``binary_little_endian 1.0``, float64 x y z (the solid's exact coordinates),
  uchar-count int32 faces.
* OBJ: ``v x y z`` with 9 decimals (1 pm) and ``f i j k`` (1-based), one object "lens";
  no normals -- renderers must use flat face normals (Mitsuba: ``face_normals=True``).
"""

from __future__ import annotations

import io
import zipfile

import numpy as np

__all__ = ["export_stl", "export_3mf", "export_ply", "export_obj", "MESH_WRITERS"]

_HEADER = b"anaglyph-caustics lens solid, millimetres"


def _mm(mesh):
    return np.asarray(mesh.vertices, dtype=np.float64) * 1e3, np.asarray(mesh.faces,
                                                                          dtype=np.int64)


def export_stl(mesh) -> bytes:
    """Binary STL of the solid, millimetres.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Vertices (V, 3) in metres, faces (F, 3) with outward orientation.

    Returns
    -------
    bytes
    """
    v, f = _mm(mesh)
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, ln, out=np.zeros_like(n), where=ln > 0)
    rec = np.zeros(len(f), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["n"] = n
    rec["v"] = tri
    head = _HEADER.ljust(80, b" ")
    return head + np.uint32(len(f)).tobytes() + rec.tobytes()


def export_ply(mesh) -> bytes:
    """Binary little-endian PLY of the solid, millimetres.

    Parameters
    ----------
    mesh : trimesh.Trimesh

    Returns
    -------
    bytes
    """
    v, f = _mm(mesh)
    head = (
        "ply\nformat binary_little_endian 1.0\n"
        "comment anaglyph-caustics lens solid, units: millimetres\n"
        f"element vertex {len(v)}\nproperty double x\nproperty double y\nproperty double z\n"
        f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode("ascii")
    fr = np.zeros(len(f), dtype=[("n", "u1"), ("i", "<i4", 3)])
    fr["n"] = 3
    fr["i"] = f
    return head + v.astype("<f8").tobytes() + fr.tobytes()


def _format_rows(fmt, arr):
    """``fmt`` applied to every row of a 2-D array, one per line (fast %-formatting)."""
    if len(arr) == 0:
        return ""
    flat = arr.ravel().tolist()
    return ((fmt + "\n") * len(arr)) % tuple(flat)


def export_obj(mesh) -> bytes:
    """Wavefront OBJ of the solid, millimetres.

    Parameters
    ----------
    mesh : trimesh.Trimesh

    Returns
    -------
    bytes
    """
    v, f = _mm(mesh)
    text = (
        "# anaglyph-caustics lens solid, units: millimetres\n"
        f"# {len(v)} vertices, {len(f)} triangles\no lens\n"
        + _format_rows("v %.9f %.9f %.9f", v)
        + _format_rows("f %d %d %d", f + 1)
    )
    return text.encode("ascii")


_CONTENT_TYPES = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">'
    '<Default Extension="rels" '
    'ContentType="application/vnd.openxmlformats-package.relationships+xml"/>'
    '<Default Extension="model" '
    'ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/></Types>\n'
)
_RELS = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">'
    '<Relationship Target="/3D/3dmodel.model" Id="rel0" '
    'Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/></Relationships>\n'
)


def export_3mf(mesh) -> bytes:
    """3MF package of the solid (unit millimetre), deterministic bytes.

    Parameters
    ----------
    mesh : trimesh.Trimesh

    Returns
    -------
    bytes
    """
    v, f = _mm(mesh)
    model = (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<model unit="millimeter" xml:lang="en-US" '
        'xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02">\n'
        '<metadata name="Title">anaglyph-caustics lens</metadata>\n'
        '<resources>\n<object id="1" type="model" name="lens">\n<mesh>\n<vertices>\n'
        + _format_rows('<vertex x="%.9f" y="%.9f" z="%.9f"/>', v)
        + "</vertices>\n<triangles>\n"
        + _format_rows('<triangle v1="%d" v2="%d" v3="%d"/>', f)
        + "</triangles>\n</mesh>\n</object>\n</resources>\n"
        '<build>\n<item objectid="1"/>\n</build>\n</model>\n'
    )
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name, data, method in (
            ("[Content_Types].xml", _CONTENT_TYPES, zipfile.ZIP_DEFLATED),
            ("_rels/.rels", _RELS, zipfile.ZIP_DEFLATED),
            ("3D/3dmodel.model", model, zipfile.ZIP_DEFLATED),
        ):
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = method
            info.external_attr = 0o644 << 16
            z.writestr(info, data.encode("utf-8"), compresslevel=1)
    return buf.getvalue()


#: Format name → (file name, writer).
MESH_WRITERS = {
    "stl": ("lens.stl", export_stl),
    "3mf": ("lens.3mf", export_3mf),
    "ply": ("lens.ply", export_ply),
    "obj": ("lens.obj", export_obj),
}
