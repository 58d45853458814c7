"""Offscreen renderer of fiducial markers for the thesis camera (pyrender on OSMesa).

What it renders
---------------
The camera of thesis Table 7.3 (section 7.3.2): 800 x 800 pixels, horizontal
field of view 1.3962634 rad, 8-bit RGB, additive white Gaussian noise
``N(0, 0.007)`` on a 0..1 intensity scale, drawn independently for every pixel
(and channel) of every frame. Flat textured quads stand for the markers (ALVAR,
or one of OpenCV's predefined dictionaries), plain quads for walls, floor,
occluders and clutter. Rendering is *flat* (``RenderFlags.FLAT``): a texel's
value is the pixel's value, so black is 0 and white 255 exactly, and lighting
is applied afterwards as an image-space gain field (:func:`apply_illumination`).

Conventions
-----------
- Pixel coordinates: pixel-centre convention, the centre of the top-left pixel
  is ``(0, 0)`` (OpenCV's).
- Camera optical frame: z forward, x right, y down. Poses ``R_a_b, t_a_b`` map
  frame a to frame b: ``p_b = R_a_b p_a + t_a_b``; so ``R_cam_world,
  t_cam_world`` is the camera's pose in the world and ``R_marker_cam,
  t_marker_cam`` the marker's pose in the camera (what a detector returns).
- Marker frame (ALVAR's): x right, y up (towards row 0 of the printed cells), z
  out of the marker towards the viewer; the outer black square has side ``e``
  and corners ``(+-e/2, +-e/2, 0)``, listed TL, TR, BR, BL =
  ``(-e/2, +e/2), (+e/2, +e/2), (+e/2, -e/2), (-e/2, -e/2)``.

Principal point: two conventions
--------------------------------
``f = width / (2 tan(hfov / 2)) = 476.7014 px`` for the thesis camera (the
formula of Gazebo's camera plugin). Gazebo publishes ``cx = (width + 1) / 2 =
400.5`` in its ``camera_info``; the geometric image centre in the pixel-centre
convention is ``(width - 1) / 2 = 399.5`` (project errata, "Camera" section).
:func:`thesis_camera_model` offers both (``principal_point="pixel_center"`` or
``"gazebo"``, the names of :func:`agvloc.reference.camera.intrinsics_from_fov`); the
renderer renders *exactly* the K it is given, so the corners
land where the pinhole model with that K puts them. (Gazebo itself rendered a
symmetric frustum, i.e. the ``pixel_center`` image, while reporting 400.5: to
reproduce the thesis's 1 px bias, render with ``pixel_center`` and give the
detector the ``gazebo`` K.)

The recipe (project marker notes, "Rendering golden images with pyrender")
--------------------------------------------------------------------------
- ``PYOPENGL_PLATFORM=osmesa`` is set (``setdefault``) before pyrender imports
  OpenGL, so no display is needed.
- Textures are RGBA (pyrender does not set ``GL_UNPACK_ALIGNMENT``: RGB rows
  whose length is not a multiple of 4 bytes come out sheared).
- Texture coordinate ``v = 1`` is the image's top row.
- Material colours are floats; ``NEAREST`` magnification,
  ``LINEAR_MIPMAP_LINEAR`` minification, ``CLAMP_TO_EDGE``; a white quiet zone
  of at least one cell around the black square (ALVAR needs it to read, and it
  keeps the outer edge inside the texture, where sampling is exact).
- pyrender's camera is OpenGL's (looks down -z, y up): node pose
  ``= T_cam_world @ diag(1, -1, -1, 1)``.
- ``IntrinsicsCamera`` measures ``cx, cy`` from the pixel *edges*: it gets
  ``cx + 0.5, cy + 0.5`` so that the image matches a pixel-centre K.

``tests/test_render.py`` verifies the recipe: corners measured in the rendered
image by fitting lines to the black square's edges agree with the projection of
the 3D corners within 0.1 px.
"""

from __future__ import annotations

import os

os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from agvloc.reference.camera import THESIS_HFOV, intrinsics_from_fov
from agvloc.reference.errors import InvalidArgumentError, ShapeError
from agvloc.reference.markers.dictionaries import marker_cells
from agvloc.reference.validation import as_array, as_bool, as_positive, as_rotation

