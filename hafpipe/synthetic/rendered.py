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

Modules: :mod:`.corner` (cameras, rectangles, :func:`corner_scene`),
:mod:`.raycast` (nearest hit, label images), :mod:`.textures` (procedural
textures and their filtered sampling), :mod:`.model` (the camera and plane
model shared with :mod:`.planes`); this one renders views, builds the truth
and writes the sample (every public name is importable from here).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..geometry import affine_from_homography, fundamental_from_pose
from ..geometry.cameras import pair_projections
from .corner import Patch, Scene, SceneCamera, corner_scene
from .raycast import BACKGROUND_LABEL, label_image, pixel_grid, ray_cast
from .textures import _sample_anisotropic, patch_textures, procedural_texture, texture_shape

__all__ = ["SceneCamera", "Patch", "Scene", "corner_scene", "BACKGROUND_LABEL", "ray_cast",
           "pixel_grid", "label_image", "procedural_texture", "texture_shape",
           "patch_textures", "render_view", "scene_truth", "write_scene"]


def render_view(scene: Scene, camera: SceneCamera, textures=None, view_seed: int = 0):
    """Render one view of the scene.

    Parameters
    ----------
    scene : Scene
    camera : SceneCamera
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
                        "textured ground, rendered by hafpipe.synthetic.rendered."),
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
