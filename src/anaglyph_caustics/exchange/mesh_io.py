"""Writers for the lens solid: binary STL, 3MF, binary PLY and OBJ (millimetres).

Pure functions ``export_*(mesh) -> bytes`` on a mesh whose vertices are in metres (a
:class:`.solid.SolidMesh`, or anything with ``vertices`` and ``faces`` such as a
``trimesh.Trimesh``); every writer converts to millimetres, the unit all four files use.
They are written with numpy rather than trimesh's exporters, for speed and for
bit-identical output (the 3MF zip has fixed time stamps).

* STL: binary, 80-byte header, float32 normals and corners (float32 keeps ~15 nm at the
  lens's 200 mm distance from the screen plane); each normal is computed from the corners
  as stored in float32, as a reader recomputes it.
* 3MF: core specification 1.x, ``unit="millimeter"``, one object of type "model",
  coordinates with 9 decimals (1 pm).
* PLY: ``binary_little_endian 1.0``, float64 x y z (the solid's exact coordinates),
  uchar-count int32 faces.
* OBJ: ``v x y z`` with 9 decimals (1 pm) and ``f i j k`` (1-based), one object "lens";
  no normals -- renderers must use flat face normals (Mitsuba: ``face_normals=True``).
"""

from __future__ import annotations

import io
import itertools
import os
import struct
import zipfile
import zlib
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .._kernels import numfmt as _kn
from ..errors import GeometryError

__all__ = ["export_stl", "export_3mf", "export_ply", "export_obj", "MESH_WRITERS", "MESH_PARTS"]

_HEADER = b"anaglyph-caustics lens solid, millimetres"
#: Triangles (or vertices) per piece of a file as it is made: a piece of binary STL is
#: then 13 MB, of OBJ or 3MF text 10-15 MB. The files' bytes do not depend on it.
CHUNK_ROWS = 1 << 18


def _metres(mesh):
    """Return the mesh's vertices (metres, float64) and faces (int64), copied only if needed.

    The writers convert to millimetres a piece at a time (``v[i:j] * 1e3``, the same
    numbers as converting all at once), so that no writer holds a second copy of the
    vertices.
    """
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def export_stl(mesh) -> bytes:
    """Binary STL of the solid, millimetres.

    Parameters
    ----------
    mesh : SolidMesh or trimesh.Trimesh
        Vertices (V, 3) in metres, faces (F, 3) with outward orientation.

    Returns
    -------
    bytes
    """
    return b"".join(stl_parts(mesh))


def stl_parts(mesh):
    """:func:`export_stl` as bytes-like pieces, made one after the other (a generator).

    The records are built :data:`CHUNK_ROWS` triangles at a time, so a writer that
    writes every piece before asking for the next holds one piece in memory.
    """
    v, f = _metres(mesh)
    head = _HEADER.ljust(80, b" ")
    yield head
    yield np.uint32(len(f)).tobytes()
    # the corners in millimetres as stored (float32), so that the normal is the one a
    # reader that recomputes it (admesh, slicers) finds, even on slim triangles
    # (multiplied in float64 and rounded into the float32 table, without a float64 copy)
    v32 = np.empty(v.shape, dtype=np.float32)
    np.multiply(v, 1e3, out=v32, casting="same_kind")
    for i in range(0, len(f), CHUNK_ROWS):
        yield _kn.stl_records_f32(v32, np.ascontiguousarray(f[i:i + CHUNK_ROWS]))


def export_ply(mesh) -> bytes:
    """Binary little-endian PLY of the solid, millimetres.

    Parameters
    ----------
    mesh : SolidMesh or trimesh.Trimesh

    Returns
    -------
    bytes
    """
    return b"".join(ply_parts(mesh))


