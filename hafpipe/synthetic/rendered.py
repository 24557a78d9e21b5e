"""A deterministic renderer of a calibrated synthetic stereo pair: a building corner.

The scene (the bundled ``data_samples/``, see ``docs/data_samples.md``) is
two textured vertical walls meeting at a known angle (90° by default) on a
textured ground plane, seen by two cameras that orbit the corner edge (a
rotation about the vertical axis with a moderate baseline). Every quantity
of the two-view geometry is known exactly: K1, K2, R, t, the planes
``nᵀ X1 = d`` in camera-1 coordinates and their homographies
``H = K2 (R + t nᵀ/d) K1⁻¹`` (image 1 → image 2), and per-pixel plane labels.

Frames
------
*Scene frame*: metres, Y up, the ground is ``Y = 0``, the corner edge is the
Y axis; the building fills the wedge between the two wall directions.
*Camera frame*: x right, y down, z forward; ``X_cam = R_i X_scene + t_i``.
The truth and the ``.P`` files use *camera-1 coordinates* as the world frame
(P1 = K1 [I | 0], P2 = K2 [R | t] with ``X2 = R X1 + t``), the convention of
:mod:`hafpipe.geometry`. Pixel centres are at integer coordinates, (0, 0)
being the centre of the top-left pixel (OpenCV's convention).

Rendering
---------
Ray casting against bounded rectangles (nearest hit wins, so occlusion is
exact), rendered at ``supersampling``× resolution and averaged down (box
filter: anti-aliased plane borders). Textures are sampled with anisotropic
trilinear mip-mapping (Gaussian pyramid; footprint from the Jacobian of the
image → texture map), so the grazing ground neither aliases nor blurs.
Textures are procedural and multi-scale (value noise of several octaves + random
ellipses, rectangles, triangles and line strokes with a power-law size
distribution, all from a fixed seed; nothing is periodic), rich in SIFT
features at every scale. Finally small Gaussian noise is added.

Everything is a pure function of the :class:`Scene` (which holds the seed):
the same scene gives byte-identical files.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..geometry.cameras import pair_projections
from ..geometry import affine_from_homography, fundamental_from_pose, homography_from_plane
from .planes import look_at

BACKGROUND_LABEL = 255
"""Label of pixels that see no plane (sky)."""

_REMAP_WIDTH = 16384  # cv2.remap needs dst.cols < SHRT_MAX


# --------------------------------------------------------------------------- #
# Scene description
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class Camera:
    """A pinhole camera: ``x ≃ K (R X + t)`` for scene points X.

    Attributes
    ----------
    K : (3, 3) intrinsics
    R : (3, 3) rotation scene → camera (x right, y down, z forward)
    t : (3,) translation, camera centre ``C = −Rᵀ t``
    width, height : image size in pixels
    """

    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width: int
    height: int

    @property
    def centre(self) -> np.ndarray:
        return -self.R.T @ self.t

    @property
    def P(self) -> np.ndarray:
        """(3, 4) projection matrix of scene points."""
        return self.K @ np.hstack([self.R, self.t[:, None]])

    def supersampled(self, factor: int) -> "Camera":
        """The same camera on a ``factor``× finer pixel grid.

        With pixel centres at integers, fine pixel ``x'`` relates to coarse
        ``x`` by ``x' = factor·x + (factor − 1)/2``; averaging each
        factor×factor block of the fine image gives the coarse pixel.
        """
        s, o = float(factor), (factor - 1) / 2.0
        S = np.array([[s, 0.0, o], [0.0, s, o], [0.0, 0.0, 1.0]])
        return replace(self, K=S @ self.K, width=self.width * factor,
                       height=self.height * factor)

    def rays(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Scene-frame directions (M, 3) of the rays through pixels (x, y)."""
        B = np.linalg.inv(self.K).T @ self.R  # rows of the result: Rᵀ K⁻¹ [x y 1]ᵀ
        return np.outer(x.ravel(), B[0]) + np.outer(y.ravel(), B[1]) + B[2]


