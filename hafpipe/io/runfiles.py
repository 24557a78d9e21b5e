"""The run folder's files as typed, validated containers.

One frozen dataclass per stage file (layouts in ``docs/formats.md``); the
inputs and the array files are here, the JSON results (and the per-point
normals) in :mod:`hafpipe.io.results`, their common base in
:mod:`hafpipe.io.containers`:

=====================  =====================  ===============================
file                   container              written by
=====================  =====================  ===============================
``inputs.json``        :class:`RunInputs`     ``match`` / ``run``
``matches.npz``        :class:`MatchSet`      ``match``
``fundamental.npz``    :class:`Fundamental`   ``fundamental``
``planes.npz``         :class:`Planes`        ``segment``
``affines.npz``        :class:`AffineSet`     ``affine``
``estimates.json``     :class:`~hafpipe.io.results.Estimates`     ``estimate``
``normals.json``       :class:`~hafpipe.io.results.Normals`       ``normals``
``point_normals.npz``  :class:`~hafpipe.io.results.PointNormals`  ``normals``
``render/render.json`` :class:`~hafpipe.io.results.RenderFiles`   ``render``
``summary.json``       :class:`~hafpipe.io.results.Summary`       ``summary``
``report.html``        :class:`~hafpipe.io.results.ReportPage`    ``report``
=====================  =====================  ===============================

Each validates its arrays on construction (shapes, dtypes, finiteness where
the format promises it), ``save(path)`` writes the file atomically through
:mod:`hafpipe.io.schema` field for field as the format has always been laid
out (same names, order and dtypes: the bytes do not change), and
``load(path)`` reads and checks it (:class:`~hafpipe.errors.InputError` on a
foreign, newer or malformed file). ``fingerprint`` and ``seconds`` are filled
in by the runner (:mod:`hafpipe.pipeline.runner`) before saving.

Every container also answers ``c["name"]`` (and ``c.get``, ``"name" in c``,
``dict(c)``) with its fields, the form of the dicts the files used to be
read into, so that callers can move to attributes one at a time.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..types import as_finite_array, as_points
from .containers import FieldAccess, _array, _meta, _save_npz, _seconds, _set, _vector
from .schema import load_json, load_npz, save_json

__all__ = ["FieldAccess", "RunInputs", "MatchSet", "Fundamental", "Planes", "AffineSet",
           "INPUTS_KIND", "CONFIG_KIND"]

INPUTS_KIND = "hafpipe.inputs"
CONFIG_KIND = "hafpipe.config"


# -- inputs.json --------------------------------------------------------------

@dataclass(frozen=True)
class RunInputs(FieldAccess):
    """What a run is about (``inputs.json``).

    Attributes
    ----------
    image1, image2 : dict
        ``{path, sha256, width, height, exif}`` of each image; ``exif`` is
        what its EXIF tags say of the camera (``{focal_px, focal_from, make,
        model, orientation, focal_35mm, focal_mm, warnings}``,
        :class:`hafpipe.io.exif.ExifFocal`) or None (no EXIF; absent in files
        of earlier hafpipes).
    cameras : dict or None
        ``{files, P1, P2}``: the ``.P`` files and their 3×4 matrices.
    matches_file : dict or None
        ``{path, sha256}`` of external correspondences.
    focal : dict or None
        ``{option, values, px}``: ``--focal-px`` / ``--focal-35mm`` as given
        and the focal length of each image in pixels.
    fingerprint : str
        Hash of the fields above.
    """

    image1: dict
    image2: dict
    cameras: dict | None = None
    matches_file: dict | None = None
    focal: dict | None = None
    fingerprint: str | None = None

    def keys(self):
        """The file's fields, None values included (as stored)."""
        return ["image1", "image2", "cameras", "matches_file", "focal", "fingerprint"]

    def exif_focals(self) -> list:
        """The EXIF focal length (px) of image 1 and image 2, None where unknown."""
        return [(im.get("exif") or {}).get("focal_px") for im in (self.image1, self.image2)]

    def as_dict(self) -> dict:
        """The file's content (without ``kind``/``format_version``), in file order."""
        return {k: getattr(self, k) for k in self.keys()}

    def image_path(self, i: int) -> str:
        """Path of image ``i`` (1 or 2)."""
        return (self.image1 if i == 1 else self.image2)["path"]

    def save(self, path) -> Path:
        """Write ``inputs.json``."""
        return save_json(path, INPUTS_KIND, 1, self.as_dict())

    @classmethod
    def load(cls, path) -> "RunInputs":
        """Read ``inputs.json``."""
        doc = load_json(path, INPUTS_KIND, 1)
        return cls(image1=doc["image1"], image2=doc["image2"], cameras=doc.get("cameras"),
                   matches_file=doc.get("matches_file"), focal=doc.get("focal"),
                   fingerprint=doc.get("fingerprint"))


