"""``hafpipe eval planes`` — the main job end to end: the planes and normals
that ``hafpipe run`` finds from the images and cameras, against the planes
of a calibrated VGG sequence's 3D points.

Runs
----
Every consecutive calibrated pair ``<a>-<b>`` of the sequence
(:func:`hafpipe.datasets.vgg.read_sequence`: images and ``.P`` cameras) is
run by :func:`hafpipe.pipeline.run_pipeline` — the code of ``hafpipe run``,
with the given config preset — into ``<runs>/<a>-<b>/`` (through the
``normals`` stage, and ``render`` with ``render=True``). A rerun skips every
stage that is up to date, so a second evaluation costs seconds; ``force``
redoes them (needed after editing hafpipe's code: the fingerprints hold
its version, not its source). A pair whose run fails (e.g. no plane found,
exit code 3 of ``hafpipe run``) counts as finding nothing.

Ground truth
------------
Planes of the sequence's 3D points (``p3d``) by sequential RANSAC in 3D
(:func:`hafpipe.datasets.vgg_truth.fit_world_planes`): inlier threshold
``plane_threshold`` (0.03) × the scene scale (median distance of the 3D
points to their median), least-squares refit, planes of at least
``plane_min_points`` (20) points and ``plane_min_angle_deg`` (20°) apart;
fitted once per sequence, so that a plane has the same name ``P<k>`` in
every pair (the names of ``eval vgg``). A plane is *scored* when it has at
least ``min_points`` (60) 3D points. In a pair, its ground-truth corners
are its 3D points seen in both views (nview-corners tracks) whose
reprojection is within ``corner_max_reprojection_px`` (3 px) of their
Harris corners in both (:func:`hafpipe.datasets.vgg_truth.pair_truth`); a
plane with fewer than ``min_corners`` (12) of them is not in view in that
pair and is left out. Its normal in camera-1 coordinates is
``n1 = R1 n`` (``d1 = d + n1ᵀ t1``, oriented to ``d1 > 0`` as the
pipeline's normals; R1 a reflection for the mirrored world frame of Model
House, :func:`hafpipe.datasets.vgg_truth.plane_in_camera`), its corners in
image 1 the projections of those 3D points by P1, its region in image 1
the convex hull of all its 3D points projected by P1, its H the
plane-induced homography of the cameras.

Scoring
-------
The support, matching (found / spurious: split, mixture, off-plane) and
coverage rules are those of :mod:`hafpipe.eval.planes_match`. Per scored
ground-truth plane and pair: found or not, the normal's angular error
(degrees, the pipeline's ``normals.json`` normal, from its best H; also
the error of the robust mean of its per-point AC normals), the coverage;
every spurious found plane with its reason. ``mean_normal_error_deg`` is
the mean over the found planes.

Outputs (:func:`run`, formatted by :mod:`hafpipe.eval.planes_report`):
``planes.md`` (with the headline figures re-scored at other support
thresholds, to show how much the verdict hangs on it), ``planes.csv`` (one
row per scored ground-truth plane and pair and per spurious plane) and ``planes.json`` (``per_plane``,
``spurious``, ``unscored``, ``pairs``, ``mean_normal_error_deg``,
``summary``, ``config``; docs/formats.md, "Evaluation outputs").
"""
from __future__ import annotations

import dataclasses
import json
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..datasets.vgg_truth import TruthOptions, plane_in_camera, read_truth
from ..errors import DegenerateConfigurationError, EstimationError, InputError
from ..progress import counted, steps_only
from .. import report
from . import planes_report
from .planes_match import FoundPlane, GroundTruthPlane, MatchOptions, match_planes

log = logging.getLogger(__name__)

__all__ = ["PlanesConfig", "PairRun", "PlanesResult", "pair_ground_truth", "found_planes",
           "pipeline_config", "evaluate", "run", "command_line"]


