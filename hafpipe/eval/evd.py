"""``hafpipe eval evd`` — wide baseline: ``hafpipe run`` on the extreme-view
EVD pairs (MODS, Mishkin–Matas–Perdoch 2015), with OpenCV's own ASIFT as a
peer in the same run.

Runs
----
Every pair (:func:`hafpipe.datasets.evd.find_pairs`) is run by
:func:`hafpipe.pipeline.run_pipeline` — the code of ``hafpipe run A B``,
uncalibrated unless the images carry EXIF focal lengths, with the given
config preset and overrides — through the ``estimate`` stage into
``<runs>/<pair>/`` (a temporary folder unless ``runs_dir`` is given; a
reused run folder skips its up-to-date stages, so its time is then the
skip's). A run that ends without a plane (NoPlaneError, exit code 3 of
``hafpipe run``) or on an estimation error counts as unsolved, with its
message.

The H scored
------------
hafpipe's answer for a pair is **the H of its largest plane** (plane 0:
the segment stage numbers planes by decreasing support), **from the method
the normals stage would use** (:func:`hafpipe.stages.estimate.best_method`:
haf, ha, 3pt, magsac, opencv, … the first present). The ground truth is
never used to choose a plane or a method. For diagnosis the report also
gives the smallest error over every (plane, method) of the run (``oracle``:
not the score).

Score
-----
The mean transfer error ``mean ‖H(x_A) − x_B‖`` over the pair's verified
(label 1) correspondences; the pair is *solved* when it is at most
``solved_px`` (5 px, :data:`hafpipe.datasets.evd.SOLVED_PX`). Time: the
wall time of the pipeline call; the baseline's
(:func:`hafpipe.eval.evd_baseline.opencv_asift_magsac`) its own wall time.

Outputs (:func:`run`, formatted by :mod:`hafpipe.eval.evd_report`):
``evd.md``, ``evd.csv`` (one row per pair and system) and ``evd.json``.
"""
from __future__ import annotations

import dataclasses
import logging
import math
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import report
from ..datasets.evd import SOLVED_PX, find_pairs, read_truth
from ..errors import DegenerateConfigurationError, EstimationError, InputError
from ..metrics import mean_transfer_error_or_nan
from ..progress import counted, steps_only
from . import evd_report

log = logging.getLogger(__name__)

__all__ = ["EVDConfig", "PairScore", "EVDResult", "pipeline_config", "run_h", "evaluate",
           "command_line", "run"]


@dataclass(frozen=True)
class EVDConfig:
    """Every setting of the evaluation (see the module docstring).

    Attributes
    ----------
    preset : the pipeline's config preset name or TOML path, None for the defaults.
    overrides : ``section.key=value`` strings applied after the preset.
    pairs : names of the pairs to evaluate (None: all).
    solved_px : the mean error (px) on the verified correspondences at or
        under which a pair is solved.
    baseline : also run the OpenCV ASIFT + MAGSAC peer.
    baseline_ratio, baseline_threshold : its ratio test and MAGSAC threshold (px).
    """

    preset: str | None = None
    overrides: tuple = ()
    pairs: tuple | None = None
    solved_px: float = SOLVED_PX
    baseline: bool = True
    baseline_ratio: float = 0.8
    baseline_threshold: float = 3.0

    def __post_init__(self):
        for name in ("solved_px", "baseline_threshold"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"{name} must be a positive number, got {v!r}")
        if not 0 < self.baseline_ratio <= 1:
            raise InputError(f"baseline_ratio must be in (0, 1], got {self.baseline_ratio}")

    def settings(self) -> dict:
        """The settings as a JSON-ready dict."""
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in dataclasses.fields(self)}