@dataclass(frozen=True)
class Patch:
    """A textured rectangle ``origin + a·axis_u + b·axis_v``, 0 ≤ a ≤ Lu, 0 ≤ b ≤ Lv.

    Attributes
    ----------
    plane_id : int
        Label in the label images (1, 2, 3, …).
    name : str
    origin, axis_u, axis_v : (3,) scene frame; the axes are orthonormal.
    size : (Lu, Lv) metres
    palette : tuple of BGR triples
        Base colour first, then accent colours of the texture.
    shade : float
        Flat Lambertian shading factor (the sun lights the planes unequally).
    seed : int
        Seed of the procedural texture.
    """

    plane_id: int
    name: str
    origin: np.ndarray
    axis_u: np.ndarray
    axis_v: np.ndarray
    size: tuple[float, float]
    palette: tuple[tuple[int, int, int], ...]
    shade: float
    seed: int

    @property
    def normal(self) -> np.ndarray:
        return np.cross(self.axis_u, self.axis_v)

    @property
    def corners(self) -> np.ndarray:
        """(4, 3) corners in order origin, +u, +u+v, +v."""
        Lu, Lv = self.size
        u, v = self.axis_u * Lu, self.axis_v * Lv
        return np.stack([self.origin, self.origin + u, self.origin + u + v, self.origin + v])

    def texture_homography(self, camera: Camera) -> np.ndarray:
        """3×3 map from plane coordinates (a, b, 1) in metres to pixels of ``camera``."""
        R, t = camera.R, camera.t
        return camera.K @ np.stack([R @ self.axis_u, R @ self.axis_v,
                                    R @ self.origin + t], axis=1)


@dataclass(frozen=True)
class Scene:
    """Planes, two cameras and rendering parameters.

    Attributes
    ----------
    patches : tuple of Patch
    camera1, camera2 : Camera
    wall_angle_deg : float
        Angle between the two walls (interior angle of the building corner).
    pixels_per_metre : float
        Texture resolution.
    supersampling : int
        Render at this many times the resolution, then box-filter down.
    noise_sigma : float
        Standard deviation of the Gaussian image noise (grey levels).
    sky : (zenith BGR, horizon BGR)
    seed : int
        Seed of the image noise (textures have their own per-patch seeds).
    name : str
    """

    patches: tuple[Patch, ...]
    camera1: Camera
    camera2: Camera
    wall_angle_deg: float
    pixels_per_metre: float = 100.0
    supersampling: int = 2
    noise_sigma: float = 1.0
    sky: tuple[tuple[int, int, int], tuple[int, int, int]] = ((214, 160, 110), (240, 222, 200))
    seed: int = 2024
    name: str = "corner"

    @property
    def scene_to_camera1(self) -> tuple[np.ndarray, np.ndarray]:
        """(R1, t1) with ``X1 = R1 X_scene + t1``."""
        return self.camera1.R, self.camera1.t

    @property
    def relative_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(R, t) of camera 2 relative to camera 1: ``X2 = R X1 + t``."""
        R1, t1 = self.camera1.R, self.camera1.t
        R2, t2 = self.camera2.R, self.camera2.t
        R = R2 @ R1.T
        return R, t2 - R @ t1

    def plane_in_camera1(self, patch: Patch) -> tuple[np.ndarray, float]:
        """(n, d) with ``nᵀ X1 = d``, ‖n‖ = 1 and d > 0, in camera-1 coordinates."""
        R1, t1 = self.camera1.R, self.camera1.t
        n = R1 @ patch.normal
        d = float(n @ (R1 @ patch.origin + t1))
        if d < 0:
            n, d = -n, -d
        return n, d

    def homography(self, patch: Patch) -> np.ndarray:
        """``H = K2 (R + t nᵀ/d) K1⁻¹`` of a patch's plane, image 1 → image 2."""
        R, t = self.relative_pose
        n, d = self.plane_in_camera1(patch)
        return homography_from_plane(self.camera1.K, self.camera2.K, R, t, n, d)