# -- matches.npz --------------------------------------------------------------

@dataclass(frozen=True)
class MatchSet(FieldAccess):
    """The putative correspondences of a run (``matches.npz``).

    Attributes
    ----------
    x1, x2 : (N, 2) float64
        Finite pixel coordinates in image 1 and 2.
    A : (N, 2, 2) float64
        The matcher's affine frame of each match, NaN where none.
    ratio : (N,) float64
        Lowe ratio (0 for external matches).
    size1 : (N,) float64
        Keypoint diameter in image 1 (px), NaN where unknown.
    labels : (N,) int64
        Labels of an external file, −1 where none.
    source : str
        ``asift``/``sift``/``file``.
    pixel_scale : float
        How many original pixels one pixel of the images as matched is
        (≥ 1): the larger of the two images' factors ``long side /
        match.max_image_side`` when they were matched downscaled, else 1
        (and 1 for external files). The later stages' pixel thresholds are
        multiplied by it. Files without it read as 1.
    on_demand : dict or None
        The matching-on-demand record of ASIFT matching
        (:func:`hafpipe.features.on_demand.match_on_demand`: ``escalated``,
        ``min_inliers``, ``levels``); None for external matches and files
        written before it existed.
    fingerprint : str or None; seconds : float or None
    """

    KIND = "hafpipe.matches"
    FORMAT_VERSION = 1

    x1: np.ndarray
    x2: np.ndarray
    A: np.ndarray
    ratio: np.ndarray
    size1: np.ndarray
    labels: np.ndarray
    source: str
    pixel_scale: float = 1.0
    on_demand: dict | None = None
    fingerprint: str | None = None
    seconds: float | None = None

    def __post_init__(self):
        scale = float(self.pixel_scale)
        if not (math.isfinite(scale) and scale >= 1.0):
            raise InputError(f"matches pixel_scale must be a finite number ≥ 1, got {scale}")
        object.__setattr__(self, "pixel_scale", scale)
        x1 = as_points(self.x1, "x1")
        n = x1.shape[0]
        _set(self, x1=x1, x2=as_points(self.x2, "x2", n=n),
             A=_array(self.A, "A", (n, 2, 2)),
             ratio=_vector(self.ratio, "ratio", n, np.float64),
             size1=_vector(self.size1, "size1", n, np.float64),
             labels=_vector(self.labels, "labels", n, np.int64), source=str(self.source))

    def __len__(self) -> int:
        return self.x1.shape[0]

    def save(self, path) -> Path:
        """Write ``matches.npz``."""
        # pixel_scale only when it is not 1, so that files of full-size
        # matching keep their bytes.
        extra = {} if self.pixel_scale == 1.0 else {"pixel_scale": np.float64(self.pixel_scale)}
        if self.on_demand is not None:
            extra["on_demand"] = json.dumps(self.on_demand)
        return _save_npz(self, path, source=self.source, **_seconds(self.seconds), x1=self.x1,
                         x2=self.x2, A=self.A, ratio=self.ratio, size1=self.size1,
                         labels=self.labels, **extra)

    @classmethod
    def load(cls, path) -> "MatchSet":
        """Read ``matches.npz``."""
        d = load_npz(path, cls.KIND, cls.FORMAT_VERSION)
        return cls(x1=d["x1"], x2=d["x2"], A=d["A"], ratio=d["ratio"], size1=d["size1"],
                   labels=d["labels"], source=str(d["source"]),
                   pixel_scale=float(d["pixel_scale"]) if "pixel_scale" in d else 1.0,
                   on_demand=json.loads(str(d["on_demand"])) if "on_demand" in d else None,
                   **_meta(d))

    def threshold(self, px: float) -> float:
        """A pixel threshold of the config in original pixels: ``px × pixel_scale``."""
        return float(px) * self.pixel_scale


