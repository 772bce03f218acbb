"""A 3-D model as input: a shaded intensity image and a depth map from one camera.

The paper's own examples are rendered scenes (dragon, sponza, teddy). :func:`render_scene`
makes the two input images of a design from a triangle mesh by ray casting (trimesh's
ray queries, on Intel Embree through ``embreex``):

* **intensity**: Lambertian shading, ``I = albedo (ambient + (1 - ambient) max(0, n·l)
  V)``, with the face normal n turned towards the camera, the unit vector l towards a
  distant light and V = 0 where a shadow ray towards the light hits the model (cast
  shadows), 1 elsewhere; averaged over 2 × 2 rays per pixel (anti-aliasing). The albedo
  is the luminance of the model's face or vertex colours, or 0.8 without colours.
  Pixels whose rays miss the model are black (no prism).
* **depth**: the distance along the camera's optical axis to the first hit, in the
  model's units, of the ray through the pixel centre (no blending across depth edges);
  stereo disparity is proportional to its inverse, which is how
  :func:`anaglyph_caustics.targets.physical_targets` reads a depth cue. An edge pixel
  whose centre ray misses takes the farther of its row neighbours' depths; pixels that
  no ray hits take the farthest depth seen.

Model files: OBJ, PLY, STL, OFF, GLB/glTF (every mesh of a glTF scene, in its scene
placement). A built-in scene (:data:`BUILTIN_SCENES`, made in code: boxes, spheres and a
torus on a floor) needs no download. Axes: y is up (the glTF and OBJ convention), the
default camera looks from +z towards the model.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError

__all__ = [
    "Camera",
    "SceneParameters",
    "SceneRender",
    "BUILTIN_SCENES",
    "MODEL_EXTENSIONS",
    "builtin_scene",
    "load_model",
    "render_scene",
]

MODEL_EXTENSIONS = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf")

#: Built-in scenes: name → description.
BUILTIN_SCENES = {
    "shapes": "two boxes, two spheres and a torus on a floor, 2 m deep (made in code)",
}


@dataclass(frozen=True)
class Camera:
    """A pinhole camera orbiting the model (or placed explicitly).

    Parameters
    ----------
    azimuth : float
        Angle about the up axis (y) from the +z axis towards +x, radians (default 0:
        looking from the front).
    elevation : float
        Angle above the horizontal plane, radians (default 30°).
    fov : float
        Horizontal field of view, radians (default 50°).
    distance : float or None
        Distance from the target, model units; ``None`` frames the model's bounding
        sphere in the field of view.
    target : tuple of 3 float or None
        Point looked at; ``None``: the centre of the model's bounding box.
    position : tuple of 3 float or None
        Explicit camera position; overrides azimuth, elevation and distance.

    Examples
    --------
    >>> import math
    >>> from anaglyph_caustics import Camera
    >>> cam = Camera(elevation=math.radians(20.0))
    >>> round(math.degrees(cam.elevation), 6), round(math.degrees(cam.fov), 6)
    (20.0, 50.0)
    """

    azimuth: float = 0.0
    elevation: float = math.radians(30.0)
    fov: float = math.radians(50.0)
    distance: float | None = None
    target: tuple | None = None
    position: tuple | None = None

    def __post_init__(self):
        if not (0 < self.fov < math.radians(170)):
            raise InputError(
                f"camera field of view {math.degrees(self.fov):.1f}° must lie between 0° and 170°"
            )
        if not abs(self.elevation) < math.radians(89.9):
            raise InputError("camera elevation must lie strictly between -90° and 90°")
        if self.distance is not None and not (math.isfinite(self.distance) and self.distance > 0):
            raise InputError(f"camera distance must be a positive number, got {self.distance}")
        for name in ("target", "position"):
            v = getattr(self, name)
            if v is not None and (len(v) != 3 or not all(math.isfinite(float(x)) for x in v)):
                raise InputError(f"camera {name} must be three finite numbers x, y, z")

    def to_dict(self) -> dict:
        """JSON-ready copy (radians, model units)."""
        d = asdict(self)
        for k in ("target", "position"):
            if d[k] is not None:
                d[k] = [float(x) for x in d[k]]
        return d


@dataclass(frozen=True)
class SceneParameters:
    """Render settings.

    Parameters
    ----------
    light_azimuth, light_elevation : float
        Direction towards the distant light, radians, in the camera's frame: azimuth
        from the viewing direction's back towards the right, elevation above the
        camera's horizon (defaults -35° and 45°: from the upper left, behind the viewer).
    ambient : float
        Fraction of light that reaches every surface (default 0.15), so shadows are not
        black (a black pixel gets no prism).
    shadows : bool
        Cast shadow rays (default on).
    aspect : float
        Image height / width (default 0.75).
    supersample : int
        Rays per pixel side for the intensity (default 2).

    Examples
    --------
    >>> from anaglyph_caustics import SceneParameters
    >>> SceneParameters(ambient=0.3).ambient
    0.3
    """

    light_azimuth: float = math.radians(-35.0)
    light_elevation: float = math.radians(45.0)
    ambient: float = 0.15
    shadows: bool = True
    aspect: float = 0.75
    supersample: int = 2

    def __post_init__(self):
        if not 0.0 <= self.ambient < 1.0:
            raise InputError(f"ambient light must lie in [0, 1), got {self.ambient}")
        if not 0.1 <= self.aspect <= 10:
            raise InputError(
                f"image aspect (height/width) must lie in [0.1, 10], got {self.aspect}")
        if int(self.supersample) < 1:
            raise InputError("supersample must be at least 1")

    def to_dict(self) -> dict:
        """JSON-ready copy (radians)."""
        return asdict(self)


@dataclass(frozen=True)
class SceneRender:
    """What :func:`render_scene` made.

    Attributes
    ----------
    intensity : ndarray of shape (H, W), float64
        Shaded intensity in [0, 1]; 0 where no ray hits the model.
    depth : ndarray of shape (H, W), float64
        Depth along the optical axis, model units, > 0.
    coverage : ndarray of shape (H, W), bool
        Pixels that one of their rays hits (the others are black).
    info : dict
        JSON-ready: model, triangles, camera, light, size, depth range.
    """

    intensity: np.ndarray
    depth: np.ndarray
    coverage: np.ndarray
    info: dict = field(default_factory=dict)


# --------------------------------------------------------------------------- models


def _coloured(mesh, rgb):
    import trimesh

    mesh = mesh.copy()
    mesh.visual = trimesh.visual.ColorVisuals(mesh, face_colors=np.tile(
        np.r_[np.asarray(rgb) * 255, 255].astype(np.uint8), (len(mesh.faces), 1)))
    return mesh


def builtin_scene(name: str = "shapes", *, backdrop: bool = False):
    """Make a built-in scene in code (no download), in metres with y up.

    Parameters
    ----------
    name : str
        One of :data:`BUILTIN_SCENES`.
    backdrop : bool
        Add a room around the scene: a wider grey floor (6 m × 5 m, just below the
        chequered one) and a back wall 1.05 m behind the scene's centre, chequered in
        0.2 m tiles, so that a camera framing the objects sees a lit, textured surface in
        every pixel (the built-in example ``shapes`` of :mod:`anaglyph_caustics.examples`).

    Returns
    -------
    trimesh.Trimesh
        One mesh with face colours.
    """
    import trimesh
    from trimesh import creation
    from trimesh.transformations import rotation_matrix, translation_matrix

    if name not in BUILTIN_SCENES:
        raise InputError(f"unknown built-in scene {name!r}; use one of {', '.join(BUILTIN_SCENES)}")
    parts = []
    floor = creation.box(extents=(2.4, 0.02, 2.0), transform=translation_matrix((0, -0.01, 0)))
    parts.append(_coloured(floor, (0.55, 0.55, 0.55)))
    # a checker of darker tiles on the floor, so it carries a depth cue (paper §6.3)
    for i in range(-6, 6):
        for k in range(-5, 5):
            if (i + k) % 2 == 0:
                tile = creation.box(extents=(0.2, 0.004, 0.2),
                                    transform=translation_matrix((i * 0.2 + 0.1, 0.002,
                                                                  k * 0.2 + 0.1)))
                parts.append(_coloured(tile, (0.35, 0.35, 0.35)))
    box1 = creation.box(extents=(0.4, 0.4, 0.4),
                        transform=translation_matrix((-0.65, 0.2, -0.45))
                        @ rotation_matrix(math.radians(25), (0, 1, 0)))
    parts.append(_coloured(box1, (0.9, 0.75, 0.5)))
    box2 = creation.box(extents=(0.25, 0.7, 0.25),
                        transform=translation_matrix((0.7, 0.35, -0.6))
                        @ rotation_matrix(math.radians(-15), (0, 1, 0)))
    parts.append(_coloured(box2, (0.6, 0.7, 0.9)))
    s1 = creation.icosphere(subdivisions=4, radius=0.28)
    s1.apply_translation((0.15, 0.28, -0.25))
    parts.append(_coloured(s1, (0.95, 0.95, 0.95)))
    s2 = creation.icosphere(subdivisions=3, radius=0.14)
    s2.apply_translation((-0.35, 0.14, 0.45))
    parts.append(_coloured(s2, (0.8, 0.5, 0.5)))
    torus = creation.torus(major_radius=0.22, minor_radius=0.07, major_sections=64,
                           minor_sections=24)
    torus.apply_transform(translation_matrix((0.5, 0.07, 0.35))
                          @ rotation_matrix(math.radians(90), (1, 0, 0)))
    parts.append(_coloured(torus, (0.9, 0.85, 0.4)))
    if backdrop:
        wide = creation.box(extents=(6.0, 0.02, 5.0),
                            transform=translation_matrix((0, -0.031, 0.5)))
        parts.append(_coloured(wide, (0.5, 0.5, 0.5)))
        wall = creation.box(extents=(6.0, 3.0, 0.02), transform=translation_matrix((0, 1.5, -1.05)))
        parts.append(_coloured(wall, (0.7, 0.68, 0.62)))
        for i in range(-15, 15):
            for k in range(15):
                if (i + k) % 2 == 0:
                    tile = creation.box(extents=(0.2, 0.2, 0.004),
                                        transform=translation_matrix((i * 0.2 + 0.1, k * 0.2 + 0.1,
                                                                      -1.038)))
                    parts.append(_coloured(tile, (0.5, 0.48, 0.44)))
    return trimesh.util.concatenate(parts)


def load_model(model):
    """Read a model file, a built-in scene name or a mesh into one triangle mesh.

    Parameters
    ----------
    model : str, os.PathLike or trimesh.Trimesh
        OBJ, PLY, STL, OFF, GLB/glTF file, a name of :data:`BUILTIN_SCENES`, or a mesh.

    Returns
    -------
    mesh : trimesh.Trimesh
    name : str

    Raises
    ------
    InputError
        Unknown extension, missing or unreadable file, a file without triangles.
    """
    import trimesh

    if isinstance(model, trimesh.Trimesh):
        mesh, name = model, "mesh"
    elif isinstance(model, str) and model in BUILTIN_SCENES:
        return builtin_scene(model), f"built-in scene {model!r}"
    else:
        p = Path(os.fspath(model))
        ext = p.suffix.lower()
        if ext not in MODEL_EXTENSIONS:
            raise InputError(
                f"model {str(p)!r} has the unknown extension {ext or '(none)'!r}; give one of "
                f"{', '.join(MODEL_EXTENSIONS)} or a built-in scene ({', '.join(BUILTIN_SCENES)})"
            )
        if not p.is_file():
            raise InputError(f"model file {str(p)!r} does not exist; check the path")
        try:
            mesh = trimesh.load(str(p), force="mesh", process=False)
        except Exception as exc:  # trimesh raises many types for a corrupt file
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise InputError(
                f"model file {str(p)!r} cannot be read ({msg}); check that it is a valid "
                f"{ext} file"
            ) from None
        name = str(p.absolute())
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError(f"model {name!r} holds no triangles; give a mesh with faces")
    if not np.isfinite(mesh.vertices).all():
        raise InputError(f"model {name!r} has non-finite vertex coordinates; repair the mesh")
    return mesh, name


def _albedo(mesh) -> np.ndarray:
    """Luminance of each face's colour in [0, 1] (0.8 without colours)."""
    vis = mesh.visual
    try:
        kind = vis.kind
    except Exception:  # texture visuals without an image
        kind = None
    if kind in ("face", "vertex"):
        fc = np.asarray(vis.face_colors, dtype=np.float64)[:, :3] / 255.0
        from .inputs import luminance

        return np.clip(luminance(fc), 0.0, 1.0)
    return np.full(len(mesh.faces), 0.8)


