"""``hafpipe eval homogr`` — single-homography accuracy on the homogr pairs.

Data: K. Lebeda, J. Matas, O. Chum, "Fixing the locally optimized RANSAC",
BMVC 2012 (read by :mod:`hafpipe.datasets.homogr`). Each pair is matched by
the pipeline (ASIFT, ``[match]`` of the config preset: every match carries
its affine frame), its ACs are refined photometrically
(:func:`hafpipe.features.refine_affine.refine_affines`: refined A and x2,
kept where accepted), and one homography A → B is estimated from all the
matches by each method. Error: mean forward transfer error
:func:`hafpipe.metrics.mean_transfer_error` of the estimate on the pair's
manually annotated validation points (label 1 of ``<pair>_pts.txt``, about
8 per pair), which no method sees. The ground truth maps B to A
(``x_A ≃ H_model x_B``); hafpipe's estimates map A to B and are scored as
``‖x_B − H(x_A)‖`` (the inverted ground truth scores 1e-13 px: a check of
the direction, reported as ``truth``).

Methods (:data:`METHODS`), all with the same inlier threshold
(``[estimate] threshold`` of the config, 2 px by default) and seeds:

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

import click
import numpy as np

from ..errors import HafpipeError, InputError
from ..metrics import mean_transfer_error
from .. import report
from ..cli.params import NameList, NumberList
from ..cli.eval import config_option, report_options
from .pairs import PairMatches, pair_matches

log = logging.getLogger(__name__)

__all__ = ["METHODS", "PEERS", "OURS", "FLAGGED", "DEFAULT_METHODS", "PairData",
           "pair_data", "estimate", "available_methods", "HomogrResult", "evaluate",
           "json_summary", "csv_rows", "markdown", "run", "homogr_command"]


PEERS = ("opencv", "magsac", "poselib", "gcransac")
OURS = ("dlt", "dlt@refined", "ha@asift", "ha@refined")
PEERS_REFINED = ("opencv@refined", "magsac@refined")
FLAGGED = ("3pt", "haf@asift", "haf@refined")
METHODS = PEERS + OURS + PEERS_REFINED + FLAGGED
"""Every method name (``--methods`` choices)."""

#: Methods run without ``--methods``: all (peers only where importable).
DEFAULT_METHODS = METHODS

#: Why the flagged methods are not comparable here.
FLAG_NOTE = ("needs F; the homogr scenes are planar, so F is not determined by the matches "
             "(MAGSAC F used anyway): not meaningful, excluded from the comparison")

_OPTIONAL = {"poselib": "poselib", "gcransac": "pygcransac"}


def _importable(module: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(module) is not None


def available_methods(methods=None) -> tuple[list[str], dict[str, str]]:
    """The methods to run and the skipped ones with the reason.

    ``methods`` None selects :data:`DEFAULT_METHODS`; peers whose package is
    not importable are skipped (not an error).
    """
    wanted = report.check_methods(methods, METHODS, DEFAULT_METHODS)
    run, skipped = [], {}
    for m in wanted:
        if m in _OPTIONAL and not _importable(_OPTIONAL[m]):
            skipped[m] = f"package {_OPTIONAL[m]} not installed"
        else:
            run.append(m)
    return run, skipped


# --------------------------------------------------------------------------
# correspondences (cached)
# --------------------------------------------------------------------------
#: The correspondences of a pair (image A = 1, image B = 2).
PairData = PairMatches


def pair_data(pair, match_config: dict, cache_dir=None, refine: bool = True,
              progress=None) -> PairData:
    """ASIFT matches of a homogr pair and their refined ACs, cached as npz
    (:func:`hafpipe.eval.pairs.pair_matches`)."""
    return pair_matches(pair.image_a, pair.image_b, match_config, cache_dir, pair.name,
                        refine=refine, progress=progress)


# --------------------------------------------------------------------------
# methods
# --------------------------------------------------------------------------
def _opencv(method, x1, x2, section, seed):
    from ..methods import estimate_plane

    import cv2

    cv2.setRNGSeed(int(seed))
    return estimate_plane(method, x1, x2, None, None, section)[0]


def _poselib(x1, x2, section, seed):
    import poselib

    opt = {"max_reproj_error": float(section["threshold"]),
           "max_iterations": int(section["max_iterations"]),
           "success_prob": float(section["confidence"]), "seed": int(seed)}
    H, _ = poselib.estimate_homography(list(x1), list(x2), opt, {})
    return np.asarray(H, np.float64)


def _gcransac(x1, x2, shapes, section, seed):
    import pygcransac

    (h1, w1), (h2, w2) = shapes
    corr = np.ascontiguousarray(np.hstack([x1, x2]), np.float64)
    # Empty probabilities: the default PROSAC sampler uses the match order
    # (ASIFT sorts matches by their ratio, best first). No seed parameter.
    H, _ = pygcransac.findHomography(corr, int(h1), int(w1), int(h2), int(w2), np.array([]),
                                     threshold=float(section["threshold"]),
                                     conf=float(section["confidence"]),
                                     max_iters=int(section["max_iterations"]))
    if H is None:
        raise HafpipeError("gcransac found no homography")
    return np.asarray(H, np.float64).reshape(3, 3)


def estimate(method: str, data: PairData, section: dict, seed: int = 0, F=None) -> np.ndarray:
    """One method's homography A → B (x2 ≃ H x1) from a pair's correspondences.

    Parameters
    ----------
    method : a name of :data:`METHODS`.
    data : :class:`PairData`.
    section : the ``[estimate]`` config section (threshold, confidence,
        max_iterations, refine); its ``seed`` is replaced by ``seed``.
    seed : RNG seed of the robust estimator.
    F : (3, 3) fundamental matrix (3pt, haf only).

    Returns
    -------
    H : (3, 3)

    Raises
    ------
    HafpipeError
        The method failed (too few correspondences, no model, no refined ACs,
        no F).
    """
    from ..methods import estimate_plane

    section = dict(section, seed=int(seed))
    name, _, source = method.partition("@")
    if name == "poselib":
        return _poselib(data.x1, data.x2, section, seed)
    if name == "gcransac":
        return _gcransac(data.x1, data.x2, data.shapes, section, seed)
    if name in ("3pt", "haf") and F is None:
        raise HafpipeError(f"{method}: no fundamental matrix")
    x1, x2, A = data.x1, data.x2, None
    if source == "refined":
        ok = data.refined_ok
        if not ok.any():
            raise HafpipeError(f"{method}: no refined ACs")
        x1, x2, A = data.x1[ok], data.x2_refined[ok], data.A_refined[ok]
    elif name in ("ha", "haf"):
        ok = np.all(np.isfinite(data.A), axis=(1, 2))
        x1, x2, A = data.x1[ok], data.x2[ok], data.A[ok]
    if name in ("opencv", "magsac"):
        return _opencv(name, x1, x2, section, seed)
    if name in ("dlt", "3pt"):
        A = None
    H, _ = estimate_plane(name, x1, x2, A, F, section)
    return np.asarray(H, np.float64)


# --------------------------------------------------------------------------
# the evaluation
# --------------------------------------------------------------------------
@dataclass
class HomogrResult:
    """Everything measured; :func:`json_summary` and :func:`markdown` format it."""

    command: str
    methods: list
    skipped: dict
    seeds: int
    threshold: float
    sweep: list = field(default_factory=list)   # further thresholds (px)
    pairs: list = field(default_factory=list)   # {pair, n_matches, n_refined, n_val, …}
    runs: list = field(default_factory=list)    # {pair, method, seed, mean_error_px, …}
    seconds: dict = field(default_factory=dict)


def evaluate(directory, config=None, methods=None, seeds: int = 1, pairs=None,
             cache_dir=None, threshold: float | None = None, sweep=(), command: str = "",
             progress=None, correspondences=None) -> HomogrResult:
    """Estimate every pair's homography by every method and score it.

    Parameters
    ----------
    directory : folder in the homogr layout
        (:func:`hafpipe.datasets.homogr.find_pairs`).
    config : preset name or TOML path (:func:`hafpipe.config.load_config`).
    methods : names of :data:`METHODS` (default :data:`DEFAULT_METHODS`).
    seeds : seeds 0 … seeds−1 per method; a pair's error is their mean.
    pairs : optional subset of pair names.
    cache_dir : folder of the match caches (None: no cache).
    threshold : inlier threshold (px) of every method; default the config's
        ``estimate.threshold``. The reported errors are at this threshold.
    sweep : further thresholds (px) at which every method is run again
        (the threshold-sensitivity table; matching is not repeated).
    command : the command line for the report.
    progress : optional ``progress(message)``.
    correspondences : optional ``f(pair) -> PairData`` replacing the matcher
        (tests).

    Returns
    -------
    HomogrResult
    """
    from ..config import load_config
    from ..datasets.homogr import find_pairs, read_truth

    if int(seeds) != seeds or seeds < 1:
        raise InputError(f"seeds must be a positive integer, got {seeds}")
    cfg = load_config(config)
    section = dict(cfg["estimate"])
    if threshold is not None:
        if not (math.isfinite(threshold) and threshold > 0):
            raise InputError(f"threshold must be a positive number, got {threshold}")
        section["threshold"] = float(threshold)
    sweep = [float(t) for t in sweep or ()]
    if not all(math.isfinite(t) and t > 0 for t in sweep):
        raise InputError(f"sweep thresholds must be positive numbers, got {sweep}")
    sweep = [t for t in dict.fromkeys(sweep) if t != section["threshold"]]
    run_methods, skipped = available_methods(methods)
    found = find_pairs(directory, pairs)
    result = HomogrResult(command=command, methods=run_methods, skipped=skipped,
                          seeds=int(seeds), threshold=float(section["threshold"]),
                          sweep=sweep)
    need_refined = any(m.endswith("@refined") for m in run_methods)
    need_F = any(m in FLAGGED for m in run_methods)
    t_all = time.perf_counter()
    t_est = 0.0
    for pair in found:
        truth = read_truth(pair)
        if correspondences is not None:
            data = correspondences(pair)
        else:
            data = pair_data(pair, cfg["match"], cache_dir, refine=need_refined,
                             progress=progress)
        F = None
        if need_F:
            from ..stages.fundamental import robust_fundamental

            try:
                F = robust_fundamental(data.x1, data.x2, cfg["fundamental"])
            except HafpipeError as exc:
                log.warning("%s: no F (%s)", pair.name, exc)
        gt_inl = None
        if len(data):
            from ..geometry import transfer_error

            e = transfer_error(truth.H_ab, data.x1, data.x2)
            gt_inl = float(np.mean(e < section["threshold"]))
        result.pairs.append({
            "pair": pair.name, "n_matches": len(data),
            "n_refined": int(data.refined_ok.sum()), "n_validation": len(truth.xa),
            "gt_inlier_ratio": gt_inl,
            "truth_error_px": mean_transfer_error(truth.H_ab, truth.xa, truth.xb),
            "match_seconds": data.seconds.get("match", 0.0),
            "refine_seconds": data.seconds.get("refine", 0.0)})
        for thr in [result.threshold] + sweep:
            sec = dict(section, threshold=thr)
            for method in run_methods:
                for seed in range(int(seeds)):
                    t0 = time.perf_counter()
                    err, reason = math.inf, ""
                    try:
                        H = estimate(method, data, sec, seed, F)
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
            errs = {m: _pair_error(result, pair.name, m) for m in run_methods}
            progress(f"{pair.name}: " + ", ".join(f"{m} {report.fmt(v, 2)}"
                                                   for m, v in errs.items()))
    result.seconds = {"total": time.perf_counter() - t_all, "estimate": t_est,
                      "match": sum(p["match_seconds"] for p in result.pairs),
                      "refine": sum(p["refine_seconds"] for p in result.pairs)}
    return result


def _pair_error(result: HomogrResult, pair: str, method: str, threshold=None) -> float:
    thr = result.threshold if threshold is None else threshold
    errs = [r["mean_error_px"] for r in result.runs
            if r["pair"] == pair and r["method"] == method and r["threshold_px"] == thr]
    return float(np.mean(errs)) if errs else math.nan


def _means(result: HomogrResult, threshold=None) -> tuple[dict, dict, dict]:
    """(per_pair {pair: {method: err}}, mean over pairs, median over pairs)."""
    names = [p["pair"] for p in result.pairs]
    per_pair = {p: {m: _pair_error(result, p, m, threshold) for m in result.methods}
                for p in names}
    mean = {m: float(np.mean([per_pair[p][m] for p in names])) if names else math.nan
            for m in result.methods}
    median = {m: float(np.median([per_pair[p][m] for p in names])) if names else math.nan
              for m in result.methods}
    return per_pair, mean, median


def _best(means: dict, group) -> str | None:
    cands = [m for m in group if m in means and np.isfinite(means[m])]
    return min(cands, key=lambda m: means[m]) if cands else None


def json_summary(result: HomogrResult) -> dict:
    """The JSON document.

    Keys: ``per_pair`` (pair → method → mean_error_px, the mean over seeds;
    null for a failure), ``mean_error_px`` (method → mean over pairs; null
    if a pair failed), ``median_error_px``, ``peers``/``hafpipe``/
    ``flagged`` (method names; ``flagged`` maps to the reason),
    ``best_peer``, ``best_hafpipe``, ``skipped`` (method → reason),
    ``pairs`` (match counts, GT inlier ratio, the truth's own error),
    ``threshold_px``, ``sweep`` (threshold → {mean_error_px, median_error_px,
    best_peer, best_hafpipe}, the reported threshold included), ``seeds``,
    ``seconds``.
    """
    per_pair, mean, median = _means(result)
    peers = [m for m in result.methods if m in PEERS]
    ours = [m for m in result.methods if m in OURS]
    sweep = {}
    for thr in [result.threshold] + list(result.sweep):
        _, mn, md = _means(result, thr)
        sweep[f"{thr:g}"] = {"mean_error_px": mn, "median_error_px": md,
                             "best_peer": _best(mn, peers), "best_hafpipe": _best(mn, ours)}
    return {
        "dataset": "homogr (Lebeda, Matas & Chum, BMVC 2012)",
        "command": result.command,
        "per_pair": per_pair,
        "mean_error_px": mean,
        "median_error_px": median,
        "peers": peers,
        "hafpipe": ours,
        "flagged": {m: FLAG_NOTE for m in result.methods if m in FLAGGED},
        "best_peer": _best(mean, peers),
        "best_hafpipe": _best(mean, ours),
        "skipped": result.skipped,
        "pairs": {p["pair"]: {k: v for k, v in p.items() if k != "pair"} for p in result.pairs},
        "threshold_px": result.threshold,
        "sweep": sweep,
        "seeds": result.seeds,
        "seconds": result.seconds,
        "time_per_estimate": {m: {"median_seconds": t, "ratio_to_opencv": r}
                              for m, (t, r) in _timing(result).items()},
    }


def csv_rows(result: HomogrResult) -> list[dict]:
    """One row per pair, threshold, method and seed."""
    return [dict(r) for r in result.runs]


def _label(m: str) -> str:
    return f"{m} †" if m in FLAGGED else (f"{m} ‡" if m in PEERS_REFINED else m)


def _timing(result) -> dict:
    """method → (median seconds, median over pairs of its time / OpenCV's), at the reported threshold."""
    runs = [r for r in result.runs if r["threshold_px"] == result.threshold]
    if not runs or "opencv" not in result.methods:
        return {}
    return report.median_times(((r["method"], r["pair"], r["seconds"]) for r in runs),
                               result.methods)


def markdown(result: HomogrResult) -> str:
    """The report: per-pair errors, means, medians, the comparison."""
    f = report.fmt
    per_pair, mean, median = _means(result)
    lines = ["# homogr: single-homography accuracy\n", report.run_header(result.command)]
    lines.append("Data: K. Lebeda, J. Matas, O. Chum, \"Fixing the locally optimized RANSAC\", "
                 "BMVC 2012 (image sources in the data set's README). Matches: the pipeline's "
                 "ASIFT with its affine frames; refined ACs by photometric refinement. Error: "
                 "mean transfer error (px) of the estimated H (A → B) on the manually "
                 "annotated validation points, which no method sees; mean over "
                 f"{result.seeds} seed(s). Inlier threshold {result.threshold:g} px for every "
                 "method.\n")
    t = result.seconds
    lines.append(f"Time: {t.get('total', 0):.0f} s (matching {t.get('match', 0):.0f} s, "
                 f"refinement {t.get('refine', 0):.0f} s, estimation "
                 f"{t.get('estimate', 0):.0f} s; cached matches cost nothing).\n")
    lines.append("## Pairs\n")
    lines.append(report.markdown_table(
        ["pair", "matches", "refined ACs", "GT inlier ratio", "validation points",
         "truth error (px)"],
        [[p["pair"], p["n_matches"], p["n_refined"],
          "—" if p["gt_inlier_ratio"] is None else f"{100 * p['gt_inlier_ratio']:.0f} %",
          p["n_validation"], f"{p['truth_error_px']:.1e}"] for p in result.pairs]))
    lines.append("\n## Mean transfer error (px) on the validation points\n")
    rows = [[p] + [f(per_pair[p][m], 2) for m in result.methods] for p in per_pair]
    rows.append(["**mean**"] + [f"**{f(mean[m], 2)}**" for m in result.methods])
    rows.append(["median"] + [f(median[m], 2) for m in result.methods])
    lines.append(report.markdown_table(["pair"] + [_label(m) for m in result.methods], rows))
    peers = [m for m in result.methods if m in PEERS]
    ours = [m for m in result.methods if m in OURS]
    bp, bo = _best(mean, peers), _best(mean, ours)
    if bp and bo:
        worst_peer = max(mean[m] for m in peers)
        verdict = ("at or below every peer's mean" if mean[bo] <= min(mean[m] for m in peers)
                   else f"above the best peer ({bp}, {f(mean[bp], 2)} px)")
        lines.append(f"\nBest hafpipe method: `{bo}` {f(mean[bo], 2)} px mean — {verdict}. "
                     f"Best peer: `{bp}` {f(mean[bp], 2)} px; worst peer "
                     f"{f(worst_peer, 2)} px.\n")
    if any(m in PEERS_REFINED for m in result.methods):
        lines.append("‡ an OpenCV peer on hafpipe's refined subset (the matches whose AC the "
                     "refinement accepted, with the refined points): an ablation, not a peer.\n")
    if any(m in FLAGGED for m in result.methods):
        lines.append(f"† {FLAG_NOTE}.\n")
    timing = _timing(result)
    if timing:
        lines.append("\n## Time per estimate (same run, same data)\n")
        lines.append("Median over pairs × seeds of the wall time of one estimate, and the median "
                     "over pairs of its ratio to OpenCV RANSAC's median on the same pair.\n")
        lines.append(report.markdown_table(
            ["method", "median ms", "× OpenCV RANSAC"],
            [[_label(m), f(1e3 * timing[m][0], 2), f(timing[m][1], 2)] for m in result.methods
             if m in timing]))
    if result.sweep:
        lines.append("\n## Threshold sensitivity: mean (median) over the pairs, px\n")
        rows = []
        for thr in sorted([result.threshold] + list(result.sweep)):
            _, mn, md = _means(result, thr)
            rows.append([f"{thr:g}" + (" (reported)" if thr == result.threshold else "")]
                        + [f"{f(mn[m], 2)} ({f(md[m], 2)})" for m in result.methods]
                        + [f"{_best(mn, ours) or '—'} / {_best(mn, peers) or '—'}"])
        lines.append(report.markdown_table(
            ["threshold (px)"] + [_label(m) for m in result.methods]
            + ["best hafpipe / best peer"], rows))
    if result.skipped:
        lines.append("Skipped: " + "; ".join(f"`{m}` ({why})"
                                             for m, why in result.skipped.items()) + ".\n")
    failures = [r for r in result.runs if r["failure"]]
    if failures:
        lines.append("Failures (counted as an infinite error): " + "; ".join(
            f"{r['pair']} {r['method']} seed {r['seed']}: {r['failure']}"
            for r in failures) + ".\n")
    lines.append("Protocol: see the docstring of `hafpipe/eval/homogr.py`.\n")
    return "\n".join(lines)


def command_line(directory, out_dir, config, methods, seeds, pairs, threshold,
                 json_path, sweep=()) -> str:
    """The ``hafpipe eval homogr`` command equivalent to the parameters."""
    parts = ["hafpipe eval homogr", str(directory), "--out", str(out_dir)]
    if config:
        parts += ["--config", str(config)]
    if methods:
        parts += ["--methods", ",".join(methods)]
    parts += ["--seeds", str(seeds)]
    if pairs:
        parts += ["--pairs", ",".join(pairs)]
    if threshold is not None:
        parts += ["--threshold", f"{threshold:g}"]
    if sweep:
        parts += ["--sweep", ",".join(f"{t:g}" for t in sweep)]
    if json_path:
        parts += ["--json", str(json_path)]
    return " ".join(parts)


def run(directory, out_dir="docs/results", config=None, methods=None, seeds=1, pairs=None,
        threshold=None, json_path=None, cache_dir=None, progress=None,
        correspondences=None, sweep=()) -> dict:
    """Evaluate and write ``homogr.md``, ``homogr.csv`` and the JSON.

    Parameters
    ----------
    directory : the homogr folder.
    out_dir : output folder; the caches go to ``<out_dir>/cache/homogr``
        unless ``cache_dir`` is given.
    config, methods, seeds, pairs, threshold, sweep, progress, correspondences :
        see :func:`evaluate`.
    json_path : where the JSON goes (default ``<out_dir>/homogr.json``).

    Returns
    -------
    dict of the paths written (``md``, ``csv``, ``json``).
    """
    out = Path(out_dir)
    cache = Path(cache_dir) if cache_dir is not None else out / "cache" / "homogr"
    cmd = command_line(directory, out_dir, config, methods, seeds, pairs, threshold, json_path,
                       sweep)
    result = evaluate(directory, config=config, methods=methods, seeds=seeds, pairs=pairs,
                      cache_dir=cache, threshold=threshold, sweep=sweep, command=cmd,
                      progress=progress, correspondences=correspondences)
    return report.write_report(out, "homogr", markdown(result), csv_rows(result),
                               json_summary(result), json_path)


@click.command("homogr")
@report_options("Write the JSON here [default: OUT/homogr.json].")
@config_option
@click.option("--methods", type=NameList(list(METHODS)), default=None,
              help=f"Comma-separated ({', '.join(METHODS)}) [default: all; peers only "
                   "where installed].")
@click.option("--seeds", type=click.IntRange(min=1), default=3, show_default=True,
              help="Seeds 0…N−1 per method; errors are means over them.")
@click.option("--pairs", type=NameList(), default=None, help="Comma-separated subset of pairs.")
@click.option("--threshold", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Inlier threshold (px) of every method [default: estimate.threshold].")
@click.option("--sweep", type=NumberList(lambda t: t > 0, "thresholds must be positive (px)"),
              default=None,
              help="Comma-separated further thresholds (px) for the sensitivity table.")
@click.option("--cache", "cache_dir", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="Folder of the match caches [default: OUT/cache/homogr].")
def homogr_command(directory, out_dir, json_path, config, methods, seeds, pairs, threshold,
                   sweep, cache_dir):
    """Single-homography accuracy on the homogr pairs (annotated validation points).

    ASIFT matches (cached), then OpenCV RANSAC / MAGSAC (and PoseLib /
    GC-RANSAC when installed) against hafpipe's DLT and HA (ASIFT and refined
    ACs). Writes homogr.md, homogr.csv and homogr.json into --out.
    """
    paths = run(directory, out_dir, config=config, methods=methods, seeds=seeds, pairs=pairs,
                threshold=threshold, json_path=json_path, cache_dir=cache_dir,
                progress=lambda msg: click.echo(msg, err=True), sweep=sweep or ())
    click.echo(f"wrote {paths['md']}")