__all__ = [
    "ALVAR",
    "DICTIONARIES",
    "THESIS_RESOLUTION",
    "CameraModel",
    "MarkerQuad",
    "MarkerRenderer",
    "Panel",
    "Scene",
    "apply_illumination",
    "black_square_cells",
    "dictionary_name",
    "look_at",
    "marker_corners_3d",
    "marker_pose_in_camera",
    "project",
    "sheet_cells",
    "thesis_camera_model",
]

#: Thesis Table 7.3: frame resolution (width, height) in pixels.
THESIS_RESOLUTION: tuple[int, int] = (800, 800)
#: Thesis Table 7.3: horizontal field of view in radians.
#: Name of the ALVAR dictionary (resolution 5, margin 2; ids 0..255).
ALVAR = "alvar"
#: The dictionaries of the golden sets, with their number of ids. Names follow
#: :mod:`agvloc.reference.markers.dictionaries`: ``"alvar"`` and OpenCV's ``DICT_*``
#: names in lower case without the prefix; any other OpenCV dictionary works too.
DICTIONARIES: dict[str, int] = {
    ALVAR: 256,
    "aruco_original": 1024,
    "apriltag_36h11": 587,
}

_PRINCIPAL_POINTS = ("pixel_center", "gazebo")


# --------------------------------------------------------------------------- camera


@dataclass(frozen=True)
class CameraModel:
    """A pinhole camera without distortion: image size and 3 x 3 intrinsics K.

    ``K`` is in the pixel-centre convention (top-left pixel centre = (0, 0))
    unless ``principal_point == "gazebo"``, in which case it is the K Gazebo
    publishes (``cx = (width + 1) / 2``), rendered exactly as given.
    """

    width: int
    height: int
    K: NDArray[np.float64]
    principal_point: str = "pixel_center"

    def __post_init__(self) -> None:
        if not isinstance(self.width, int | np.integer) or self.width < 1:
            raise InvalidArgumentError("width", f"must be a positive integer, got {self.width!r}")
        if not isinstance(self.height, int | np.integer) or self.height < 1:
            raise InvalidArgumentError("height", f"must be a positive integer, got {self.height!r}")
        k = as_array(self.K, "K", (3, 3))
        if k[0, 0] <= 0 or k[1, 1] <= 0:
            raise InvalidArgumentError("K", "focal lengths K[0,0], K[1,1] must be positive")
        if k[1, 0] != 0 or k[2, 0] != 0 or k[2, 1] != 0 or k[2, 2] != 1:
            raise InvalidArgumentError("K", "must be upper triangular with K[2,2] = 1")
        if k[0, 1] != 0:
            raise InvalidArgumentError("K", "skew is not supported by the renderer")
        if self.principal_point not in _PRINCIPAL_POINTS:
            raise InvalidArgumentError(
                "principal_point",
                f"must be one of {_PRINCIPAL_POINTS}, got {self.principal_point!r}",
            )
        object.__setattr__(self, "K", k)

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    def to_json(self) -> dict[str, Any]:
        """JSON-able description (used in golden-set ground truth)."""
        return {
            "width": int(self.width),
            "height": int(self.height),
            "K": self.K.tolist(),
            "principal_point": self.principal_point,
            "pixel_convention": "pixel centre (top-left pixel centre = (0, 0))",
        }


def thesis_camera_model(principal_point: str = "pixel_center") -> CameraModel:
    """The renderer's model of the thesis camera, Table 7.3 (800 x 800, hfov
    :data:`agvloc.reference.camera.THESIS_HFOV` = 1.3962634 rad).

    ``f = width / (2 tan(hfov/2)) = 476.7014 px`` (Gazebo's camera plugin
    formula). ``principal_point="pixel_center"`` gives ``cx = cy = 399.5`` (the
    image centre with integer pixel centres); ``"gazebo"`` gives ``cx = cy =
    400.5``, what Gazebo's ``camera_info`` reports (errata, "Camera"). The
    intrinsics come from :func:`agvloc.reference.camera.intrinsics_from_fov`.
    """
    if principal_point not in _PRINCIPAL_POINTS:
        raise InvalidArgumentError(
            "principal_point", f"must be one of {_PRINCIPAL_POINTS}, got {principal_point!r}"
        )
    w, h = THESIS_RESOLUTION
    intr = intrinsics_from_fov(w, h, THESIS_HFOV, principal_point)  # type: ignore[arg-type]
    return CameraModel(w, h, np.asarray(intr.matrix, dtype=np.float64), principal_point)


