"""The run's result files as typed containers: estimates, normals, render list, summary, report page.

The JSON stage files (and ``point_normals.npz``); the conventions are those
of :mod:`hafpipe.io.runfiles` (``save``/``load``, byte-identical layouts,
``fingerprint``/``seconds`` stamped by the runner, ``c["field"]`` access).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from .containers import FieldAccess, _array, _meta, _save_json, _save_npz, _set
from .atomic import write_text_atomic
from .schema import load_json, load_npz, save_json

__all__ = ["Estimates", "Normals", "PointNormals", "RenderFiles", "Summary", "ReportPage"]


@dataclass(frozen=True)
class Estimates(FieldAccess):
    """H of every plane by every method (``estimates.json``).

    Attributes
    ----------
    planes : list of dict
        ``{id, n_inliers, inliers, methods}``; ``methods[spec]`` holds ``H``
        (3×3 list or None), ``n_inliers``, ``rms_px``, ``median_px``,
        ``seconds``, ``affine_source``, the uncertainty fields ``cov`` (9×9
        of H/‖H‖_F, or None), ``cov_gauge``, ``cov_dof``, ``cov_sigma0``,
        ``cov_sigma0_from``, ``transfer_sigma_px`` (``{median, max}`` or
        None; :func:`hafpipe.stages.estimate.uncertainty_fields`) and, on
        failure, ``error``.
    fingerprint : str or None; seconds : float or None
    """

    KIND = "hafpipe.estimates"
    FORMAT_VERSION = 1

    planes: list = field(default_factory=list)
    fingerprint: str | None = None
    seconds: float | None = None

    def __post_init__(self):
        for p in self.planes:
            if not isinstance(p, dict) or not {"id", "inliers", "methods"} <= set(p):
                raise InputError("each estimates plane needs id, inliers and methods")

    def save(self, path) -> Path:
        """Write ``estimates.json``."""
        return _save_json(self, path, planes=self.planes)

    @classmethod
    def load(cls, path) -> "Estimates":
        """Read ``estimates.json``."""
        d = load_json(path, cls.KIND, cls.FORMAT_VERSION)
        return cls(planes=list(d["planes"]), **_meta(d))


@dataclass(frozen=True)
class Normals(FieldAccess):
    """Plane normals of a calibrated run (``normals.json``).

    Attributes
    ----------
    planes : list of dict
        ``{id, method, normal, d, normal_cov?, normal_sigma_deg?,
        affine_source, n_point_normals, normal_from_points?, spread_deg?,
        points_vs_H_deg?}`` (``normal_cov`` 3×3 radians², ``normal_sigma_deg``
        its RMS angle; None without a covariance of the method's H).
    plane_angles : list of dict
        ``{planes: [i, j], angle_deg}``.
    frame : str
        Coordinates of the normals (``"camera 1"``).
    fingerprint : str or None; seconds : float or None
    """

    KIND = "hafpipe.normals"
    FORMAT_VERSION = 1

    planes: list = field(default_factory=list)
    plane_angles: list = field(default_factory=list)
    frame: str = "camera 1"
    fingerprint: str | None = None
    seconds: float | None = None

    def by_id(self) -> dict[int, np.ndarray]:
        """Plane id → its normal (3,), for the planes that have one."""
        return {p["id"]: np.array(p["normal"]) for p in self.planes
                if p.get("normal") is not None}

    def save(self, path) -> Path:
        """Write ``normals.json``."""
        return _save_json(self, path, frame=self.frame, planes=self.planes,
                          plane_angles=self.plane_angles)

    @classmethod
    def load(cls, path) -> "Normals":
        """Read ``normals.json``."""
        d = load_json(path, cls.KIND, cls.FORMAT_VERSION)
        return cls(planes=list(d["planes"]), plane_angles=list(d["plane_angles"]),
                   frame=d["frame"], **_meta(d))


@dataclass(frozen=True)
class PointNormals(FieldAccess):
    """The normal from each match's AC (``point_normals.npz``).

    Attributes
    ----------
    normals : (N, 3) float64
        NaN off-plane or without an AC.
    fingerprint : str or None
        The normals stage's (same as ``normals.json``).
    """

    KIND = "hafpipe.point_normals"
    FORMAT_VERSION = 1

    normals: np.ndarray
    fingerprint: str | None = None

    def __post_init__(self):
        _set(self, normals=_array(self.normals, "normals", (None, 3)))

    def save(self, path) -> Path:
        """Write ``point_normals.npz``."""
        return _save_npz(self, path, normals=self.normals)

    @classmethod
    def load(cls, path) -> "PointNormals":
        """Read ``point_normals.npz``."""
        d = load_npz(path, cls.KIND, cls.FORMAT_VERSION)
        return cls(normals=d["normals"], fingerprint=str(d["fingerprint"]))


@dataclass(frozen=True)
class RenderFiles(FieldAccess):
    """What the render stage wrote (``render/render.json``).

    Attributes
    ----------
    files : list of str
        Names of the pictures and 3D files, relative to ``render/``.
    fingerprint : str or None; seconds : float or None
    """

    KIND = "hafpipe.render"
    FORMAT_VERSION = 1

    files: list = field(default_factory=list)
    fingerprint: str | None = None
    seconds: float | None = None

    def save(self, path) -> Path:
        """Write ``render/render.json``."""
        return _save_json(self, path, files=list(self.files))

    @classmethod
    def load(cls, path) -> "RenderFiles":
        """Read ``render/render.json``."""
        d = load_json(path, cls.KIND, cls.FORMAT_VERSION)
        return cls(files=list(d["files"]), **_meta(d))


@dataclass(frozen=True)
class Summary(FieldAccess):
    """What a user looks at first (``summary.json``); rewritten on every run.

    Attributes
    ----------
    inputs : dict
        ``inputs.json``'s content.
    n_matches : int; match_source : str
    fundamental : dict
        ``{F, source, n_inliers, model, evidence}``: ``model`` ``"planar"`` or
        ``"general"`` (the fundamental stage's scene model), ``evidence``
        its evidence (None in a run folder made before the decision).
    calibrated : bool; n_planes : int
    planes : list of dict
        ``{id, n_inliers, inliers, H: {spec: 3×3}, rms_px: {spec: px},
        normal?, normal_method?, uncertainty?}``; ``uncertainty`` is
        ``{method, normal_sigma_deg (or None), transfer_sigma_px: {median,
        max}}`` (:func:`hafpipe.stages.summary.plane_uncertainty`).
    stage_seconds : dict
        Each stage's ``seconds`` as stored in its file.
    wall_seconds : dict
        Wall time of each stage in the invocation that wrote the summary.
    config : dict
        The resolved configuration.
    warnings : list of str
        Suspicious results (:func:`hafpipe.diagnostics.run_warnings`):
        identical images, matches outside the images, normals from too
        little parallax or a degenerate F, unusable EXIF tags, focal lengths
        the matches contradict. Empty when nothing is suspicious.
    calibration : str or None
        Where K came from: ``cameras``, ``config``, ``focal option`` or
        ``exif``; None for an uncalibrated run.
    focal_check : dict or None
        ``{scale, ratio, ratio_given, determined}``
        (:class:`hafpipe.diagnostics.FocalFit`) for a calibrated run whose
        F was estimated; None otherwise.
    """

    KIND = "hafpipe.summary"
    FORMAT_VERSION = 1

    inputs: dict
    n_matches: int
    match_source: str
    fundamental: dict
    calibrated: bool
    n_planes: int
    planes: list
    stage_seconds: dict
    wall_seconds: dict
    config: dict
    warnings: list = field(default_factory=list)
    calibration: str | None = None
    focal_check: dict | None = None

    def save(self, path) -> Path:
        """Write ``summary.json``."""
        return save_json(path, self.KIND, self.FORMAT_VERSION,
                         {f.name: getattr(self, f.name) for f in dataclasses.fields(self)})

    @classmethod
    def load(cls, path) -> "Summary":
        """Read ``summary.json``."""
        d = load_json(path, cls.KIND, cls.FORMAT_VERSION)
        return cls(**{f.name: d[f.name] for f in dataclasses.fields(cls) if f.name in d})


@dataclass(frozen=True)
class ReportPage(FieldAccess):
    """The run's page (``report.html``): one self-contained HTML document.

    Not a JSON file: the page carries its kind and layout version in a
    ``<meta name="generator" content="hafpipe.report N">`` tag, which
    :meth:`load` checks. Rewritten on every run, as the summary it shows.

    Attributes
    ----------
    html : str
        The whole page (UTF-8 when written).
    """

    KIND = "hafpipe.report"
    FORMAT_VERSION = 1

    html: str

    @classmethod
    def generator_tag(cls) -> str:
        """The ``<meta>`` tag every page holds (kind and layout version)."""
        return f'<meta name="generator" content="{cls.KIND} {cls.FORMAT_VERSION}">'

    def save(self, path) -> Path:
        """Write ``report.html`` atomically."""
        return write_text_atomic(path, self.html)

    @classmethod
    def load(cls, path) -> "ReportPage":
        """Read ``report.html`` (InputError when it is not a page of this layout)."""
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"{path}: cannot read the report page: {exc}") from None
        if cls.generator_tag() not in text[:4096]:
            raise InputError(f"{path}: not a hafpipe report page of format "
                             f"{cls.FORMAT_VERSION}")
        return cls(html=text)