@dataclass(frozen=True)
class PlanesConfig(TruthOptions, MatchOptions):
    """Every setting of the evaluation (see the module docstring).

    The ground truth's settings come from
    :class:`hafpipe.datasets.vgg_truth.TruthOptions` (``plane_threshold``,
    ``plane_min_points``, ``plane_min_angle_deg``, ``max_planes``,
    ``corner_max_reprojection_px``, ``min_corners``, ``seed``), the
    matching thresholds from :class:`hafpipe.eval.planes_match.MatchOptions`
    (``support_px``, ``region_margin_px``, ``majority``).

    Attributes
    ----------
    preset : the pipeline's config preset name or TOML path, None for the defaults.
    overrides : ``section.key=value`` strings applied after the preset
        (``hafpipe run --set``).
    pairs : evaluate only the first this many consecutive pairs.
    min_points : 3D points a ground-truth plane needs to be scored.
    render : also run the ``render`` stage (pictures in each run folder).
    target_deg : the normal error a found plane should stay within (the
        issue's target; reported, not used by the scoring).
    """

    preset: str | None = None
    overrides: tuple = ()
    pairs: int | None = None
    min_points: int = 60
    render: bool = False
    target_deg: float = 2.0

    def __post_init__(self):
        if self.pairs is not None and (int(self.pairs) != self.pairs or self.pairs < 1):
            raise InputError(f"pairs must be a positive integer, got {self.pairs}")
        if int(self.min_points) != self.min_points or self.min_points < 3:
            raise InputError(f"min_points must be an integer ≥ 3, got {self.min_points}")
        for name in ("support_px", "region_margin_px", "target_deg"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= (0 if name == "region_margin_px" else 1e-12)):
                raise InputError(f"{name} must be a positive number, got {v}")
        if not 0 <= self.majority < 1:
            raise InputError(f"majority must be in [0, 1), got {self.majority}")

    def settings(self) -> dict:
        """The settings as a JSON-ready dict."""
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in dataclasses.fields(self)}


@dataclass
class PairRun:
    """One pair's run: its folder, whether it completed, and its found planes.

    ``seconds`` is the wall time of this evaluation's call (seconds when the
    stages were up to date), ``stage_seconds`` the stages' own times as their
    files record them (the cost of the run when it was made).
    """

    pair: str
    run_dir: Path
    ok: bool
    error: str | None = None
    n_matches: int | None = None
    n_found: int = 0
    seconds: float = 0.0
    stage_seconds: float | None = None


@dataclass
class PlanesResult:
    """Everything measured; :mod:`hafpipe.eval.planes_report` formats it."""

    sequence: str
    command: str
    world_planes: list
    config: PlanesConfig
    runs: list = field(default_factory=list)        # PairRun per pair
    per_plane: list = field(default_factory=list)   # dicts, with "pair"
    spurious: list = field(default_factory=list)
    unscored: list = field(default_factory=list)
    pipeline_config: dict = field(default_factory=dict)
    seconds: float = 0.0
    scored_inputs: list = field(default_factory=list, repr=False)  # (pair, found, planes)


# --------------------------------------------------------------------------
# ground truth of a pair
# --------------------------------------------------------------------------
def pair_ground_truth(gt, view1, view2, min_points: int = 60) -> list[GroundTruthPlane]:
    """The ground-truth planes of a pair in camera-1 coordinates.

    Parameters
    ----------
    gt : :class:`hafpipe.datasets.vgg_truth.SequenceTruth`.
    view1, view2 : a pair of its views.
    min_points : 3D points a plane needs to be scored.

    Returns
    -------
    list of :class:`~hafpipe.eval.planes_match.GroundTruthPlane`, one per
    world plane in view in the pair (``gt.options.min_corners`` corners).
    """
    truth = gt.pair(view1, view2)
    cam1 = gt.camera(view1)
    out = []
    for p in truth.planes:
        wp = gt.planes[p.index]
        n1, d1 = plane_in_camera(cam1, wp.n, wp.d)
        Xw = gt.X[wp.points]
        front = cam1.to_camera(Xw)[:, 2] > 0
        out.append(GroundTruthPlane(name=p.name, normal=n1, d=d1, H=p.H,
                                    corners1=cam1.project(gt.X[p.points]),
                                    region1=cam1.project(Xw[front]),
                                    n_world_points=len(wp.points),
                                    scored=len(wp.points) >= min_points))
    return out