def _basis(cam: Camera, mesh):
    lo, hi = mesh.bounds
    centre = 0.5 * (lo + hi) if cam.target is None else np.asarray(cam.target, float)
    radius = 0.5 * float(np.linalg.norm(hi - lo))
    if cam.position is not None:
        eye = np.asarray(cam.position, float)
    else:
        # frame the bounding sphere: most of it fills the image, its rim may be cut
        d = cam.distance if cam.distance is not None else 0.8 * radius / math.tan(0.5 * cam.fov)
        ce, se = math.cos(cam.elevation), math.sin(cam.elevation)
        back = np.array([ce * math.sin(cam.azimuth), se, ce * math.cos(cam.azimuth)])
        eye = centre + d * back
    fwd = centre - eye
    n = np.linalg.norm(fwd)
    if not n > 0:
        raise InputError("camera position and target coincide; move the camera")
    fwd /= n
    up = np.array([0.0, 1.0, 0.0])
    right = np.cross(fwd, up)
    if np.linalg.norm(right) < 1e-9:
        raise InputError("the camera looks straight up or down; lower its elevation")
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    return eye, fwd, right, up


def _intersector(mesh):
    try:
        from trimesh.ray.ray_pyembree import RayMeshIntersector

        return RayMeshIntersector(mesh), "Intel Embree via embreex"
    except ImportError:  # pragma: no cover - embreex is a dependency; trimesh's own caster
        from trimesh.ray.ray_triangle import RayMeshIntersector

        return RayMeshIntersector(mesh), "trimesh ray_triangle"