def ply_parts(mesh):
    """:func:`export_ply` as bytes-like pieces (a generator, as :func:`stl_parts`)."""
    v, f = _metres(mesh)
    head = (
        "ply\nformat binary_little_endian 1.0\n"
        "comment anaglyph-caustics lens solid, units: millimetres\n"
        f"element vertex {len(v)}\nproperty double x\nproperty double y\nproperty double z\n"
        f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode("ascii")
    yield head
    for i in range(0, len(v), CHUNK_ROWS):
        yield np.ascontiguousarray(v[i:i + CHUNK_ROWS] * 1e3, dtype="<f8")
    for i in range(0, len(f), CHUNK_ROWS):
        fi = f[i:i + CHUNK_ROWS]
        fr = np.zeros(len(fi), dtype=[("n", "u1"), ("i", "<i4", 3)])
        fr["n"] = 3
        fr["i"] = fi
        yield fr


#: Decimals of the coordinates in OBJ and 3MF (millimetres): 9, i.e. 1 pm.
_DECIMALS = 9


def _format_rows(pieces, values, decimals=0):
    """Text lines ``pieces[0] v0 pieces[1] v1 ... pieces[k]`` for every row of ``values``.

    Parameters
    ----------
    pieces : sequence of k + 1 str
        Literal ASCII text around the k numbers of a row (the last one ends the line).
    values : ndarray of shape (N, k)
        Integers (``decimals = 0``) or floats, written in fixed point with ``decimals``
        digits after the point: ``round(value * 10**decimals)`` (half to even) with the
        point inserted, so the text is exact to half a unit in the last digit.
    decimals : int

    Returns
    -------
    ndarray of shape (B,), uint8
        The ASCII text (bytes-like: ``b"".join`` takes it without a copy).
    """
    if len(values) == 0:
        return np.zeros(0, dtype=np.uint8)
    if decimals:
        scaled = np.rint(np.asarray(values, dtype=np.float64) * 10.0**decimals)
        if not np.all(np.abs(scaled) < 2.0**62):
            raise GeometryError("a coordinate is too large for fixed-point text (over 4e6 m)")
        ints = scaled.astype(np.int64)
    else:
        ints = np.ascontiguousarray(values, dtype=np.int64)
    enc = [p.encode("ascii") for p in pieces]
    lit = np.frombuffer(b"".join(enc), dtype=np.uint8)
    start = np.concatenate([[0], np.cumsum([len(e) for e in enc])]).astype(np.int64)
    return _kn.format_fixed(np.ascontiguousarray(ints), decimals, lit, start)


def _format_chunks(pieces, values, decimals=0, scale=None):
    """:func:`_format_rows` of ``values`` :data:`CHUNK_ROWS` rows at a time (a generator).

    The concatenation of the pieces is :func:`_format_rows` of all rows (times
    ``scale`` if given: metres to millimetres, a piece at a time).
    """
    for i in range(0, len(values), CHUNK_ROWS):
        rows = values[i:i + CHUNK_ROWS]
        yield _format_rows(pieces, rows if scale is None else rows * scale, decimals)


def fixed_text(pieces, values, decimals) -> str:
    """:func:`_format_rows` as ``str`` (for the SVG and DXF writers)."""
    return _format_rows(pieces, values, decimals).tobytes().decode("ascii")


def export_obj(mesh, decimals: int = 9) -> bytes:
    """Wavefront OBJ of the solid, millimetres.

    Parameters
    ----------
    mesh : SolidMesh or trimesh.Trimesh
    decimals : int
        Digits after the point of the millimetres (9, 1 pm; 3 on a 1 µm grid).

    Returns
    -------
    bytes
    """
    return b"".join(obj_parts(mesh, decimals))


def obj_parts(mesh, decimals: int = 9):
    """:func:`export_obj` as bytes-like pieces (a generator, as :func:`stl_parts`).

    ``decimals``: digits after the point of the millimetre coordinates (default 9, 1 pm;
    3 for corners on a 1 µm grid, see :mod:`.grid`).
    """
    v, f = _metres(mesh)
    head = (
        "# anaglyph-caustics lens solid, units: millimetres\n"
        f"# {len(v)} vertices, {len(f)} triangles\no lens\n"
    ).encode("ascii")
    yield head
    yield from _format_chunks(("v ", " ", " ", "\n"), v, decimals, 1e3)
    for i in range(0, len(f), CHUNK_ROWS):
        yield _format_rows(("f ", " ", " ", "\n"), f[i:i + CHUNK_ROWS] + 1)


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


def export_3mf(mesh, decimals: int = 9) -> bytes:
    """3MF package of the solid (unit millimetre), deterministic bytes.

    Parameters
    ----------
    mesh : SolidMesh or trimesh.Trimesh
    decimals : int
        Digits after the point of the millimetres (9, 1 pm; 3 on a 1 µm grid).

    Returns
    -------
    bytes
    """
    return b"".join(threemf_parts(mesh, decimals))


def threemf_parts(mesh, decimals: int = 9) -> list:
    """:func:`export_3mf` as a list of bytes-like pieces (``decimals`` as :func:`obj_parts`).

    The model's XML is made :data:`CHUNK_ROWS` rows at a time and deflated as it is
    made, so that only the deflated package is held in memory.
    """
    v, f = _metres(mesh)
    model = itertools.chain(
        [b'<?xml version="1.0" encoding="UTF-8"?>\n'
         b'<model unit="millimeter" xml:lang="en-US" '
         b'xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02">\n'
         b'<metadata name="Title">anaglyph-caustics lens</metadata>\n'
         b'<resources>\n<object id="1" type="model" name="lens">\n<mesh>\n<vertices>\n'],
        _format_chunks(('<vertex x="', '" y="', '" z="', '"/>\n'), v, decimals, 1e3),
        [b"</vertices>\n<triangles>\n"],
        _format_chunks(('<triangle v1="', '" v2="', '" v3="', '"/>\n'), f),
        [b"</triangles>\n</mesh>\n</object>\n</resources>\n"
         b'<build>\n<item objectid="1"/>\n</build>\n</model>\n'],
    )
    members = [
        ("[Content_Types].xml", [_CONTENT_TYPES.encode("utf-8")]),
        ("_rels/.rels", [_RELS.encode("utf-8")]),
        ("3D/3dmodel.model", model),
    ]
    # the most text the model can have: at most 21 + decimals characters a number
    bound = 1024 + len(v) * (40 + 3 * (21 + decimals)) + len(f) * (40 + 3 * 21)
    if bound >= 0xFFFFFFFF:  # pragma: no cover - a model of over 4 GiB needs ZIP64
        return _zip_deflated_zip64([(n, [b"".join(p)]) for n, p in members])
    return _zip_streamed(members)


#: Deflate level of the 3MF package: 1, the fastest (the XML is very repetitive, so
#: level 1 already shrinks it about 6x; higher levels gain ~10 % for 2-3x the time).
ZIP_LEVEL = 1
#: Zip members are deflated in independent pieces of this many bytes, joined into one
#: deflate stream (as pigz does): the 3MF model piece by piece as its XML is made (its
#: writer runs beside the other mesh writers), ``lens.npz`` in parallel threads. The
#: piece size is fixed, so the bytes do not depend on the number of threads.
ZIP_CHUNK = 1 << 24


def _deflate_backend():
    """``isal.isal_zlib`` when installed (3-6x faster than zlib at level 1), else zlib."""
    try:
        from isal import isal_zlib

        return isal_zlib
    except ImportError:  # pragma: no cover - depends on the environment
        return zlib


def _deflate(parts) -> list:
    """Raw deflate stream of the concatenated ``parts``: pieces deflated in threads.

    Every part is cut into pieces of at most :data:`ZIP_CHUNK` bytes; every piece but
    the last ends with a sync flush (byte-aligned, no final block), the last with the
    final block, so the concatenation of the returned pieces is one valid deflate
    stream.
    """
    zl = _deflate_backend()
    pieces = []
    for part in parts:
        view = memoryview(part).cast("B")
        pieces += [view[i:i + ZIP_CHUNK] for i in range(0, len(view), ZIP_CHUNK)]
    if not pieces:
        pieces = [memoryview(b"")]

    def one(k):
        c = zl.compressobj(ZIP_LEVEL, zl.DEFLATED, -15)
        out = c.compress(pieces[k])
        return out + c.flush(zl.Z_FINISH if k == len(pieces) - 1 else zl.Z_SYNC_FLUSH)

    if len(pieces) == 1:
        return [one(0)]
    with ThreadPoolExecutor(max_workers=min(len(pieces), os.cpu_count() or 1)) as ex:
        return list(ex.map(one, range(len(pieces))))


def _zip_deflated(members) -> list:
    """Pack ``(name, [bytes-like, ...])`` members into a ZIP archive, dated 1980-01-01.

    Returns the archive as a list of bytes-like pieces; the members are deflated.

    Written by hand (the layout of APPNOTE 4.3.7 / 4.3.12 / 4.3.16) because zipfile
    cannot take a stream deflated in parallel pieces; members of 4 GiB or more go through
    zipfile (ZIP64) instead.
    """
    sizes = [sum(memoryview(p).nbytes for p in parts) for _, parts in members]
    if any(n >= 0xFFFFFFFF for n in sizes):
        return _zip_deflated_zip64(members)
    pieces, offset = _zip_layout(
        (name, _deflate(parts), _crc32(parts), size)
        for (name, parts), size in zip(members, sizes, strict=True))
    if offset >= 0xFFFFFFFF:  # pragma: no cover - a > 4 GiB package
        return _zip_deflated_zip64(members)
    return pieces


def _crc32(parts) -> int:
    """CRC-32 of the concatenated bytes-like ``parts``."""
    crc = 0
    for p in parts:
        crc = zlib.crc32(p, crc)
    return crc


def _zip_layout(entries):
    """Lay deflated members out as a ZIP archive dated 1980-01-01: its pieces and size.

    ``entries`` yields ``(name, deflated pieces, crc32, uncompressed size)`` per member
    (the layout of APPNOTE 4.3.7 / 4.3.12 / 4.3.16); returns ``(pieces, offset)``, where
    ``offset`` is where the central directory starts.
    """
    dos_time, dos_date = 0, (0 << 9) | (1 << 5) | 1  # 1980-01-01 00:00:00
    local, central, offset, count = [], [], 0, 0
    for name, comp, crc, size in entries:
        fname = name.encode("ascii")
        n_comp = sum(len(c) for c in comp)
        head = struct.pack("<4sHHHHHIIIHH", b"PK\x03\x04", 20, 0, 8, dos_time, dos_date,
                           crc, n_comp, size, len(fname), 0) + fname
        central.append(struct.pack("<4sHHHHHHIIIHHHHHII", b"PK\x01\x02", (3 << 8) | 20, 20,
                                   0, 8, dos_time, dos_date, crc, n_comp, size,
                                   len(fname), 0, 0, 0, 0, 0o644 << 16, offset) + fname)
        local += [head, *comp]
        offset += len(head) + n_comp
        count += 1
    cd = b"".join(central)
    end = struct.pack("<4sHHHHIIH", b"PK\x05\x06", 0, 0, count, count, len(cd), offset, 0)
    return [*local, cd, end], offset


def _deflate_stream(parts):
    """Deflate the concatenation of ``parts`` (any iterable) as it comes.

    The stream :func:`_deflate` makes of the concatenation as one part: pieces of
    :data:`ZIP_CHUNK` bytes of the input, each deflated on its own and sync-flushed, the
    last one finished, so the bytes do not depend on how the input is cut into parts.
    Only one piece of input is held at a time.

    Returns
    -------
    (list of bytes, int, int)
        The deflated pieces, the CRC-32 and the size of the input.
    """
    zl = _deflate_backend()

    def one(piece, final):
        c = zl.compressobj(ZIP_LEVEL, zl.DEFLATED, -15)
        return c.compress(piece) + c.flush(zl.Z_FINISH if final else zl.Z_SYNC_FLUSH)

    # the input is gathered as views (no copy) until a piece is full; a piece is joined
    # once (one copy), the rest of the last view carried over as a view
    out, views, n_buf, pending, crc, size = [], [], 0, None, 0, 0
    for part in parts:
        view = memoryview(part).cast("B")
        crc = zlib.crc32(view, crc)
        size += view.nbytes
        while view.nbytes:
            take = min(view.nbytes, ZIP_CHUNK - n_buf)
            views.append(view[:take])
            n_buf += take
            view = view[take:]
            if n_buf == ZIP_CHUNK:
                if pending is not None:
                    out.append(one(pending, False))
                pending = b"".join(views)
                views, n_buf = [], 0
    if n_buf:
        if pending is not None:
            out.append(one(pending, False))
        pending = b"".join(views)
    out.append(one(pending if pending is not None else b"", True))
    return out, crc, size


def _zip_streamed(members) -> list:
    """:func:`_zip_deflated` of members whose parts are made one after the other.

    Every member's parts (any iterable, e.g. a generator) are deflated as they come
    (:func:`_deflate_stream`), so that only the deflated archive is held in memory; the
    layout is :func:`_zip_deflated`'s. Members must stay below 4 GiB.
    """

    def entries():
        for name, parts in members:
            comp, crc, size = _deflate_stream(parts)
            if size >= 0xFFFFFFFF:  # pragma: no cover - guarded by the callers
                raise GeometryError(f"{name} is 4 GiB or more; ZIP64 is needed")
            yield name, comp, crc, size

    return _zip_layout(entries())[0]


def _zip_deflated_zip64(members):
    """Pack the members with zipfile (ZIP64), the path of :func:`_zip_deflated` past 4 GiB."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", allowZip64=True) as z:
        for name, parts in members:
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            z.writestr(info, b"".join(parts), compresslevel=ZIP_LEVEL)
    return [buf.getvalue()]


#: Format name → (file name, function returning the file as bytes-like pieces).
MESH_PARTS = {
    "stl": ("lens.stl", stl_parts),
    "3mf": ("lens.3mf", threemf_parts),
    "ply": ("lens.ply", ply_parts),
    "obj": ("lens.obj", obj_parts),
}

#: Format name → (file name, writer).
MESH_WRITERS = {
    "stl": ("lens.stl", export_stl),
    "3mf": ("lens.3mf", export_3mf),
    "ply": ("lens.ply", export_ply),
    "obj": ("lens.obj", export_obj),
}