# --------------------------------------------------------------------------
# a run folder's planes
# --------------------------------------------------------------------------
def found_planes(run_dir) -> tuple[list[FoundPlane], int, float]:
    """The planes a run reported, with their inliers, normals and regions.

    Parameters
    ----------
    run_dir : a run folder with ``summary.json`` and ``matches.npz`` (and
        ``normals.json`` for calibrated runs).

    Returns
    -------
    (list of :class:`~hafpipe.eval.planes_match.FoundPlane`, number of
    matches, the sum of the stages' recorded seconds)
    """
    from ..features.delaunay import delaunay_triangles
    from ..io.results import Normals
    from ..pipeline import Workspace
    from ..stages import match as match_stage
    from ..stages import summary as summary_stage

    ws = Workspace(Path(run_dir))
    s = summary_stage.load(ws)
    m = match_stage.load(ws)
    normals = {}
    if ws.exists("normals"):
        normals = {p["id"]: p for p in Normals.load(ws.verified("normals")).planes}
    factor = s.config.get("affine", {}).get("max_edge_factor", 4.0)
    out = []
    for p in s.planes:
        idx = np.asarray(p["inliers"], np.int64)
        x1 = m.x1[idx]
        nrm = normals.get(p["id"], {})
        vec = (lambda v: None if v is None else np.asarray(v, np.float64))
        out.append(FoundPlane(id=int(p["id"]), x1=x1, x2=m.x2[idx],
                              normal=vec(p.get("normal", nrm.get("normal"))),
                              normal_from_points=vec(nrm.get("normal_from_points")),
                              triangles=delaunay_triangles(x1, factor)))
    spent = float(sum(v for v in s.stage_seconds.values() if v is not None))
    return out, len(m.x1), spent


def _run_pair(view1, view2, run_dir, cfg, config: PlanesConfig, force: bool,
              progress) -> PairRun:
    """Run the pipeline on one pair; a failed estimation is a pair without planes."""
    from ..pipeline import run_pipeline

    name = f"{view1.id}-{view2.id}"
    t0 = time.perf_counter()
    try:
        run_pipeline(view1.image, view2.image, run_dir, cfg, cameras=(view1.P, view2.P),
                     overwrite=force, until=None if config.render else "normals",
                     progress=steps_only(progress))   # its bars, not its lines
    except (EstimationError, DegenerateConfigurationError) as exc:
        log.warning("pair %s: the run failed: %s", name, exc)
        if progress:
            progress(f"{name}: run failed: {exc}")
        return PairRun(name, Path(run_dir), ok=False, error=str(exc),
                       seconds=time.perf_counter() - t0)
    return PairRun(name, Path(run_dir), ok=True, seconds=time.perf_counter() - t0)


def pipeline_config(config: PlanesConfig, methods=None) -> dict:
    """The pipeline's configuration of the evaluation: the preset, then
    ``methods`` as ``estimate.methods``, then the overrides."""
    from ..config import load_config

    overrides = []
    if methods:
        overrides.append("estimate.methods=" + json.dumps(list(methods)))
    return load_config(config.preset, overrides + list(config.overrides))


