"""Ground truth of a synthetic two-view scene (``truth.json``).

Written by :func:`hafpipe.synthetic.rendered.write_scene` (the bundled
``data_samples/truth.json``), read with :func:`load_truth`. Layout: a
versioned JSON document (kind ``hafpipe.scene_truth``, format version 1; see
``docs/data_samples.md``) with the intrinsics ``K1``, ``K2``, the relative
pose ``R``, ``t`` (``X2 = R X1 + t``), the cameras ``P1 = K1 [I | 0]``,
``P2 = K2 [R | t]``, the fundamental matrix ``F`` and a list of planes
(``id``, ``name``, ``normal``, ``d`` with ``nᵀ X1 = d``, ``H`` image 1 → 2,
``corners`` of the bounded rectangle in camera-1 coordinates).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from .schema import load_json, save_json

TRUTH_KIND = "hafpipe.scene_truth"
TRUTH_VERSION = 1


@dataclass(frozen=True)
class PlaneTruth:
    """One true plane of the scene.

    Attributes
    ----------
    id : int
        Its value in the label images.
    name : str
    normal : (3,) unit normal, camera-1 coordinates
    d : float
        ``normal · X1 = d``, d > 0.
    H : (3, 3)
        Homography image 1 → image 2 (``x2 ≃ H x1``), ``H[2, 2] = 1``.
    corners : (4, 3)
        Corners of the textured rectangle in camera-1 coordinates.
    pixel_share : (float, float) or None
        Share of the pixels of image 1 and image 2 labelled with ``id``.
    """

    id: int
    name: str
    normal: np.ndarray
    d: float
    H: np.ndarray
    corners: np.ndarray
    pixel_share: tuple[float, float] | None = None


@dataclass(frozen=True)
class SceneTruth:
    """The ground truth of a calibrated synthetic pair.

    Attributes
    ----------
    image_size : (width, height)
    K1, K2, R : (3, 3)
    t : (3,)
    P1, P2 : (3, 4)
    F : (3, 3)
    planes : tuple of PlaneTruth
    wall_angle_deg : float or None
    background_label : int
        Label-image value of pixels that see no plane.
    files : dict
        File names (relative to the truth file's folder) by role:
        ``image_1``, ``image_2``, ``camera_1``, ``camera_2``, ``labels_1``,
        ``labels_2``.
    folder : Path or None
        Folder of the truth file (to resolve ``files``).
    extra : dict
        Everything else stored in the file (conventions, scene frame, render
        parameters).
    """

    image_size: tuple[int, int]
    K1: np.ndarray
    K2: np.ndarray
    R: np.ndarray
    t: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    F: np.ndarray
    planes: tuple[PlaneTruth, ...]
    wall_angle_deg: float | None = None
    background_label: int = 255
    files: dict = field(default_factory=dict)
    folder: Path | None = None
    extra: dict = field(default_factory=dict, repr=False)

    def plane(self, plane_id: int) -> PlaneTruth:
        """The plane with label ``plane_id``."""
        for p in self.planes:
            if p.id == plane_id:
                return p
        raise InputError(f"no plane with id {plane_id} (ids: {[p.id for p in self.planes]})")

    def path(self, role: str) -> Path:
        """Absolute path of one of ``files`` (e.g. ``"image_1"``)."""
        if role not in self.files:
            raise InputError(f"truth lists no {role!r} file (has {sorted(self.files)})")
        return (self.folder or Path(".")) / self.files[role]


def _array(path, obj: dict, key: str, shape: tuple[int, ...], where: str = "") -> np.ndarray:
    if key not in obj:
        raise InputError(f"{path}: field {where}{key!r} missing")
    try:
        a = np.asarray(obj[key], dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{path}: field {where}{key!r} is not a numeric array") from None
    if a.shape != shape:
        raise InputError(f"{path}: field {where}{key!r} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{path}: field {where}{key!r} contains NaN or inf")
    return a


def load_truth(path) -> SceneTruth:
    """Read and validate a ``truth.json`` file.

    Checks shapes and finiteness of every matrix (not the geometric
    consistency, which the tests of ``data_samples`` check).

    Raises
    ------
    InputError
        Missing/corrupt file, wrong kind or version, missing fields, wrong
        shapes, NaN/inf.
    """
    path = Path(path)
    doc = load_json(path, TRUTH_KIND, TRUTH_VERSION)
    data = dict(doc.data)
    mats = {k: _array(path, data, k, s) for k, s in
            (("K1", (3, 3)), ("K2", (3, 3)), ("R", (3, 3)), ("t", (3,)), ("P1", (3, 4)),
             ("P2", (3, 4)), ("F", (3, 3)))}
    size = _array(path, data, "image_size", (2,))
    planes_raw = data.get("planes")
    if not isinstance(planes_raw, list) or not planes_raw:
        raise InputError(f"{path}: field 'planes' must be a non-empty list")
    planes = []
    for i, p in enumerate(planes_raw):
        if not isinstance(p, dict):
            raise InputError(f"{path}: planes[{i}] is not an object")
        where = f"planes[{i}]."
        try:
            pid, name, d = int(p["id"]), str(p["name"]), float(p["d"])
        except KeyError as exc:
            raise InputError(f"{path}: field {where}{exc.args[0]!r} missing") from None
        except (TypeError, ValueError):
            raise InputError(f"{path}: {where}id/name/d have wrong types") from None
        share = p.get("pixel_share")
        planes.append(PlaneTruth(
            id=pid, name=name, d=d,
            normal=_array(path, p, "normal", (3,), where),
            H=_array(path, p, "H", (3, 3), where),
            corners=_array(path, p, "corners", (4, 3), where),
            pixel_share=None if share is None else tuple(float(s) for s in share)))
    known = {"K1", "K2", "R", "t", "P1", "P2", "F", "image_size", "planes", "wall_angle_deg",
             "background_label", "files"}
    files = data.get("files", {})
    if not isinstance(files, dict):
        raise InputError(f"{path}: field 'files' must be an object")
    wall = data.get("wall_angle_deg")
    return SceneTruth(
        image_size=(int(size[0]), int(size[1])), planes=tuple(planes),
        wall_angle_deg=None if wall is None else float(wall),
        background_label=int(data.get("background_label", 255)),
        files={str(k): str(v) for k, v in files.items()}, folder=path.parent,
        extra={k: v for k, v in data.items() if k not in known}, **mats)


def save_truth(path, truth: dict) -> Path:
    """Write a truth dict (as made by :func:`hafpipe.synthetic.rendered.scene_truth`)."""
    return save_json(path, TRUTH_KIND, TRUTH_VERSION, truth)