@dataclass
class PairScore:
    """One pair: hafpipe's run and the baseline's, scored.

    ``error_px`` is the mean error of the scored H (NaN without one),
    ``oracle_px`` the smallest over every plane and method of the run,
    ``plane``/``method`` which H was scored, ``status`` ``"done"``,
    ``"no_plane"`` or ``"failed"`` with ``error`` the message.
    """

    pair: str
    n_verified: int
    status: str = "done"
    error: str | None = None
    n_matches: int | None = None
    n_planes: int = 0
    plane: int | None = None
    plane_support: int | None = None
    method: str | None = None
    error_px: float = float("nan")
    oracle_px: float = float("nan")
    seconds: float = 0.0
    fundamental_model: str | None = None
    baseline_error_px: float | None = None
    baseline_matches: int | None = None
    baseline_inliers: int | None = None
    baseline_seconds: float | None = None

    def solved(self, limit: float) -> bool:
        """hafpipe's H within ``limit`` px on average."""
        return bool(np.isfinite(self.error_px) and self.error_px <= limit)

    def baseline_solved(self, limit: float) -> bool | None:
        """The baseline's H within ``limit`` px (None: not run)."""
        if self.baseline_error_px is None:
            return None
        return bool(np.isfinite(self.baseline_error_px) and self.baseline_error_px <= limit)


@dataclass
class EVDResult:
    """Everything measured; :mod:`hafpipe.eval.evd_report` formats it."""

    dataset: str
    command: str
    config: EVDConfig
    pairs: list = field(default_factory=list)        # PairScore
    pipeline_config: dict = field(default_factory=dict)
    seconds: float = 0.0


def pipeline_config(config: EVDConfig) -> dict:
    """The pipeline's configuration: the preset, then the overrides."""
    from ..config import load_config

    return load_config(config.preset, list(config.overrides))


def run_h(run_dir, xa, xb) -> dict:
    """The scored H of a finished run folder and its errors on (xa, xb).

    Parameters
    ----------
    run_dir : a run folder with ``estimates.json`` and ``matches.npz``.
    xa, xb : (M, 2) the verified correspondences (A, B).

    Returns
    -------
    dict with ``plane``, ``plane_support``, ``method``, ``H``, ``error_px``
    (the largest plane's H by :func:`~hafpipe.stages.estimate.best_method`),
    ``oracle_px`` (the smallest over every plane and method), ``n_planes``,
    ``n_matches``.
    """
    from ..pipeline import Workspace
    from ..stages import estimate as estimate_stage
    from ..stages import match as match_stage

    ws = Workspace(Path(run_dir))
    est = estimate_stage.load(ws)
    n_matches = len(match_stage.load(ws).x1)
    out = dict(plane=None, plane_support=None, method=None, H=None, error_px=float("nan"),
               oracle_px=float("nan"), n_planes=len(est.planes), n_matches=n_matches)
    errors = [mean_transfer_error_or_nan(np.asarray(e["H"]), xa, xb)
              for rec in est.planes for e in rec["methods"].values() if e.get("H") is not None]
    errors = [e for e in errors if np.isfinite(e)]
    if errors:
        out["oracle_px"] = float(min(errors))
    if est.planes:
        rec = min(est.planes, key=lambda r: r["id"])   # plane 0: the largest
        name = estimate_stage.best_method(rec)
        out.update(plane=int(rec["id"]), plane_support=int(rec["n_inliers"]), method=name)
        if name is not None:
            H = np.asarray(rec["methods"][name]["H"], np.float64)
            out.update(H=H, error_px=mean_transfer_error_or_nan(H, xa, xb))
    return out


def _fundamental_model(run_dir) -> str | None:
    """``model`` of the run's fundamental stage, when the run recorded one."""
    from ..io.runfiles import Fundamental

    path = Path(run_dir) / "fundamental.npz"
    return Fundamental.load(path).model if path.is_file() else None