# -- fundamental.npz ----------------------------------------------------------

@dataclass(frozen=True)
class Fundamental(FieldAccess):
    """The epipolar geometry of a run (``fundamental.npz``).

    Attributes
    ----------
    F : (3, 3) float64
        Unit Frobenius norm, ``x2ᵀ F x1 = 0``.
    inliers : (N,) bool
        Matches within the threshold (Sampson distance).
    source : str
        ``cameras``, ``magsac`` or ``ransac8``.
    calibrated : bool
        Whether ``K1``, ``K2``, ``R``, ``t`` (X2 = R X1 + t) are known.
    K1, K2, R : (3, 3) float64 or None; t : (3,) float64 or None
    calibration_source : str or None
        Where K came from: ``cameras`` (``.P`` files), ``config``
        (``[cameras] K1``), ``focal option`` (``--focal-px`` /
        ``--focal-35mm``) or ``exif``; None when uncalibrated. A file
        without it (written before it existed) reads as ``cameras`` when F
        came from the cameras, else ``config`` (the only other source then).
    model : str or None
        The scene model the matches support: ``"planar"`` (one plane
        explains them: F is not determined by the matches) or ``"general"``
        (:func:`hafpipe.stages.fundamental.scene_model`); None in a file
        written before the decision existed (read as ``"general"`` by the
        later stages).
    evidence : dict or None
        The decision's evidence (JSON-ready: inlier counts, shares, GRIC
        scores, the rule that decided; see ``scene_model``).
    plane_H : (3, 3) float64 or None
        The dominant homography of the decision (x2 ≃ H x1, pixels), when
        one was found.
    fingerprint : str or None; seconds : float or None
    """

    KIND = "hafpipe.fundamental"
    FORMAT_VERSION = 1
    #: The values of :attr:`calibration_source`.
    CALIBRATION_SOURCES = ("cameras", "config", "focal option", "exif")

    F: np.ndarray
    inliers: np.ndarray
    source: str
    calibrated: bool
    K1: np.ndarray | None = None
    K2: np.ndarray | None = None
    R: np.ndarray | None = None
    t: np.ndarray | None = None
    calibration_source: str | None = None
    model: str | None = None
    evidence: dict | None = None
    plane_H: np.ndarray | None = None
    fingerprint: str | None = None
    seconds: float | None = None

    #: The values of :attr:`model`.
    MODELS = ("planar", "general")

    def __post_init__(self):
        if self.model is not None and self.model not in self.MODELS:
            raise InputError(f"model must be one of {', '.join(self.MODELS)}, got {self.model!r}")
        if self.plane_H is not None:
            _set(self, plane_H=as_finite_array(self.plane_H, "plane_H", (3, 3)))
        inl = np.asarray(self.inliers)
        if inl.ndim != 1 or inl.dtype != np.bool_:
            raise InputError(f"inliers must be a 1-d bool array, got {inl.dtype} {inl.shape}")
        calib = (self.K1, self.K2, self.R, self.t)
        calibrated = bool(self.calibrated)
        if calibrated and any(v is None for v in calib):
            raise InputError("a calibrated Fundamental needs K1, K2, R and t")
        _set(self, F=as_finite_array(self.F, "F", (3, 3)), inliers=inl, source=str(self.source),
             calibrated=calibrated)
        if calibrated:
            _set(self, K1=as_finite_array(self.K1, "K1", (3, 3)),
                 K2=as_finite_array(self.K2, "K2", (3, 3)),
                 R=as_finite_array(self.R, "R", (3, 3)),
                 t=as_finite_array(np.asarray(self.t, dtype=np.float64).reshape(-1), "t", (3,)))
            how = self.calibration_source
            if how is None:   # the sources before calibration_source existed
                how = "cameras" if self.source == "cameras" else "config"
            if how not in self.CALIBRATION_SOURCES:
                raise InputError(f"calibration_source must be one of "
                                 f"{', '.join(self.CALIBRATION_SOURCES)}, got {how!r}")
            _set(self, calibration_source=str(how))
        else:
            _set(self, K1=None, K2=None, R=None, t=None, calibration_source=None)

    @property
    def calibration(self):
        """``(K1, K2, R, t)``, or None for an uncalibrated run."""
        return (self.K1, self.K2, self.R, self.t) if self.calibrated else None

    @property
    def f_undetermined(self) -> bool:
        """Whether F is not to be trusted: a planar scene whose F was
        estimated from the matches (from the cameras, F is exact whatever
        the scene)."""
        return self.model == "planar" and self.source != "cameras"

    def save(self, path) -> Path:
        """Write ``fundamental.npz``."""
        arrays = dict(F=self.F, inliers=self.inliers, source=self.source, **_seconds(self.seconds),
                      calibrated=self.calibrated)
        if self.calibrated:
            arrays.update(K1=self.K1, K2=self.K2, R=self.R, t=self.t,
                          calibration_source=self.calibration_source)
        if self.model is not None:
            arrays.update(model=self.model, evidence=json.dumps(self.evidence or {}))
        if self.plane_H is not None:
            arrays.update(plane_H=self.plane_H)
        return _save_npz(self, path, **arrays)

    @classmethod
    def load(cls, path) -> "Fundamental":
        """Read ``fundamental.npz``."""
        d = load_npz(path, cls.KIND, cls.FORMAT_VERSION)
        calibrated = bool(d["calibrated"])
        calib = {k: d[k] for k in ("K1", "K2", "R", "t")} if calibrated else {}
        if calibrated and "calibration_source" in d:
            calib["calibration_source"] = str(d["calibration_source"])
        model = {}
        if "model" in d:
            model = dict(model=str(d["model"]), evidence=json.loads(str(d["evidence"])))
        if "plane_H" in d:
            model["plane_H"] = d["plane_H"]
        return cls(F=d["F"], inliers=d["inliers"], source=str(d["source"]),
                   calibrated=calibrated, **calib, **model, **_meta(d))