def _rot_y(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def corner_scene(wall_angle_deg: float = 90.0, distance: float = 12.0,
                 camera_height: float = 6.0, target_height: float = 3.6,
                 azimuths_deg: tuple[float, float] = (-8.0, 8.0),
                 focal: tuple[float, float] = (660.0, 680.0),
                 principal: tuple[tuple[float, float], tuple[float, float]] = (
                     (319.5, 239.5), (322.3, 241.7)),
                 image_size: tuple[int, int] = (640, 480),
                 wall_height: float = 7.5, wall_length: float = 30.0,
                 ground_extent: float = 6.0, pixels_per_metre: float = 100.0,
                 supersampling: int = 2, noise_sigma: float = 1.0,
                 seed: int = 2024) -> Scene:
    """The bundled building-corner scene (all defaults are the ``data_samples``).

    Parameters
    ----------
    wall_angle_deg : float
        Interior angle between the walls; the walls run from the corner edge
        along ``u_left = (1, 0, 0)`` and ``u_right = R_y(−θ) u_left``.
    distance : float
        Horizontal distance of both camera centres from the corner edge (m).
    camera_height, target_height : float
        Height of the camera centres and of the point on the corner edge they
        look at (m).
    azimuths_deg : (float, float)
        Horizontal angle of each camera about the corner edge, from the
        exterior bisector of the walls; their difference is the rotation of
        camera 2 relative to camera 1 about the vertical.
    focal, principal :
        Focal lengths (px) and principal points of cameras 1 and 2.
    image_size : (width, height)
    wall_height, wall_length : float
        Size of each wall rectangle (m).
    ground_extent : float
        How far the ground reaches in front of the walls (m).
    pixels_per_metre, supersampling, noise_sigma, seed :
        See :class:`Scene`.

    Returns
    -------
    Scene
    """
    theta = np.radians(wall_angle_deg)
    u_left = np.array([1.0, 0.0, 0.0])
    u_right = np.array([np.cos(theta), 0.0, np.sin(theta)])
    down = np.array([0.0, -1.0, 0.0])
    top = np.array([0.0, wall_height, 0.0])
    walls = (
        # sandstone: beige, ochre, brown, cream, dark, grey
        Patch(1, "wall_left", top, u_left, down, (wall_length, wall_height),
              palette=((120, 165, 200), (70, 120, 170), (40, 70, 110), (175, 205, 230),
                       (30, 40, 55), (125, 130, 135)),
              shade=1.0, seed=seed + 1),
        # brick: red, dark red, mortar grey, pale, dark, rust
        Patch(2, "wall_right", top, u_right, down, (wall_length, wall_height),
              palette=((70, 85, 160), (45, 50, 115), (150, 160, 170), (160, 175, 215),
                       (30, 30, 45), (50, 100, 170)),
              shade=0.8, seed=seed + 2),
    )
    # Ground: the bounding box of the walls' footprint, extended by
    # ``ground_extent`` (the part under the building is hidden by the walls).
    foot = np.array([[0.0, 0.0], u_left[[0, 2]] * wall_length, u_right[[0, 2]] * wall_length])
    lo = np.floor(foot.min(axis=0) - ground_extent)
    hi = np.ceil(foot.max(axis=0))
    ground = Patch(3, "ground", np.array([lo[0], 0.0, lo[1]]), np.array([1.0, 0.0, 0.0]),
                   np.array([0.0, 0.0, 1.0]), (float(hi[0] - lo[0]), float(hi[1] - lo[1])),
                   # paving: grey, dark grey, light grey, moss, sand, asphalt
                   palette=((115, 120, 118), (80, 84, 82), (165, 170, 168), (70, 110, 95),
                            (140, 175, 190), (45, 48, 50)),
                   shade=0.92, seed=seed + 3)
    exterior = -(u_left + u_right) / np.linalg.norm(u_left + u_right)
    cams = []
    target = np.array([0.0, target_height, 0.0])
    for az, f, (cx, cy) in zip(azimuths_deg, focal, principal):
        h = _rot_y(az) @ exterior
        centre = np.array([0.0, camera_height, 0.0]) + distance * h
        R = look_at(centre, target, 0.0)      # no roll; the scene's Y axis is up
        K = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
        cams.append(Camera(K=K, R=R, t=-R @ centre, width=image_size[0], height=image_size[1]))
    return Scene(patches=(*walls, ground), camera1=cams[0], camera2=cams[1],
                 wall_angle_deg=float(wall_angle_deg), pixels_per_metre=pixels_per_metre,
                 supersampling=supersampling, noise_sigma=noise_sigma, seed=seed)


# --------------------------------------------------------------------------- #
# Ray casting
# --------------------------------------------------------------------------- #
def ray_cast(scene: Scene, camera: Camera, x: np.ndarray, y: np.ndarray):
    """Nearest patch hit by the rays through pixels (x, y).

    Parameters
    ----------
    scene : Scene
    camera : Camera
    x, y : arrays of equal shape
        Pixel coordinates (centres at integers).

    Returns
    -------
    index : (M,) int
        Index into ``scene.patches`` of the nearest hit, −1 for none.
    depth : (M,) float
        Ray parameter of the hit (the camera-frame z, since rays have unit
        z), inf for none.
    ab : (M, 2) float
        Plane coordinates (metres along ``axis_u``, ``axis_v``) of the hit.
    """
    C = camera.centre
    r = camera.rays(np.asarray(x, float), np.asarray(y, float))
    M = r.shape[0]
    index = np.full(M, -1, dtype=np.int64)
    depth = np.full(M, np.inf)
    ab = np.zeros((M, 2))
    for k, p in enumerate(scene.patches):
        # X = C + λ r on the plane nᵀ(X − O) = 0; plane coordinates of X are
        # a = (X − O)·u = (C − O)·u + λ r·u, and likewise b along v.
        n, co = p.normal, C - p.origin
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = -(co @ n) / (r @ n)
            a = co @ p.axis_u + lam * (r @ p.axis_u)
            b = co @ p.axis_v + lam * (r @ p.axis_v)
        Lu, Lv = p.size
        hit = (np.isfinite(lam) & (lam > 0) & (a >= 0) & (a <= Lu) & (b >= 0) & (b <= Lv)
               & (lam < depth))
        index[hit] = k
        depth[hit] = lam[hit]
        ab[hit, 0], ab[hit, 1] = a[hit], b[hit]
    return index, depth, ab


def pixel_grid(camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-centre coordinates (H, W) of the whole image."""
    return np.meshgrid(np.arange(camera.width, dtype=float),
                       np.arange(camera.height, dtype=float))


def label_image(scene: Scene, camera: Camera) -> np.ndarray:
    """(H, W) uint8 plane id of the ray through each pixel centre, 255 = none."""
    x, y = pixel_grid(camera)
    index, _, _ = ray_cast(scene, camera, x, y)
    ids = np.array([p.plane_id for p in scene.patches] + [BACKGROUND_LABEL], dtype=np.uint8)
    return ids[index].reshape(camera.height, camera.width)


# --------------------------------------------------------------------------- #
# Procedural textures
# --------------------------------------------------------------------------- #
def _value_noise(rng: np.random.Generator, shape: tuple[int, int], cell: float) -> np.ndarray:
    """Band-limited noise of unit std at scale ``cell`` px (bicubic-upsampled white noise)."""
    import cv2

    h, w = shape
    gh, gw = int(np.ceil(h / cell)) + 4, int(np.ceil(w / cell)) + 4
    coarse = rng.standard_normal((gh, gw)).astype(np.float32)
    if cell <= 1:
        return coarse[:h, :w]
    up = cv2.resize(coarse, (int(round(gw * cell)), int(round(gh * cell))),
                    interpolation=cv2.INTER_CUBIC)
    off = int(round(2 * cell))
    out = up[off:off + h, off:off + w]
    return out / max(float(out.std()), 1e-6)


def _ellipse(rng, radii, aspect):
    phi = np.linspace(0, 2 * np.pi, 20, endpoint=False)
    return np.stack([np.cos(phi), np.sin(phi)], -1)[None] * \
        np.stack([radii, radii * aspect], -1)[:, None]


def _rectangle(rng, radii, aspect):
    return np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)[None] * \
        np.stack([radii, radii * aspect], -1)[:, None]


def _triangle(rng, radii, aspect):
    phi = rng.uniform(0, 2 * np.pi, (radii.size, 3)) + np.array([0, 2.1, 4.2])
    return np.stack([np.cos(phi), np.sin(phi)], -1) * radii[:, None, None]


def _stroke(rng, radii, aspect):
    """A long thin rectangle (a line of some width)."""
    width = np.maximum(radii * aspect * 0.15, 0.6)
    return np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)[None] * \
        np.stack([radii * 1.5, width], -1)[:, None]


_SHAPES = (_ellipse, _rectangle, _triangle, _stroke)
"""Shape kinds of the dead-leaves layer: ``f(rng, radii, aspect)`` → (n, k, 2)
vertices centred on the origin, before rotation."""


def _polygons(rng, shape, centres, radii, aspect, angles):
    """Vertices (n, k, 2) of n random shapes of one kind, rotated and placed."""
    local = shape(rng, radii, aspect)
    c, s = np.cos(angles), np.sin(angles)
    rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (n, 2, 2)
    return centres[:, None, :] + local @ np.swapaxes(rot, -1, -2)


def procedural_texture(shape: tuple[int, int], palette, seed: int,
                       min_radius: float = 2.5, coverage: float = 0.6) -> np.ndarray:
    """A multi-scale, non-periodic BGR texture (H, W, 3) uint8.

    Layers, from coarse to fine: a base colour blended with the accent
    colours by low-frequency value noise; "dead leaves" of random ellipses,
    rectangles, triangles and strokes whose radii follow a power law (equal
    coverage per octave, from a sixth of the texture down to
    ``min_radius`` px), drawn with anti-aliasing, large first; and a
    luminance modulation by value noise of five octaves (1.5 to 300 px).

    Parameters
    ----------
    shape : (H, W)
    palette : sequence of BGR triples (base colour first)
    seed : int
    min_radius : float
        Smallest shape radius in texture pixels.
    coverage : float
        Expected share of the area covered by the shapes of each octave.
    """
    import cv2

    rng = np.random.default_rng(seed)
    h, w = shape
    pal = np.asarray(palette, dtype=np.float32)
    # 1. Colour field: base blended towards accent colours by smooth noise,
    #    computed at 1/8 resolution (it has no detail finer than ~100 px).
    small = (max(2, -(-h // 8)), max(2, -(-w // 8)))
    colour = np.broadcast_to(pal[0], small + (3,)).astype(np.float32)
    for acc in pal[1:3]:
        m = np.clip(0.5 + 0.35 * _value_noise(rng, small, 180.0 / 8), 0.0, 1.0)[..., None]
        m = m * m * 0.8
        colour = colour * (1 - m) + acc * m
    img = cv2.resize(np.clip(np.round(colour), 0, 255).astype(np.uint8), (w, h),
                     interpolation=cv2.INTER_LINEAR)
    # 2. Dead leaves, octave by octave, large to small.
    shift = 4  # subpixel vertex precision for fillPoly (1/16 px)
    r_max = min(h, w) / 6.0
    n_oct = max(1, int(np.floor(np.log2(r_max / min_radius))))
    for o in range(n_oct):
        r_hi = r_max / 2 ** o
        r_lo = r_hi / 2
        # shapes of radius ~r cover ~π r² each: coverage of area per octave
        n = int(coverage * h * w / (np.pi * (0.75 * r_hi) ** 2))
        if n == 0:
            continue
        radii = r_lo * 2 ** rng.uniform(0, 1, n)
        centres = rng.uniform([0, 0], [w, h], (n, 2))
        aspect = rng.uniform(0.3, 1.0, n)
        angles = rng.uniform(0, np.pi, n)
        kind_of = rng.integers(0, len(_SHAPES), n)
        colour_idx = rng.integers(0, len(pal), n)
        lightness = rng.uniform(0.55, 1.35, n)
        colours = np.clip(pal[colour_idx] * lightness[:, None], 0, 255)
        # Big shapes one by one (exact overlap order); small ones batched by
        # quantized colour (fillPoly XORs overlaps within a batch: more texture).
        batched = n > 400
        for kind_id, shape_fn in enumerate(_SHAPES):
            sel = np.flatnonzero(kind_of == kind_id)
            if sel.size == 0:
                continue
            verts = _polygons(rng, shape_fn, centres[sel], radii[sel], aspect[sel],
                              angles[sel])
            verts = np.round(verts * (1 << shift)).astype(np.int32)
            if not batched:
                for i, j in enumerate(sel):
                    cv2.fillPoly(img, [verts[i]], tuple(float(c) for c in colours[j]),
                                 cv2.LINE_AA, shift)
                continue
            q = np.round(colours[sel] / 16.0).astype(np.int64)
            key = (q[:, 0] * 64 + q[:, 1]) * 64 + q[:, 2]
            for kval in np.unique(key):
                grp = np.flatnonzero(key == kval)
                col = tuple(float(c) for c in (q[grp[0]] * 16.0).clip(0, 255))
                cv2.fillPoly(img, list(verts[grp]), col, cv2.LINE_AA, shift)
    # 3. Luminance grain of several octaves.
    lum = np.ones((h, w), np.float32)
    for cell, amp in ((300.0, 0.10), (60.0, 0.08), (15.0, 0.07), (5.0, 0.06), (1.5, 0.05)):
        lum += amp * _value_noise(rng, shape, cell)
    for r0 in range(0, h, 512):  # in blocks: a float copy of the whole texture is large
        block = img[r0:r0 + 512].astype(np.float32) * lum[r0:r0 + 512, :, None]
        img[r0:r0 + 512] = np.clip(np.round(block), 0, 255).astype(np.uint8)
    return img


def texture_shape(patch: Patch, pixels_per_metre: float) -> tuple[int, int]:
    """(rows, cols) of a patch's texture: rows along ``axis_v``, cols along ``axis_u``."""
    Lu, Lv = patch.size
    return int(np.ceil(Lv * pixels_per_metre)) + 1, int(np.ceil(Lu * pixels_per_metre)) + 1


def patch_textures(scene: Scene) -> list[list[np.ndarray]]:
    """Mip pyramids (level 0 first) of every patch's procedural texture."""
    import cv2

    pyramids = []
    for p in scene.patches:
        level = procedural_texture(texture_shape(p, scene.pixels_per_metre), p.palette, p.seed)
        levels = [level]
        while min(level.shape[:2]) > 16:
            level = cv2.pyrDown(level)  # level k pixel i is centred on level-0 pixel 2ᵏ i
            levels.append(level)
        pyramids.append(levels)
    return pyramids


# --------------------------------------------------------------------------- #
# Rendering
# --------------------------------------------------------------------------- #
def _remap(src: np.ndarray, mx: np.ndarray, my: np.ndarray) -> np.ndarray:
    """Bilinear lookup of (M,) float coordinates in ``src``; returns (M, C) float32."""
    import cv2

    M = mx.size
    rows = int(np.ceil(M / _REMAP_WIDTH))
    pad = rows * _REMAP_WIDTH - M
    fx = np.pad(mx.astype(np.float32), (0, pad)).reshape(rows, _REMAP_WIDTH)
    fy = np.pad(my.astype(np.float32), (0, pad)).reshape(rows, _REMAP_WIDTH)
    out = cv2.remap(src, fx, fy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(rows * _REMAP_WIDTH, -1)[:M].astype(np.float32)


def _sample_mipmapped(levels: list[np.ndarray], tx: np.ndarray, ty: np.ndarray,
                      lod: np.ndarray) -> np.ndarray:
    """Trilinear texture lookup at level-0 coordinates with fractional levels ``lod``."""
    lod = np.clip(lod, 0.0, len(levels) - 1.0)
    lo = np.floor(lod).astype(np.int64)
    frac = (lod - lo).astype(np.float32)[:, None]
    out = np.zeros((tx.size, 3), np.float32)
    for k in np.unique(lo):
        sel = np.flatnonzero(lo == k)
        s = 0.5 ** k
        a = _remap(levels[k], tx[sel] * s, ty[sel] * s)
        if k + 1 < len(levels):
            b = _remap(levels[k + 1], tx[sel] * s * 0.5, ty[sel] * s * 0.5)
            a = a * (1 - frac[sel]) + b * frac[sel]
        out[sel] = a
    return out


def _footprint_axes(J: np.ndarray):
    """Singular values σ1 ≥ σ2 (M,) of 2×2 Jacobians (M, 2, 2) and the major axis σ1·u1.

    Closed form from the eigen-decomposition of the symmetric ``J Jᵀ``
    (``[[p, q], [q, r]]``): λ = (p + r)/2 ± √(((p − r)/2)² + q²), major
    direction at angle ½·atan2(2q, p − r).
    """
    JJ = J @ np.swapaxes(J, -1, -2)
    p, q, r = JJ[:, 0, 0], JJ[:, 0, 1], JJ[:, 1, 1]
    mean, rad = 0.5 * (p + r), np.hypot(0.5 * (p - r), q)
    s1 = np.sqrt(np.maximum(mean + rad, 1e-18))
    s2 = np.sqrt(np.maximum(mean - rad, 1e-18))
    phi = 0.5 * np.arctan2(2 * q, p - r)
    major = np.stack([np.cos(phi), np.sin(phi)], axis=1) * s1[:, None]
    return s1, s2, major


def _sample_anisotropic(levels: list[np.ndarray], tx: np.ndarray, ty: np.ndarray,
                        J: np.ndarray, max_samples: int = 8) -> np.ndarray:
    """Anisotropic filtered lookup of a pixel footprint in a mip pyramid.

    The footprint of a pixel in the texture is the ellipse of the Jacobian
    ``J`` (texture px per image px), with axes σ1 ≥ σ2. It is covered by
    ``N = min(⌈σ1/σ2⌉, max_samples)`` trilinear samples spread along the
    major axis, each at the level of a footprint of size σ1/N (the same
    scheme as GPU anisotropic filtering): a grazing ground plane stays sharp
    across and does not alias along.
    """
    s1, s2, major = _footprint_axes(J)
    n = np.clip(np.ceil(s1 / s2), 1, max_samples).astype(np.int64)
    lod = np.log2(np.maximum(s1 / n, s2))
    out = np.zeros((tx.size, 3), np.float32)
    for count in np.unique(n):
        sel = np.flatnonzero(n == count)
        acc = np.zeros((sel.size, 3), np.float32)
        for i in range(count):
            f = (i + 0.5) / count - 0.5
            acc += _sample_mipmapped(levels, tx[sel] + f * major[sel, 0],
                                     ty[sel] + f * major[sel, 1], lod[sel])
        out[sel] = acc / count
    return out


def render_view(scene: Scene, camera: Camera, textures=None, view_seed: int = 0):
    """Render one view of the scene.

    Parameters
    ----------
    scene : Scene
    camera : Camera
    textures : list of mip pyramids, optional
        From :func:`patch_textures` (computed when None; pass them to render
        several views without regenerating).
    view_seed : int
        Added to ``scene.seed`` for this view's image noise.

    Returns
    -------
    image : (H, W, 3) uint8 BGR
    labels : (H, W) uint8
        Plane id at each pixel centre, :data:`BACKGROUND_LABEL` for sky.
    """
    import cv2

    if textures is None:
        textures = patch_textures(scene)
    ss = scene.supersampling
    fine = camera.supersampled(ss)
    x, y = pixel_grid(fine)
    x, y = x.ravel(), y.ravel()
    index, _, ab = ray_cast(scene, fine, x, y)
    colour = np.empty((x.size, 3), np.float32)
    # Sky: a smooth gradient with elevation (no texture, no features).
    sky = index < 0
    if sky.any():
        r = fine.rays(x[sky], y[sky])
        elev = r[:, 1] / np.linalg.norm(r, axis=1)
        s = np.clip(elev / 0.5, 0.0, 1.0)[:, None].astype(np.float32)
        zen, hor = (np.asarray(c, np.float32) for c in scene.sky)
        colour[sky] = hor * (1 - s) + zen * s
    ppm = scene.pixels_per_metre
    for k, p in enumerate(scene.patches):
        sel = np.flatnonzero(index == k)
        if sel.size == 0:
            continue
        # Texture footprint of a fine pixel: Jacobian of pixel → plane coords
        # (the inverse of the plane → image homography, eqs. 9–13 form).
        Ginv = np.linalg.inv(p.texture_homography(fine))
        J = affine_from_homography(Ginv, np.stack([x[sel], y[sel]], 1)) * ppm
        tx, ty = ab[sel, 0] * ppm, ab[sel, 1] * ppm
        colour[sel] = _sample_anisotropic(textures[k], tx, ty, J) * p.shade
    img = colour.reshape(fine.height, fine.width, 3)
    img = cv2.resize(img, (camera.width, camera.height), interpolation=cv2.INTER_AREA)
    if scene.noise_sigma > 0:
        rng = np.random.default_rng(scene.seed + 1000 * (view_seed + 1))
        img = img + rng.normal(0.0, scene.noise_sigma, img.shape).astype(np.float32)
    image = np.clip(np.round(img), 0, 255).astype(np.uint8)
    return image, label_image(scene, camera)


# --------------------------------------------------------------------------- #
# Ground truth and the data_samples files
# --------------------------------------------------------------------------- #
def scene_truth(scene: Scene, labels=None) -> dict:
    """The ground truth of a scene as a JSON-ready dict (see ``docs/data_samples.md``).

    Parameters
    ----------
    scene : Scene
    labels : (labels_1, labels_2), optional
        Label images, to record each plane's share of the pixels.
    """
    R, t = scene.relative_pose
    K1, K2 = scene.camera1.K, scene.camera2.K
    P1, P2 = pair_projections(K1, K2, R, t)
    R1, t1 = scene.scene_to_camera1
    planes = []
    for k, p in enumerate(scene.patches):
        n, d = scene.plane_in_camera1(p)
        entry = {
            "id": p.plane_id, "name": p.name,
            "normal": n, "d": d,
            "H": scene.homography(p),
            "corners": p.corners @ R1.T + t1,
            "size": list(p.size),
        }
        if labels is not None:
            entry["pixel_share"] = [float(np.mean(lab == p.plane_id)) for lab in labels]
        planes.append(entry)
    # Interior angle of the corner: between the walls' directions away from the edge.
    walls = [p for p in scene.patches if p.name.startswith("wall")]
    cosang = float(walls[0].axis_u @ walls[1].axis_u)
    angle = float(np.degrees(np.arccos(np.clip(cosang, -1.0, 1.0))))
    rot_deg = float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))))
    return {
        "name": scene.name,
        "description": ("Synthetic building corner: two textured vertical walls and the "
                        "textured ground, rendered by hafpipe.render.scene."),
        "conventions": {
            "pixels": "pixel centres at integer coordinates, (0, 0) = centre of the "
                      "top-left pixel, x right, y down",
            "cameras": "x ≃ P X with X in camera-1 coordinates; P1 = K1 [I | 0], "
                       "P2 = K2 [R | t]; X2 = R X1 + t",
            "planes": "nᵀ X1 = d in camera-1 coordinates, ‖n‖ = 1, d > 0 (metres)",
            "homography": "x2 ≃ H x1 = K2 (R + t nᵀ/d) K1⁻¹ x1, H[2][2] = 1",
            "fundamental": "x2ᵀ F x1 = 0, ‖F‖ = 1",
            "labels": f"labels_i.png: plane id per pixel centre, {BACKGROUND_LABEL} = sky",
            "corners": "rectangle corners c0, c1, c2, c3 in camera-1 coordinates: "
                       "c0 + a (c1 − c0) + b (c3 − c0), 0 ≤ a, b ≤ 1",
        },
        "image_size": [scene.camera1.width, scene.camera1.height],
        "files": {"image_1": f"{scene.name}_1.png", "image_2": f"{scene.name}_2.png",
                  "camera_1": f"{scene.name}_1.P", "camera_2": f"{scene.name}_2.P",
                  "labels_1": "labels_1.png", "labels_2": "labels_2.png"},
        "K1": K1, "K2": K2, "R": R, "t": t,
        "P1": P1, "P2": P2,
        "F": fundamental_from_pose(K1, K2, R, t),
        "rotation_deg": rot_deg,
        "baseline": float(np.linalg.norm(t)),
        "wall_angle_deg": angle,
        "background_label": BACKGROUND_LABEL,
        "planes": planes,
        "scene_frame": {
            "description": "metres, Y up, ground Y = 0, corner edge on the Y axis; "
                           "X1 = R_scene X_scene + t_scene",
            "R_scene": R1, "t_scene": t1,
        },
        "render": {"seed": scene.seed, "supersampling": scene.supersampling,
                   "noise_sigma": scene.noise_sigma,
                   "texture_pixels_per_metre": scene.pixels_per_metre,
                   "texture_seeds": [p.seed for p in scene.patches]},
    }