def _score_pair(pair, run_dir, cfg, config: EVDConfig, progress) -> PairScore:
    from ..io.images import read_image
    from ..pipeline import run_pipeline

    truth = read_truth(pair)
    ps = PairScore(pair=pair.name, n_verified=len(truth.xa))
    t0 = time.perf_counter()
    try:
        run_pipeline(pair.image_a, pair.image_b, run_dir, cfg, until="estimate",
                     progress=steps_only(progress))
    except (EstimationError, DegenerateConfigurationError) as exc:
        from ..errors import NoPlaneError

        ps.status = "no_plane" if isinstance(exc, NoPlaneError) else "failed"
        ps.error = str(exc)
        log.warning("pair %s: the run found no plane: %s", pair.name, exc)
    ps.seconds = time.perf_counter() - t0
    ps.fundamental_model = _fundamental_model(run_dir)
    if ps.status == "done":
        h = run_h(run_dir, truth.xa, truth.xb)
        for k in ("plane", "plane_support", "method", "error_px", "oracle_px", "n_planes",
                  "n_matches"):
            setattr(ps, k, h[k])
    if config.baseline:
        from .evd_baseline import opencv_asift_magsac

        b = opencv_asift_magsac(read_image(pair.image_a)[0], read_image(pair.image_b)[0],
                                config.baseline_ratio, config.baseline_threshold)
        ps.baseline_error_px = mean_transfer_error_or_nan(b.H, truth.xa, truth.xb)
        ps.baseline_matches, ps.baseline_inliers = b.n_matches, b.n_inliers
        ps.baseline_seconds = b.seconds
    return ps


def evaluate(directory, config: EVDConfig = EVDConfig(), *, runs_dir=None, command: str = "",
             progress=None) -> EVDResult:
    """Run the pipeline (and the baseline) on every pair and score them.

    Parameters
    ----------
    directory : an EVD folder (:func:`hafpipe.datasets.evd.find_pairs`).
    config : :class:`EVDConfig`.
    runs_dir : folder of the run folders, one per pair (None: a temporary
        folder, removed afterwards).
    command : the command line recorded in the report.
    progress : optional ``progress(text)``; a :class:`hafpipe.progress.Progress`
        also hears ``step(done, total, "pairs", "pair")``.

    Returns
    -------
    EVDResult

    Raises
    ------
    InputError
        Not an EVD folder, a bad points file, or a bad configuration.
    """
    t_start = time.perf_counter()
    cfg = pipeline_config(config)
    pairs = find_pairs(directory, config.pairs)
    result = EVDResult(dataset=Path(directory).name, command=command, config=config,
                       pipeline_config=cfg)
    tmp = tempfile.TemporaryDirectory(prefix="hafpipe-evd-") if runs_dir is None else None
    root = Path(tmp.name if tmp else runs_dir)
    try:
        for pair in counted(pairs, progress, "pairs", "pair"):
            if progress:
                progress(f"{pair.name}: running the pipeline into {root / pair.name}")
            ps = _score_pair(pair, root / pair.name, cfg, config, progress)
            result.pairs.append(ps)
            if progress:
                progress(f"{pair.name}: hafpipe {evd_report.verdict(ps, config.solved_px)}")
    finally:
        if tmp:
            tmp.cleanup()
    result.seconds = time.perf_counter() - t_start
    return result


def command_line(directory, out_dir, config: EVDConfig, json_path, runs_dir=None) -> str:
    """The ``hafpipe eval evd`` command equivalent to the given parameters."""
    parts = ["hafpipe eval evd", str(directory), "--out", str(out_dir)]
    if config.preset:
        parts += ["--config", str(config.preset)]
    for o in config.overrides:
        parts += ["--set", o]
    if config.pairs:
        parts += ["--pairs", ",".join(config.pairs)]
    if not config.baseline:
        parts.append("--no-baseline")
    if runs_dir is not None:
        parts += ["--runs", str(runs_dir)]
    if json_path:
        parts += ["--json", str(json_path)]
    return " ".join(parts)


def run(directory, out_dir="docs/results", config: EVDConfig = EVDConfig(), json_path=None,
        runs_dir=None, progress=None) -> dict:
    """Evaluate an EVD folder and write ``evd.md``, ``evd.csv`` and the JSON.

    Parameters
    ----------
    directory : the EVD folder.
    out_dir : output folder.
    config, runs_dir, progress : see :func:`evaluate`.
    json_path : the JSON's path (default ``<out_dir>/evd.json``).

    Returns
    -------
    dict of the paths written (``md``, ``csv``, ``json``).
    """
    cmd = command_line(directory, out_dir, config, json_path, runs_dir)
    result = evaluate(directory, config, runs_dir=runs_dir, command=cmd, progress=progress)
    return report.write_report(Path(out_dir), "evd", evd_report.markdown(result),
                               evd_report.csv_rows(result), evd_report.json_summary(result),
                               json_path)