def render_scene(model="shapes", *, camera: Camera | None = None, width: int | None = None,
                 params: SceneParameters | None = None) -> SceneRender:
    """Render a model's shaded intensity and depth map (see the module notes).

    Parameters
    ----------
    model : str, os.PathLike or trimesh.Trimesh
        A model file, a built-in scene name, or a mesh.
    camera : Camera, optional
        Default: :class:`Camera()` (front, 30° above, framing the model).
    width : int, optional
        Image width, pixels (default 200); the height is ``aspect · width``.
    params : SceneParameters, optional
        Light, ambient, shadows, aspect.

    Returns
    -------
    SceneRender

    Raises
    ------
    InputError
        A bad model, or a camera that sees none of it.
    """
    cam = camera if camera is not None else Camera()
    p = params if params is not None else SceneParameters()
    w = 200 if width is None else int(width)
    if w < 8:
        raise InputError(f"render width must be at least 8 pixels, got {w}")
    h = max(1, int(round(p.aspect * w)))
    mesh, name = load_model(model)
    eye, fwd, right, up = _basis(cam, mesh)
    ray, engine = _intersector(mesh)
    albedo = _albedo(mesh)
    normals = np.asarray(mesh.face_normals, dtype=np.float64)
    half = math.tan(0.5 * cam.fov)
    ca, sa = math.cos(p.light_azimuth), math.sin(p.light_azimuth)
    ce, se = math.cos(p.light_elevation), math.sin(p.light_elevation)
    light = -fwd * ce * ca + right * ce * sa + up * se
    light /= np.linalg.norm(light)

    def cast(n_sub):
        hs, ws = h * n_sub, w * n_sub
        u = ((np.arange(ws) + 0.5) / ws * 2 - 1) * half
        v = (1 - (np.arange(hs) + 0.5) / hs * 2) * half * h / w
        uu, vv = np.meshgrid(u, v)
        dirs = fwd[None, :] + uu.reshape(-1, 1) * right + vv.reshape(-1, 1) * up
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        origins = np.broadcast_to(eye, dirs.shape)
        loc, idx_ray, idx_tri = ray.intersects_location(origins, dirs, multiple_hits=False)
        return (hs, ws), dirs, np.asarray(loc), np.asarray(idx_ray), np.asarray(idx_tri)

    # depth: the centre ray of each pixel
    (hh, ww), _dirs, loc, ir, _it = cast(1)
    depth = np.full(hh * ww, np.nan)
    depth[ir] = (loc - eye) @ fwd
    hit = np.isfinite(depth)
    if not hit.any():
        raise InputError(
            f"the camera sees none of the model {name!r}; point it at the model (leave the "
            "camera's target and distance out to frame it automatically)"
        )
    if (depth[hit] <= 0).any():
        raise InputError("part of the model lies behind the camera; move the camera back")
    depth = depth.reshape(hh, ww)
    centre_hit = hit.reshape(hh, ww)

    # intensity: supersampled Lambertian shading with cast shadows
    n_sub = int(p.supersample)
    (hs, ws), dirs, loc, ir, it = cast(n_sub)
    nrm = normals[it]
    facing = np.einsum("ij,ij->i", nrm, dirs[ir]) > 0
    nrm[facing] *= -1.0  # two-sided: the side the camera sees
    lam = np.clip(nrm @ light, 0.0, None)
    if p.shadows and len(ir):
        scale = float(np.linalg.norm(mesh.extents))
        start = loc + nrm * (1e-4 * scale)
        blocked = ray.intersects_any(start, np.broadcast_to(light, start.shape))
        lam = np.where(blocked, 0.0, lam)
    shade = np.zeros(hs * ws)
    shade[ir] = albedo[it] * (p.ambient + (1.0 - p.ambient) * lam)
    inten = shade.reshape(h, n_sub, w, n_sub).mean(axis=(1, 3))
    inten = np.clip(inten, 0.0, 1.0)
    sub_hit = np.zeros(hs * ws, dtype=bool)
    sub_hit[ir] = True
    coverage = centre_hit | sub_hit.reshape(h, n_sub, w, n_sub).any(axis=(1, 3))
    far = float(np.nanmax(depth))
    if not centre_hit.all():
        # an edge pixel whose centre ray misses: the farther hit depth of its row neighbours
        from .inputs import fill_invalid

        depth = fill_invalid(np.where(centre_hit, depth, 0.0), ~centre_hit, cue_kind="depth")
        depth = np.where(coverage, depth, far)
    info = {
        "model": name,
        "triangles": int(len(mesh.faces)),
        "bounds": [[float(x) for x in b] for b in mesh.bounds],
        "ray_engine": engine,
        "camera": cam.to_dict(),
        "camera_position": [float(x) for x in eye],
        "camera_forward": [float(x) for x in fwd],
        "render": p.to_dict(),
        "light_direction_world": [float(x) for x in light],
        "size": [h, w],
        "coverage": float(coverage.mean()),
        "depth_range": [float(depth[coverage].min()), float(depth[coverage].max())],
        "cue_unit": "depth along the optical axis, model units",
        "shading": "Lambertian, albedo (ambient + (1 - ambient) max(0, n·l) V), 2 × 2 rays per "
                   "pixel; depth of the centre ray",
    }
    return SceneRender(intensity=np.ascontiguousarray(inten), depth=np.ascontiguousarray(depth),
                       coverage=coverage, info=info)
