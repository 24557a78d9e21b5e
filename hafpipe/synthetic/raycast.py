"""Ray casting of a :class:`~hafpipe.synthetic.corner.Scene`: nearest rectangle hit, label images."""
from __future__ import annotations

import numpy as np

from .corner import Scene, SceneCamera

__all__ = ["BACKGROUND_LABEL", "ray_cast", "pixel_grid", "label_image"]

BACKGROUND_LABEL = 255
"""Label of pixels that see no plane (sky)."""


def ray_cast(scene: Scene, camera: SceneCamera, x: np.ndarray, y: np.ndarray):
    """Nearest patch hit by the rays through pixels (x, y).

    Parameters
    ----------
    scene : Scene
    camera : SceneCamera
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


def pixel_grid(camera: SceneCamera) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-centre coordinates (H, W) of the whole image."""
    return np.meshgrid(np.arange(camera.width, dtype=float),
                       np.arange(camera.height, dtype=float))


def label_image(scene: Scene, camera: SceneCamera) -> np.ndarray:
    """Plane id seen through each pixel centre.

    Parameters
    ----------
    scene : Scene
    camera : SceneCamera

    Returns
    -------
    (H, W) uint8
        ``plane_id`` of the nearest patch hit, :data:`BACKGROUND_LABEL` (255)
        for none.
    """
    x, y = pixel_grid(camera)
    index, _, _ = ray_cast(scene, camera, x, y)
    ids = np.array([p.plane_id for p in scene.patches] + [BACKGROUND_LABEL], dtype=np.uint8)
    return ids[index].reshape(camera.height, camera.width)