# -- planes.npz ---------------------------------------------------------------

@dataclass(frozen=True)
class Planes(FieldAccess):
    """The plane segmentation of a run (``planes.npz``).

    Attributes
    ----------
    labels : (N,) int64
        Plane of each match, 0…K−1 by decreasing support, −1 for none.
    H : (K, 3, 3) float64
        The segmentation homography of each plane.
    min_support : int
        The smallest plane size the segmentation accepted.
    fingerprint : str or None; seconds : float or None
    """

    KIND = "hafpipe.planes"
    FORMAT_VERSION = 1

    labels: np.ndarray
    H: np.ndarray
    min_support: int
    fingerprint: str | None = None
    seconds: float | None = None

    def __post_init__(self):
        labels = np.asarray(self.labels)
        if labels.ndim != 1:
            raise InputError(f"labels must be 1-d, got shape {labels.shape}")
        H = _array(self.H, "H", (None, 3, 3))
        if labels.size and labels.max() >= len(H):
            raise InputError(f"labels refer to plane {labels.max()} of {len(H)}")
        _set(self, labels=labels.astype(np.int64, copy=False), H=H,
             min_support=int(self.min_support))

    def __len__(self) -> int:
        """The number of planes."""
        return len(self.H)

    def members(self, k: int) -> np.ndarray:
        """Indices of the matches on plane ``k``."""
        return np.nonzero(self.labels == k)[0]

    def save(self, path) -> Path:
        """Write ``planes.npz``."""
        return _save_npz(self, path, labels=self.labels, H=self.H, **_seconds(self.seconds),
                         min_support=self.min_support)

    @classmethod
    def load(cls, path) -> "Planes":
        """Read ``planes.npz``."""
        d = load_npz(path, cls.KIND, cls.FORMAT_VERSION)
        return cls(labels=d["labels"], H=d["H"], min_support=int(d["min_support"]), **_meta(d))