def project(
    camera: CameraModel,
    points_world: ArrayLike,
    R_cam_world: ArrayLike,
    t_cam_world: ArrayLike,
) -> NDArray[np.float64]:
    """Pinhole projection (thesis eqs 3.6-3.8, divided by the depth) to pixel-centre pixels.

    ``points_world`` is (N, 3); returns (N, 2). Points at or behind the camera
    (depth <= 0) raise ``InvalidArgumentError`` rather than giving a silent
    mirrored pixel.
    """
    pts = as_array(points_world, "points_world", (None, 3))
    r = as_rotation(R_cam_world, "R_cam_world")
    t = as_array(t_cam_world, "t_cam_world", (3,))
    p_cam = (pts - t) @ r  # R^T (p - t) for each row
    if np.any(p_cam[:, 2] <= 0):
        raise InvalidArgumentError("points_world", "a point is at or behind the camera")
    uvw = p_cam @ camera.K.T
    return uvw[:, :2] / uvw[:, 2:3]


def look_at(
    eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0)
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Camera pose ``(R_cam_world, t_cam_world)`` at ``eye`` with its optical axis on ``target``.

    Optical frame: z towards the target, x right, y down (``up`` is world up).
    """
    e = as_array(eye, "eye", (3,))
    tgt = as_array(target, "target", (3,))
    u = as_array(up, "up", (3,))
    z = tgt - e
    if np.linalg.norm(z) == 0:
        raise InvalidArgumentError("target", "coincides with eye")
    z = z / np.linalg.norm(z)
    x = np.cross(z, u)
    if np.linalg.norm(x) < 1e-9:
        raise InvalidArgumentError("up", "is parallel to the viewing direction")
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    return np.column_stack([x, y, z]), e


# --------------------------------------------------------------------------- marker cells


def dictionary_name(dictionary: str) -> str:
    """Project name of a dictionary: ``"alvar"``, or an OpenCV name lower-cased without ``DICT_``.

    ``"DICT_ARUCO_ORIGINAL"`` and ``"aruco_original"`` both give ``"aruco_original"``.
    """
    if not isinstance(dictionary, str):
        raise InvalidArgumentError("dictionary", f"must be a string, got {dictionary!r}")
    name = dictionary.lower().removeprefix("dict_")
    if name != ALVAR and getattr(cv2.aruco, "DICT_" + name.upper(), None) is None:
        raise InvalidArgumentError("dictionary", f"unknown dictionary {dictionary!r}")
    return name


def sheet_cells(dictionary: str, marker_id: int, *, mirrored: bool = False) -> NDArray[np.uint8]:
    """Cell grid of a marker's printed sheet, ``1`` = black, row 0 = top (marker +y), with its
    black border: :func:`agvloc.reference.markers.dictionaries.marker_cells` (thesis 4.1, Fig. 4.2),
    seen from the front or, ``mirrored``, through the back of the sheet (left and right
    flipped).

    ``dictionary`` is a project name or an OpenCV ``DICT_*`` name (:func:`dictionary_name`);
    AprilTag families are in OpenCV's orientation (the AprilTag library's tags turned 180
    degrees, which the pupil-apriltags peer converts).
    """
    # marker_cells checks the id (an integer of the dictionary) and names it
    cells = np.array(marker_cells(marker_id, dictionary_name(dictionary)), dtype=np.uint8)
    return np.ascontiguousarray(cells[:, ::-1]) if as_bool(mirrored, "mirrored") else cells


def black_square_cells(n: int = 9, inner: str = "white", border: int = 2) -> NDArray[np.uint8]:
    """Marker-like distractor cells: an ``n x n`` black square with a uniform interior.

    ``inner="white"`` is a black frame of ``border`` cells around a white inside
    (ALVAR reads it as id 0, project marker notes); ``inner="black"`` an
    all-black square (ALVAR's "phantom 255").
    """
    if inner not in ("white", "black"):
        raise InvalidArgumentError("inner", f"must be 'white' or 'black', got {inner!r}")
    cells = np.ones((n, n), dtype=np.uint8)
    if inner == "white":
        cells[border : n - border, border : n - border] = 0
    return cells


def marker_corners_3d(side: float) -> NDArray[np.float64]:
    """Corners of the black square in the marker frame, TL, TR, BR, BL (z = 0)."""
    e = as_positive(side, "side") / 2.0
    return np.array([[-e, e, 0.0], [e, e, 0.0], [e, -e, 0.0], [-e, -e, 0.0]])


# --------------------------------------------------------------------------- scene


@dataclass(frozen=True)
class MarkerQuad:
    """A square marker in the world: cell grid, black-square side and pose.

    ``cells`` (n x n, 1 = black, row 0 at the marker's +y) spans the outer black
    square of side ``side`` metres; ``quiet_zone_cells`` white cells surround
    it. ``R_marker_world, t_marker_world`` place the marker frame (x right, y
    up, z towards the viewer) in the world, as in thesis Tables A.5-A.6.
    ``white`` and ``black`` are the reflectances (0..1) of the print.
    """

    cells: NDArray[np.uint8]
    side: float
    R_marker_world: NDArray[np.float64]
    t_marker_world: NDArray[np.float64]
    quiet_zone_cells: int = 1
    white: float = 1.0
    black: float = 0.0
    label: str = ""

    def __post_init__(self) -> None:
        cells = np.asarray(self.cells)
        if cells.ndim != 2 or cells.shape[0] != cells.shape[1] or cells.shape[0] < 1:
            raise ShapeError("cells", f"expected a square (n, n) grid, got {cells.shape}")
        if not np.all((cells == 0) | (cells == 1)):
            raise InvalidArgumentError("cells", "entries must be 0 (white) or 1 (black)")
        object.__setattr__(self, "cells", cells.astype(np.uint8))
        object.__setattr__(self, "side", as_positive(self.side, "side"))
        object.__setattr__(
            self, "R_marker_world", as_rotation(self.R_marker_world, "R_marker_world")
        )
        object.__setattr__(
            self, "t_marker_world", as_array(self.t_marker_world, "t_marker_world", (3,))
        )
        if self.quiet_zone_cells < 0:
            raise InvalidArgumentError("quiet_zone_cells", "must be >= 0")
        for name in ("white", "black"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise InvalidArgumentError(name, f"must be in 0..1, got {v!r}")

    def corners_world(self) -> NDArray[np.float64]:
        """The four black-square corners (TL, TR, BR, BL) in world coordinates."""
        return marker_corners_3d(self.side) @ self.R_marker_world.T + self.t_marker_world


@dataclass(frozen=True)
class Panel:
    """A plain rectangle (wall, floor, occluder, clutter): size, pose, colour or texture.

    The panel lies in its own x-y plane, centred on its origin, ``width`` along
    x and ``height`` along y; ``texture`` (uint8 gray or RGB, row 0 at +y) if
    given replaces the flat ``color`` (floats 0..1).
    """

    width: float
    height: float
    R_panel_world: NDArray[np.float64]
    t_panel_world: NDArray[np.float64]
    color: tuple[float, float, float] = (0.5, 0.5, 0.5)
    texture: NDArray[np.uint8] | None = None
    label: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "width", as_positive(self.width, "width"))
        object.__setattr__(self, "height", as_positive(self.height, "height"))
        object.__setattr__(self, "R_panel_world", as_rotation(self.R_panel_world, "R_panel_world"))
        object.__setattr__(
            self, "t_panel_world", as_array(self.t_panel_world, "t_panel_world", (3,))
        )
        c = as_array(self.color, "color", (3,))
        if np.any(c < 0) or np.any(c > 1):
            raise InvalidArgumentError("color", "components must be floats in 0..1")
        object.__setattr__(self, "color", tuple(float(v) for v in c))


@dataclass
class Scene:
    """Markers and panels in front of a uniform background (``background`` 0..1 gray)."""

    markers: list[MarkerQuad] = field(default_factory=list)
    panels: list[Panel] = field(default_factory=list)
    background: float = 0.5


def marker_pose_in_camera(
    marker: MarkerQuad, R_cam_world: ArrayLike, t_cam_world: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``R_marker_cam, t_marker_cam`` from the marker's and the camera's world poses.

    ``R_marker_cam = R_cam_world^T R_marker_world``, ``t_marker_cam =
    R_cam_world^T (t_marker_world - t_cam_world)`` (the chaining of thesis
    section 4.1.3 done right, errata eqs 4.4-4.8).
    """
    r = as_rotation(R_cam_world, "R_cam_world")
    t = as_array(t_cam_world, "t_cam_world", (3,))
    return r.T @ marker.R_marker_world, r.T @ (marker.t_marker_world - t)


# --------------------------------------------------------------------------- image effects


def apply_illumination(
    image: ArrayLike,
    gain: float = 1.0,
    offset: float = 0.0,
    gradient: tuple[float, float] = (0.0, 0.0),
    vignette: float = 0.0,
    shadow: tuple[float, float, float, float] | None = None,
) -> NDArray[np.uint8]:
    """Image-space lighting model for the lighting sweeps (deterministic, before noise).

    Every pixel value ``v`` (0..1) becomes ``clip(offset + v * g(u, w), 0, 1)``
    with the illumination field ``g = gain * (1 + gx * X + gy * Y) * (1 -
    vignette * r^2)``, ``X, Y`` in -1..1 across the image and ``r`` the
    distance from the centre normalised so the corners are at 1. ``gain`` < 1
    dims the scene (low light, lower contrast), ``offset`` adds veiling light
    (lower contrast), ``gradient`` and ``vignette`` make it uneven.
    ``shadow = (nx, ny, c, k)`` multiplies ``g`` by ``k`` where ``nx u + ny v <
    c`` (pixel coordinates ``u, v``): a hard shadow edge, the classic failure
    of a global threshold.
    """
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim not in (2, 3):
        raise InvalidArgumentError("image", "must be a uint8 (H, W) or (H, W, C) image")
    g = as_positive(gain, "gain")
    off = as_array(offset, "offset", ())
    if not 0.0 <= float(off) <= 1.0:
        raise InvalidArgumentError("offset", "must be in 0..1")
    gx, gy = (float(v) for v in as_array(gradient, "gradient", (2,)))
    vig = float(as_array(vignette, "vignette", ()))
    h, w = img.shape[:2]
    xs = np.linspace(-1.0, 1.0, w, dtype=np.float32)[None, :]
    ys = np.linspace(-1.0, 1.0, h, dtype=np.float32)[:, None]
    field_ = g * (1.0 + gx * xs + gy * ys) * (1.0 - vig * (xs**2 + ys**2) / 2.0)
    if np.any(field_ < 0):
        raise InvalidArgumentError("gradient", "makes the illumination negative somewhere")
    if shadow is not None:
        nx, ny, c, k = (float(v) for v in as_array(shadow, "shadow", (4,)))
        if k < 0:
            raise InvalidArgumentError("shadow", "the shadow gain must be >= 0")
        u = np.arange(w, dtype=np.float32)[None, :]
        v = np.arange(h, dtype=np.float32)[:, None]
        field_ = field_ * np.where(nx * u + ny * v < c, np.float32(k), np.float32(1.0))
    if img.ndim == 3:
        field_ = field_[:, :, None]
    out = float(off) + img.astype(np.float32) / 255.0 * field_
    return np.rint(np.clip(out, 0.0, 1.0) * 255.0).astype(np.uint8)


# --------------------------------------------------------------------------- renderer

_GL_FLIP = np.diag([1.0, -1.0, -1.0, 1.0])


def _homogeneous(r: NDArray[np.float64], t: NDArray[np.float64]) -> NDArray[np.float64]:
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = t
    return m


def _texture_rgba(gray: NDArray[np.uint8]) -> NDArray[np.uint8]:
    g = np.asarray(gray, dtype=np.uint8)
    if g.ndim == 2:
        rgb = np.repeat(g[:, :, None], 3, axis=2)
    elif g.ndim == 3 and g.shape[2] == 3:
        rgb = g
    else:
        raise ShapeError("texture", f"expected (H, W) or (H, W, 3), got {g.shape}")
    alpha = np.full((*rgb.shape[:2], 1), 255, dtype=np.uint8)
    return np.ascontiguousarray(np.concatenate([rgb, alpha], axis=2))


def _marker_texture(marker: MarkerQuad) -> NDArray[np.uint8]:
    n = marker.cells.shape[0] + 2 * marker.quiet_zone_cells
    # Enough texels per cell that NEAREST magnification keeps cell edges sharp
    # and the texture stays small (<= ~256 px a side).
    ppc = max(1, 256 // n)
    padded = np.pad(marker.cells, marker.quiet_zone_cells, constant_values=0)
    big = np.kron(padded, np.ones((ppc, ppc), dtype=np.uint8))
    white = round(marker.white * 255)
    black = round(marker.black * 255)
    return np.where(big == 1, black, white).astype(np.uint8)


def _stabilise_program_cache(offscreen: Any) -> None:
    """Make pyrender's shader-program cache hit under OSMesa.

    pyrender keys its cache on ``OpenGL.contextdata.getContext()``, which under
    OSMesa returns a new ``OSMesaContext_pointer`` object on every call; the
    objects compare unequal, so every primitive of every frame recompiled its
    shaders (and the cache grew without bound): ~30 ms per marker-filled frame.
    One renderer owns one context, so a key without the context is exact.
    """
    inner = getattr(offscreen, "_renderer", None)
    cache = getattr(inner, "_program_cache", None)
    if cache is None:  # pragma: no cover - another pyrender layout
        return
    original = cache.get_program
    memo: dict[Any, Any] = {}

    def get_program(
        vertex_shader: str,
        fragment_shader: str,
        geometry_shader: str | None = None,
        defines: dict[str, Any] | None = None,
    ) -> Any:
        key = (
            vertex_shader,
            fragment_shader,
            geometry_shader,
            tuple(sorted((defines or {}).items())),
        )
        program = memo.get(key)
        if program is None:
            program = original(vertex_shader, fragment_shader, geometry_shader, defines)
            memo[key] = program
        return program

    cache.get_program = get_program


class MarkerRenderer:
    """Offscreen renderer (pyrender, OSMesa) of :class:`Scene` objects for one camera.

    Use as a context manager, or call :meth:`close` (which frees the OSMesa
    context: ``OffscreenRenderer.delete()``). Meshes and textures are cached
    between frames, so rendering the same markers from many poses costs one
    upload. Returns (H, W, 3) uint8 RGB images, noise-free; add the thesis noise
    with :func:`agvloc.reference.markers.synthetic.add_pixel_noise`.

    OSMesa has no anti-aliasing: with ``supersample=1`` each pixel shows the
    texel under its centre (an edge's position is quantised to the pixel grid
    and only averages out along slanted edges). ``supersample=s`` renders at
    ``s`` times the resolution and averages ``s x s`` blocks, a box-filter
    pixel footprint like a real sensor's (and Gazebo's anti-aliased cameras).
    """

    def __init__(
        self,
        camera: CameraModel,
        znear: float = 0.05,
        zfar: float = 500.0,
        supersample: int = 1,
    ) -> None:
        import pyrender

        self._pyrender = pyrender
        self.camera = camera
        self.znear = as_positive(znear, "znear")
        self.zfar = as_positive(zfar, "zfar")
        if self.zfar <= self.znear:
            raise InvalidArgumentError("zfar", "must exceed znear")
        if isinstance(supersample, bool) or not isinstance(supersample, int) or supersample < 1:
            raise InvalidArgumentError(
                "supersample", f"must be an integer >= 1, got {supersample!r}"
            )
        self.supersample = supersample
        s = supersample
        self._renderer: Any = pyrender.OffscreenRenderer(camera.width * s, camera.height * s)
        # pyrender measures cx, cy from the pixel edges (notes): + 0.5 for a
        # pixel-centre K. Supersampling scales edge-measured coordinates by s,
        # and averaging s x s blocks maps sub-pixel edge s*i back to edge i.
        self._gl_camera = pyrender.IntrinsicsCamera(
            fx=camera.fx * s,
            fy=camera.fy * s,
            cx=(camera.cx + 0.5) * s,
            cy=(camera.cy + 0.5) * s,
            znear=self.znear,
            zfar=self.zfar,
        )
        self._mesh_cache: dict[Any, Any] = {}
        _stabilise_program_cache(self._renderer)

    # -- lifecycle
    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.delete()
            self._renderer = None

    def __enter__(self) -> MarkerRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- meshes
    def _quad_mesh(
        self,
        half_w: float,
        half_h: float,
        rgba: NDArray[np.uint8] | None,
        color: Sequence[float],
        double_sided: bool,
    ) -> Any:
        pr = self._pyrender
        positions = np.array(
            [
                [-half_w, -half_h, 0.0],
                [half_w, -half_h, 0.0],
                [half_w, half_h, 0.0],
                [-half_w, half_h, 0.0],
            ],
            dtype=np.float32,
        )
        # v = 1 is the image's top row (notes): the quad's +y edge samples row 0.
        uv = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]], dtype=np.float32)
        normals = np.tile(np.array([0.0, 0.0, 1.0], dtype=np.float32), (4, 1))
        indices = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32)
        texture = None
        if rgba is not None:
            sampler = pr.Sampler(
                magFilter=pr.constants.GLTF.NEAREST,
                minFilter=pr.constants.GLTF.LINEAR_MIPMAP_LINEAR,
                wrapS=pr.constants.GLTF.CLAMP_TO_EDGE,
                wrapT=pr.constants.GLTF.CLAMP_TO_EDGE,
            )
            texture = pr.Texture(source=rgba, source_channels="RGBA", sampler=sampler)
        material = pr.MetallicRoughnessMaterial(
            baseColorFactor=[float(c) for c in color] + [1.0],
            baseColorTexture=texture,
            metallicFactor=0.0,
            roughnessFactor=1.0,
            doubleSided=double_sided,
        )
        prim = pr.Primitive(
            positions=positions,
            normals=normals,
            texcoord_0=uv,
            indices=indices,
            material=material,
        )
        return pr.Mesh(primitives=[prim])

    def _marker_mesh(self, marker: MarkerQuad) -> Any:
        key = (
            "marker",
            marker.cells.tobytes(),
            marker.cells.shape,
            marker.side,
            marker.quiet_zone_cells,
            marker.white,
            marker.black,
        )
        mesh = self._mesh_cache.get(key)
        if mesh is None:
            n = marker.cells.shape[0]
            half = marker.side / 2.0 * (n + 2 * marker.quiet_zone_cells) / n
            mesh = self._quad_mesh(
                half,
                half,
                _texture_rgba(_marker_texture(marker)),
                (1.0, 1.0, 1.0),
                double_sided=False,
            )
            self._remember(key, mesh)
        return mesh

    def _panel_mesh(self, panel: Panel) -> Any:
        tex_key = None if panel.texture is None else (panel.texture.tobytes(), panel.texture.shape)
        key = ("panel", panel.width, panel.height, panel.color, tex_key)
        mesh = self._mesh_cache.get(key)
        if mesh is None:
            rgba = None if panel.texture is None else _texture_rgba(panel.texture)
            color = (1.0, 1.0, 1.0) if rgba is not None else panel.color
            mesh = self._quad_mesh(
                panel.width / 2, panel.height / 2, rgba, color, double_sided=True
            )
            self._remember(key, mesh)
        return mesh

    def _remember(self, key: Any, mesh: Any) -> None:
        if len(self._mesh_cache) > 512:  # bound GPU memory on long runs
            self._mesh_cache.clear()
        self._mesh_cache[key] = mesh

    # -- rendering
    def _build_scene(
        self,
        scene: Scene,
        R_cam_world: NDArray[np.float64],
        t_cam_world: NDArray[np.float64],
        seg: dict[Any, Any] | None = None,
    ) -> Any:
        pr = self._pyrender
        bg = 0.0 if seg is not None else float(scene.background)
        s = pr.Scene(bg_color=[bg, bg, bg, 1.0], ambient_light=[1.0, 1.0, 1.0])
        for i, m in enumerate(scene.markers):
            node = s.add(
                self._marker_mesh(m), pose=_homogeneous(m.R_marker_world, m.t_marker_world)
            )
            if seg is not None:
                label = i + 1
                seg[node] = [label % 256, label // 256, 0]
        for p in scene.panels:
            node = s.add(self._panel_mesh(p), pose=_homogeneous(p.R_panel_world, p.t_panel_world))
            if seg is not None:
                seg[node] = [0, 0, 0]  # drawn (it occludes) with label 0
        s.add(self._gl_camera, pose=_homogeneous(R_cam_world, t_cam_world) @ _GL_FLIP)
        return s

    def render_labels(
        self, scene: Scene, R_cam_world: ArrayLike, t_cam_world: ArrayLike
    ) -> NDArray[np.int32]:
        """Which marker each pixel shows: ``i`` for ``scene.markers[i]`` (its whole
        textured quad, quiet zone included), ``-1`` for panels and background.

        A segmentation render with the same geometry as :meth:`render`, used
        for visibility (occlusion by walls) in the ground truth. At the render
        resolution (supersampled renderers return the sub-pixel labels).
        """
        if self._renderer is None:
            raise InvalidArgumentError("self", "renderer is closed")
        r = as_rotation(R_cam_world, "R_cam_world")
        t = as_array(t_cam_world, "t_cam_world", (3,))
        seg: dict[Any, Any] = {}
        pr_scene = self._build_scene(scene, r, t, seg)
        color, _ = self._renderer.render(
            pr_scene, flags=self._pyrender.RenderFlags.SEG, seg_node_map=seg
        )
        c = color.astype(np.int32)
        return c[:, :, 0] + 256 * c[:, :, 1] - 1

    def render(
        self, scene: Scene, R_cam_world: ArrayLike, t_cam_world: ArrayLike
    ) -> NDArray[np.uint8]:
        """Render ``scene`` seen by the camera at pose ``(R_cam_world, t_cam_world)``.

        Returns a noise-free (H, W, 3) uint8 RGB image.
        """
        if self._renderer is None:
            raise InvalidArgumentError("self", "renderer is closed")
        r = as_rotation(R_cam_world, "R_cam_world")
        t = as_array(t_cam_world, "t_cam_world", (3,))
        if not 0.0 <= scene.background <= 1.0:
            raise InvalidArgumentError("scene", "background must be in 0..1")
        pr_scene = self._build_scene(scene, r, t)
        color, _ = self._renderer.render(pr_scene, flags=self._pyrender.RenderFlags.FLAT)
        rgb = color[:, :, :3]
        s = self.supersample
        if s > 1:
            h, w = self.camera.height, self.camera.width
            blocks = rgb.reshape(h, s, w, s, 3).astype(np.float32)
            rgb = np.rint(blocks.mean(axis=(1, 3))).astype(np.uint8)
        return np.ascontiguousarray(rgb)

    def render_motion_blur(
        self,
        scene: Scene,
        poses: Sequence[tuple[ArrayLike, ArrayLike]],
    ) -> NDArray[np.uint8]:
        """Average of renders along a camera path during the exposure (motion blur).

        ``poses`` are camera poses ``(R_cam_world, t_cam_world)`` sampled
        uniformly over the exposure; the ground truth of such a frame is the
        middle pose's. The mean is taken in float and rounded once.
        """
        if len(poses) < 1:
            raise InvalidArgumentError("poses", "needs at least one pose")
        acc = np.zeros((self.camera.height, self.camera.width, 3), dtype=np.float64)
        for r, t in poses:
            acc += self.render(scene, r, t)
        return np.rint(acc / len(poses)).astype(np.uint8)
