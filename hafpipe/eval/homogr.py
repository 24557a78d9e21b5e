"""``hafpipe eval homogr`` — single-homography accuracy on the homogr pairs.

Data: K. Lebeda, J. Matas, O. Chum, "Fixing the locally optimized RANSAC",
BMVC 2012 (read by :mod:`hafpipe.datasets.homogr`). Each pair is matched by
the pipeline (ASIFT, ``[match]`` of the config preset: every match carries
its affine frame), its ACs are refined photometrically
(:func:`hafpipe.features.refine_affine.refine_affines`: refined A and x2,
kept where accepted), and one homography A → B is estimated from all the
matches by each method. Error: mean forward transfer error
:func:`hafpipe.metrics.mean_transfer_error` of the estimate on the pair's
manually annotated validation points (label 1 of ``<pair>_pts.txt``, or
the points of ``<pair>_vpts.mat``, about 8 per pair), which no method sees; a
pair whose only ground truth is its ``_model.txt`` is scored on a grid over
image A instead (:func:`hafpipe.datasets.homogr.read_truth`; marked in the
report, ``validation: "grid"`` in the JSON's ``pairs``). The ground truth maps B to A
(``x_A ≃ H_model x_B``); hafpipe's estimates map A to B and are scored as
``‖x_B − H(x_A)‖`` (the inverted ground truth scores 1e-13 px: a check of
the direction, reported as ``truth``).

Methods (:mod:`hafpipe.eval.homogr_methods`: the registry's, by role, and
two optional peers), all with the same inlier threshold (``[estimate]
threshold`` of the config, 2 px by default) and seeds:

* peers — ``opencv`` (``cv2.findHomography`` RANSAC, LM-refined),
  ``magsac`` (OpenCV USAC_MAGSAC), and ``poselib`` / ``gcransac`` when the
  optional packages ``poselib`` / ``pygcransac`` can be imported
  (``pip install hafpipe[peers]``; skipped otherwise);
* hafpipe — ``dlt`` (4-point LO-RANSAC scored by ``[estimate] scoring``),
  ``dlt@refined`` (the same on the matches whose AC the refinement
  accepted, with their refined points),
  ``ha@asift`` (HA, 2 ACs, ASIFT frames), ``ha@refined`` (HA on the
  accepted refined ACs and their points);
* ablation — ``opencv@refined``, ``magsac@refined``: the OpenCV peers on
  the same refined subset as ``dlt@refined`` (how much of a difference is
  the refinement's, not the estimator's); not counted as peers;
* flagged — ``3pt``, ``haf@asift``, ``haf@refined`` need a fundamental
  matrix. Every homogr scene is planar (see the data set's README), so F is
  not determined by the matches: the MAGSAC F of the pipeline
  (:func:`hafpipe.stages.fundamental.robust_fundamental`) is one of a
  family of matrices compatible with the plane, and HAF/3PT constrained by
  it are not meaningful. They are reported marked †, and never count as
  hafpipe's best.

Matches and refined ACs are cached per pair in ``<out>/cache/homogr/``
(versioned npz via :mod:`hafpipe.io.schema`, keyed by the images' bytes and
the match config), so a rerun only estimates.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import HafpipeError, InputError
from ..progress import counted
from ..metrics import mean_transfer_error
from .. import report
from . import homogr_report
from .homogr_methods import (available_methods, default_methods, estimate,  # noqa: F401
                             method_names, roles, spec_of)
from .pairs import PairMatches, pair_matches

log = logging.getLogger(__name__)

__all__ = ["method_names", "default_methods", "roles", "HomogrConfig",
           "PairData", "pair_data", "estimate", "available_methods", "HomogrResult",
           "evaluate", "command_line", "run"]


@dataclass(frozen=True)
class HomogrConfig:
    """Every setting of the evaluation.

    Attributes
    ----------
    preset : the pipeline's config preset name or TOML path
        (:func:`hafpipe.config.load_config`: ``[match]``, ``[estimate]``,
        ``[fundamental]``), None for the defaults.
    seeds : seeds 0 … seeds−1 per method; a pair's error is their mean.
    threshold : inlier threshold (px) of every method; default the config's
        ``estimate.threshold``. The reported errors are at this threshold.
    sweep : further thresholds (px) at which every method is run again
        (the threshold-sensitivity table; matching is not repeated).
    overrides : ``section.key=value`` strings applied over the preset
        (:func:`hafpipe.config.load_config`; ``hafpipe eval crossval`` sets
        the option it compares this way).
    """

    preset: str | None = None
    seeds: int = 1
    threshold: float | None = None
    sweep: tuple = ()
    overrides: tuple = ()

    def __post_init__(self):
        if int(self.seeds) != self.seeds or self.seeds < 1:
            raise InputError(f"seeds must be a positive integer, got {self.seeds}")
        if self.threshold is not None and not (math.isfinite(self.threshold)
                                               and self.threshold > 0):
            raise InputError(f"threshold must be a positive number, got {self.threshold}")
        sweep = tuple(float(t) for t in self.sweep or ())
        if not all(math.isfinite(t) and t > 0 for t in sweep):
            raise InputError(f"sweep thresholds must be positive numbers, got {list(sweep)}")
        object.__setattr__(self, "sweep", sweep)
        object.__setattr__(self, "overrides", tuple(str(o) for o in self.overrides or ()))


#: The correspondences of a pair (image A = 1, image B = 2).
PairData = PairMatches


def pair_data(pair, match_config: dict, cache_dir=None, refine: bool = True,
              progress=None) -> PairData:
    """ASIFT matches of a homogr pair and their refined ACs, cached as npz
    (:func:`hafpipe.eval.pairs.pair_matches`)."""
    return pair_matches(pair.image_a, pair.image_b, match_config, cache_dir,
                        pair.name.replace(" ", "_"), refine=refine, progress=progress)


@dataclass
class HomogrResult:
    """Everything measured; :mod:`hafpipe.eval.homogr_report` formats it."""

    command: str
    methods: list
    skipped: dict
    seeds: int
    threshold: float
    sweep: list = field(default_factory=list)   # further thresholds (px)
    pairs: list = field(default_factory=list)   # {pair, n_matches, n_refined, n_val, …}
    runs: list = field(default_factory=list)    # {pair, method, seed, mean_error_px, …}
    seconds: dict = field(default_factory=dict)
    roles: dict = field(default_factory=dict)   # role → method names (homogr_methods.roles)
    dataset: str = "homogr"                     # a key of homogr_report.DATASETS


def evaluate(data, methods=None, config: HomogrConfig = HomogrConfig(), *, cache_dir=None,
             command: str = "", progress=None, correspondences=None, truth=None,
             dataset: str = "homogr") -> HomogrResult:
    """Estimate every pair's homography by every method and score it.

    Parameters
    ----------
    data : folder in the homogr layout
        (:func:`hafpipe.datasets.homogr.find_pairs`), or a list of its
        :class:`~hafpipe.datasets.homogr.HomogrPair`.
    methods : names of :func:`~hafpipe.eval.homogr_methods.method_names`
        (default :func:`~hafpipe.eval.homogr_methods.default_methods`).
    config : :class:`HomogrConfig`.
    cache_dir : folder of the match caches (None: no cache).
    command : the command line for the report.
    progress : optional ``progress(message)``;
        a :class:`hafpipe.progress.Progress` also hears
        ``step(done, total, "pairs", "pair")`` and the matcher's steps.
    correspondences : optional ``f(pair) -> PairData`` replacing the matcher
        (tests).
    truth : optional ``f(pair) -> HomogrTruth`` (default
        :func:`hafpipe.datasets.homogr.read_truth`): the evaluation of any
        single-plane data set whose pairs have ``name``, ``image_a`` and
        ``image_b`` (:mod:`hafpipe.eval.oxford`).
    dataset : the data set's key in :data:`hafpipe.eval.homogr_report.DATASETS`
        (the report's title and data paragraph).

    Returns
    -------
    HomogrResult
    """
    from ..config import load_config
    from ..datasets.homogr import find_pairs, read_truth
    from ..geometry import transfer_error

    truth_of = read_truth if truth is None else truth

    cfg = load_config(config.preset, list(config.overrides))
    section = dict(cfg["estimate"])
    if config.threshold is not None:
        section["threshold"] = float(config.threshold)
    sweep = [t for t in dict.fromkeys(config.sweep) if t != section["threshold"]]
    run_methods, skipped = available_methods(methods)
    found = find_pairs(data) if isinstance(data, (str, Path)) else list(data)
    result = HomogrResult(command=command, methods=run_methods, skipped=skipped,
                          seeds=int(config.seeds), threshold=float(section["threshold"]),
                          sweep=sweep, roles=roles(), dataset=dataset)
    need_refined = any(getattr(spec_of(m), "source", None) == "refined" for m in run_methods)
    need_F = any(m in result.roles["flagged"] for m in run_methods)
    t_all = time.perf_counter()
    t_est = 0.0
    for pair in counted(found, progress, "pairs", "pair"):
        truth = truth_of(pair)
        if correspondences is not None:
            pd = correspondences(pair)
        else:
            pd = pair_data(pair, cfg["match"], cache_dir, refine=need_refined,
                           progress=progress)
        F = None
        if need_F:
            from ..stages.fundamental import robust_fundamental

            try:
                F = robust_fundamental(pd.x1, pd.x2, cfg["fundamental"])
            except HafpipeError as exc:
                log.warning("%s: no F (%s)", pair.name, exc)
        gt_inl = None
        if len(pd):
            e = transfer_error(truth.H_ab, pd.x1, pd.x2)
            gt_inl = float(np.mean(e < section["threshold"]))
        result.pairs.append({
            "pair": pair.name, "n_matches": len(pd),
            "n_refined": int(pd.refined_ok.sum()), "n_validation": len(truth.xa),
            "validation": truth.validation,
            "grid": None if truth.grid is None else list(truth.grid),
            "gt_inlier_ratio": gt_inl,
            "truth_error_px": mean_transfer_error(truth.H_ab, truth.xa, truth.xb),
            "match_seconds": pd.seconds.get("match", 0.0),
            "refine_seconds": pd.seconds.get("refine", 0.0)})
        for thr in [result.threshold] + sweep:
            sec = dict(section, threshold=thr)
            for method in run_methods:
                for seed in range(int(config.seeds)):
                    t0 = time.perf_counter()
                    err, reason = math.inf, ""
                    try:
                        H = estimate(method, pd, sec, seed, F)
                        err = mean_transfer_error(H, truth.xa, truth.xb)
                        if not math.isfinite(err):
                            err, reason = math.inf, "validation points mapped to infinity"
                    except (HafpipeError, np.linalg.LinAlgError) as exc:
                        reason = str(exc)
                        log.warning("%s, %s, %g px: %s", pair.name, method, thr, exc)
                    dt = time.perf_counter() - t0
                    t_est += dt
                    result.runs.append({"pair": pair.name, "threshold_px": thr,
                                        "method": method, "seed": seed,
                                        "mean_error_px": err, "seconds": dt,
                                        "failure": reason})
        if progress is not None:
            errs = {m: homogr_report.pair_error(result, pair.name, m) for m in run_methods}
            progress(f"{pair.name}: " + ", ".join(f"{m} {report.fmt(v, 2)}"
                                                   for m, v in errs.items()))
    result.seconds = {"total": time.perf_counter() - t_all, "estimate": t_est,
                      "match": sum(p["match_seconds"] for p in result.pairs),
                      "refine": sum(p["refine_seconds"] for p in result.pairs)}
    return result


def command_line(directory, out_dir, config: HomogrConfig, methods, pairs, json_path) -> str:
    """The ``hafpipe eval homogr`` command equivalent to the parameters."""
    parts = ["hafpipe eval homogr", str(directory), "--out", str(out_dir)]
    if config.preset:
        parts += ["--config", str(config.preset)]
    if methods:
        parts += ["--methods", ",".join(methods)]
    parts += ["--seeds", str(config.seeds)]
    if pairs:
        parts += ["--pairs", ",".join(pairs)]
    if config.threshold is not None:
        parts += ["--threshold", f"{config.threshold:g}"]
    if config.sweep:
        parts += ["--sweep", ",".join(f"{t:g}" for t in config.sweep)]
    if json_path:
        parts += ["--json", str(json_path)]
    return " ".join(parts)


def run(directory, out_dir="docs/results", methods=None, config: HomogrConfig = HomogrConfig(),
        pairs=None, json_path=None, cache_dir=None, progress=None,
        correspondences=None) -> dict:
    """Evaluate and write ``homogr.md``, ``homogr.csv`` and the JSON.

    Parameters
    ----------
    directory : the homogr folder.
    out_dir : output folder; the caches go to ``<out_dir>/cache/homogr``
        unless ``cache_dir`` is given.
    methods, config, progress, correspondences : see :func:`evaluate`.
    pairs : optional subset of pair names.
    json_path : where the JSON goes (default ``<out_dir>/homogr.json``).

    Returns
    -------
    dict of the paths written (``md``, ``csv``, ``json``).
    """
    from ..datasets.homogr import find_pairs

    out = Path(out_dir)
    cache = Path(cache_dir) if cache_dir is not None else out / "cache" / "homogr"
    cmd = command_line(directory, out_dir, config, methods, pairs, json_path)
    result = evaluate(find_pairs(directory, pairs), methods, config, cache_dir=cache,
                      command=cmd, progress=progress, correspondences=correspondences)
    return report.write_report(out, "homogr", homogr_report.markdown(result),
                               homogr_report.csv_rows(result),
                               homogr_report.json_summary(result), json_path)