# -- affines.npz --------------------------------------------------------------

@dataclass(frozen=True)
class AffineSet(FieldAccess):
    """Affine correspondences of a run, one row per AC (``affines.npz``).

    Attributes
    ----------
    point : (M,) int64
        The match each AC belongs to.
    A : (M, 2, 2) float64
        The affine (∂x2/∂x1).
    x2 : (M, 2) float64
        Its point in image 2 (refined for refined ACs).
    source : (M,) int64
        Index into ``source_names``.
    quality : (M,) float64
        NCC (refined), 1 − relative spread (Delaunay), NaN (ASIFT).
    triangles : (T, 3) int64
        Delaunay triangles of every plane (indices into the matches).
    triangle_plane : (T,) int64
        The plane of each triangle.
    source_names : tuple of str
        The AC sources, ``source`` indexes them.
    fingerprint : str or None; seconds : float or None
    """

    KIND = "hafpipe.affines"
    FORMAT_VERSION = 1

    point: np.ndarray
    A: np.ndarray
    x2: np.ndarray
    source: np.ndarray
    quality: np.ndarray
    triangles: np.ndarray
    triangle_plane: np.ndarray
    source_names: tuple = ()
    fingerprint: str | None = None
    seconds: float | None = None

    def __post_init__(self):
        point = np.asarray(self.point)
        m = point.shape[0] if point.ndim == 1 else -1
        tri = _array(self.triangles, "triangles", (None, 3), np.int64)
        _set(self, point=_vector(point, "point", m, np.int64),
             A=_array(self.A, "A", (m, 2, 2)), x2=_array(self.x2, "x2", (m, 2)),
             source=_vector(self.source, "source", m, np.int64),
             quality=_vector(self.quality, "quality", m, np.float64), triangles=tri,
             triangle_plane=_vector(self.triangle_plane, "triangle_plane", len(tri), np.int64),
             source_names=tuple(str(s) for s in self.source_names))
        if m and (self.source.min() < 0 or self.source.max() >= len(self.source_names)):
            raise InputError("source ids outside source_names")

    def __len__(self) -> int:
        return len(self.point)

    def present(self) -> set[str]:
        """The sources that have at least one AC."""
        return {self.source_names[i] for i in np.unique(self.source)}

    def plane_triangles(self) -> dict[int, np.ndarray]:
        """Plane id → its Delaunay triangles (T_k, 3)."""
        return {int(k): self.triangles[self.triangle_plane == k]
                for k in np.unique(self.triangle_plane)}

    def save(self, path) -> Path:
        """Write ``affines.npz``."""
        return _save_npz(self, path, source_names=np.array(self.source_names),
                         triangles=self.triangles, triangle_plane=self.triangle_plane,
                         **_seconds(self.seconds), point=self.point, A=self.A,
                         source=self.source, quality=self.quality, x2=self.x2)

    @classmethod
    def load(cls, path) -> "AffineSet":
        """Read ``affines.npz``."""
        d = load_npz(path, cls.KIND, cls.FORMAT_VERSION)
        return cls(point=d["point"], A=d["A"], x2=d["x2"], source=d["source"],
                   quality=d["quality"], triangles=d["triangles"],
                   triangle_plane=d["triangle_plane"],
                   source_names=tuple(str(s) for s in d["source_names"]), **_meta(d))