def evaluate(data, methods=None, config: PlanesConfig = PlanesConfig(), *, runs_dir=None,
             command: str = "", force: bool = False, progress=None) -> PlanesResult:
    """Run the pipeline on every consecutive pair and score its planes.

    Parameters
    ----------
    data : sequence folder, or a
        :class:`~hafpipe.datasets.vgg_truth.SequenceTruth` already read
        (with the ground-truth settings of ``config``).
    methods : estimate methods of the pipeline (``estimate.methods``), None
        for the preset's.
    config : :class:`PlanesConfig`.
    runs_dir : folder of the run folders, one ``<a>-<b>`` per pair (None:
        a temporary folder, removed afterwards).
    command : the command line recorded in the report.
    force : redo every stage of every run.
    progress : optional ``progress(text)``;
        a :class:`hafpipe.progress.Progress` also hears
        ``step(done, total, "pairs", "pair")`` and the pipeline's steps.

    Returns
    -------
    PlanesResult

    Raises
    ------
    InputError
        Not a calibrated VGG sequence (what is missing is named), a bad
        configuration, or a bad image or camera file.
    """
    import tempfile

    from ..datasets.vgg_truth import SequenceTruth

    t_start = time.perf_counter()
    cfg = pipeline_config(config, methods)
    gt = data if isinstance(data, SequenceTruth) else read_truth(data, config, config.pairs)
    result = PlanesResult(sequence=gt.name, command=command, world_planes=gt.planes,
                          config=config, pipeline_config=cfg)
    tmp = tempfile.TemporaryDirectory(prefix="hafpipe-planes-") if runs_dir is None else None
    root = Path(tmp.name if tmp else runs_dir)
    try:
        for v1, v2 in counted(gt.view_pairs, progress, "pairs", "pair"):
            name = f"{v1.id}-{v2.id}"
            if progress:
                progress(f"{name}: running the pipeline into {root / name}")
            planes = pair_ground_truth(gt, v1, v2, config.min_points)
            pr = _run_pair(v1, v2, root / name, cfg, config, force, progress)
            found = []
            if pr.ok:
                found, pr.n_matches, pr.stage_seconds = found_planes(pr.run_dir)
                pr.n_found = len(found)
            matching = match_planes(found, planes, config)
            for key in ("per_plane", "spurious", "unscored"):
                getattr(result, key).extend({"pair": name, **r} for r in getattr(matching, key))
            result.runs.append(pr)
            result.scored_inputs.append((name, found, planes))
            if progress:
                nf = sum(r["found"] for r in matching.per_plane)
                progress(f"{name}: {nf}/{len(matching.per_plane)} ground-truth planes found, "
                         f"{len(matching.spurious)} spurious")
    finally:
        if tmp:
            tmp.cleanup()
    result.seconds = time.perf_counter() - t_start
    return result


def command_line(directory, out_dir, config: PlanesConfig, methods, json_path,
                 runs_dir=None) -> str:
    """The ``hafpipe eval planes`` command equivalent to the given parameters."""
    parts = ["hafpipe eval planes", str(directory), "--out", str(out_dir)]
    if config.preset:
        parts += ["--config", str(config.preset)]
    for o in config.overrides:
        parts += ["--set", o]
    if methods:
        parts += ["--methods", ",".join(methods)]
    if config.pairs:
        parts += ["--pairs", str(config.pairs)]
    if config.render:
        parts.append("--render")
    if runs_dir is not None:
        parts += ["--runs", str(runs_dir)]
    if json_path:
        parts += ["--json", str(json_path)]
    return " ".join(parts)


def run(directory, out_dir="docs/results", methods=None,
        config: PlanesConfig = PlanesConfig(), json_path=None, runs_dir=None,
        force: bool = False, progress=None) -> dict:
    """Evaluate a sequence and write ``planes.md``, ``planes.csv`` and the JSON.

    Parameters
    ----------
    directory : the sequence folder.
    out_dir : output folder; the run folders go to
        ``<out_dir>/cache/planes-<name>/<a>-<b>`` unless ``runs_dir`` is given.
    methods, config, force, progress : see :func:`evaluate`.
    json_path : the JSON's path (default ``<out_dir>/planes.json``).

    Returns
    -------
    dict of the paths written (``md``, ``csv``, ``json``).
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise InputError(f"sequence directory not found: {directory}")
    out = Path(out_dir)
    runs = Path(runs_dir) if runs_dir is not None else out / "cache" / f"planes-{directory.name}"
    cmd = command_line(directory, out_dir, config, methods, json_path, runs_dir)
    result = evaluate(directory, methods, config, runs_dir=runs, command=cmd, force=force,
                      progress=progress)
    return report.write_report(out, "planes", planes_report.markdown(result),
                               planes_report.csv_rows(result),
                               planes_report.json_summary(result), json_path)