def write_scene(out_dir, scene: Scene | None = None) -> list[Path]:
    """Render a scene and write its images, cameras, labels and truth.

    Files (``<name>`` is ``scene.name``, ``corner`` by default):
    ``<name>_1.png``, ``<name>_2.png`` (colour images), ``<name>_1.P``,
    ``<name>_2.P`` (Oxford-style cameras in camera-1 coordinates),
    ``labels_1.png``, ``labels_2.png`` (plane ids), ``truth.json``. All are
    written atomically; the same scene gives byte-identical files.

    Parameters
    ----------
    out_dir : str or Path
        Existing folder.
    scene : Scene, optional
        Default: :func:`corner_scene`.

    Returns
    -------
    list of Path
        The files written.
    """
    from ..io.atomic import write_image_atomic
    from ..io.cameras import write_camera
    from ..io.truth import save_truth

    out = Path(out_dir)
    scene = corner_scene() if scene is None else scene
    textures = patch_textures(scene)
    img1, lab1 = render_view(scene, scene.camera1, textures, view_seed=0)
    img2, lab2 = render_view(scene, scene.camera2, textures, view_seed=1)
    truth = scene_truth(scene, labels=(lab1, lab2))
    files = truth["files"]
    written = [
        write_image_atomic(out / files["image_1"], img1),
        write_image_atomic(out / files["image_2"], img2),
        write_camera(out / files["camera_1"], truth["P1"]),
        write_camera(out / files["camera_2"], truth["P2"]),
        write_image_atomic(out / files["labels_1"], lab1),
        write_image_atomic(out / files["labels_2"], lab2),
        save_truth(out / "truth.json", truth),
    ]
    return written
