"""The building-corner scene of ``data_samples/``: cameras, textured rectangles, truth geometry.

*Scene frame*: metres, Y up, the ground is ``Y = 0``, the corner edge is the
Y axis; the building fills the wedge between the two wall directions.
*Camera frame*: x right, y down, z forward; ``X_cam = R_i X_scene + t_i``.
The camera and plane model is :mod:`hafpipe.synthetic.model`, shared with
the random plane scenes of :mod:`hafpipe.synthetic.planes`.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..geometry import homography_from_plane
from ..io.cameras import projection_matrix
from .model import intrinsics, look_at, plane_in_camera, two_view_pose

__all__ = ["SceneCamera", "Patch", "Scene", "corner_scene"]


@dataclass(frozen=True)
class SceneCamera:
    """A pinhole camera of the rendered scene: ``x ≃ K (R X + t)`` for scene points X.

    Unlike :class:`hafpipe.geometry.cameras.Camera` (a validated K, R, t) it
    carries the image size the renderer needs.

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
        """(3,) camera centre in the scene frame, ``−Rᵀ t``."""
        return -self.R.T @ self.t

    @property
    def P(self) -> np.ndarray:
        """(3, 4) projection matrix of scene points."""
        return projection_matrix(self.K, self.R, self.t)

    def supersampled(self, factor: int) -> "SceneCamera":
        """The same camera on a ``factor``× finer pixel grid.

        With pixel centres at integers, fine pixel ``x'`` relates to coarse
        ``x`` by ``x' = factor·x + (factor − 1)/2``; averaging each
        factor×factor block of the fine image gives the coarse pixel.

        Parameters
        ----------
        factor : int

        Returns
        -------
        SceneCamera
        """
        s, o = float(factor), (factor - 1) / 2.0
        S = np.array([[s, 0.0, o], [0.0, s, o], [0.0, 0.0, 1.0]])
        return replace(self, K=S @ self.K, width=self.width * factor,
                       height=self.height * factor)

    def rays(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Scene-frame directions of the rays through pixels.

        Parameters
        ----------
        x, y : arrays of equal shape (M elements), pixel coordinates.

        Returns
        -------
        (M, 3) float64 directions ``Rᵀ K⁻¹ [x, y, 1]ᵀ`` (unit camera-frame z).
        """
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
        """(3,) unit normal ``axis_u × axis_v`` (scene frame)."""
        return np.cross(self.axis_u, self.axis_v)

    @property
    def corners(self) -> np.ndarray:
        """(4, 3) corners in order origin, +u, +u+v, +v."""
        Lu, Lv = self.size
        u, v = self.axis_u * Lu, self.axis_v * Lv
        return np.stack([self.origin, self.origin + u, self.origin + u + v, self.origin + v])

    def texture_homography(self, camera: SceneCamera) -> np.ndarray:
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
    camera1, camera2 : SceneCamera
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
    camera1: SceneCamera
    camera2: SceneCamera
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
        return two_view_pose(self.camera1.R, self.camera1.t, self.camera2.R, self.camera2.t)

    def plane_in_camera1(self, patch: Patch) -> tuple[np.ndarray, float]:
        """(n, d) with ``nᵀ X1 = d``, ‖n‖ = 1 and d > 0, in camera-1 coordinates."""
        return plane_in_camera(self.camera1.R, self.camera1.t, patch.normal, patch.origin)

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
        K = intrinsics(f, cx, cy)
        cams.append(SceneCamera(K=K, R=R, t=-R @ centre, width=image_size[0], height=image_size[1]))
    return Scene(patches=(*walls, ground), camera1=cams[0], camera2=cams[1],
                 wall_angle_deg=float(wall_angle_deg), pixels_per_metre=pixels_per_metre,
                 supersampling=supersampling, noise_sigma=noise_sigma, seed=seed)
