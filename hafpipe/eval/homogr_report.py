"""The outputs of ``hafpipe eval homogr``: the summaries of a
:class:`~hafpipe.eval.homogr.HomogrResult` (per-pair means over seeds, means
and medians over pairs, the best peer and hafpipe method), its markdown
report, CSV rows and JSON document."""
from __future__ import annotations

import math

import numpy as np

from .. import report
from .homogr_methods import FLAG_NOTE

__all__ = ["DATASETS", "pair_error", "json_summary", "csv_rows", "markdown"]

#: The single-plane data sets the report knows: key (``HomogrResult.dataset``)
#: → (title, citation, what the error is measured on).
DATASETS = {
    "homogr": ("homogr", "homogr (Lebeda, Matas & Chum, BMVC 2012)",
               "Data: K. Lebeda, J. Matas, O. Chum, \"Fixing the locally optimized RANSAC\", "
               "BMVC 2012 (image sources in the data set's README). Error: mean transfer "
               "error (px) of the estimated H (A → B) on the manually annotated validation "
               "points, which no method sees"),
    "oxford": ("Oxford affine", "Oxford affine sequences (Mikolajczyk et al., IJCV 2005)",
               "Data: K. Mikolajczyk et al., \"A comparison of affine region detectors\", "
               "IJCV 2005: image 1 of a sequence against images 2–6, ground-truth H1to<k>p. "
               "Error: mean transfer error (px) of the estimated H (1 → k) against the "
               "ground truth over a dense grid of the overlap (the cell centres of a grid "
               "over image 1 that the true H maps inside image k), so every part of the "
               "plane counts, not only where the matches are"),
}


def pair_error(result, pair: str, method: str, threshold=None) -> float:
    """A method's error on a pair: the mean over its seeds (NaN if it did not run)."""
    thr = result.threshold if threshold is None else threshold
    errs = [r["mean_error_px"] for r in result.runs
            if r["pair"] == pair and r["method"] == method and r["threshold_px"] == thr]
    return float(np.mean(errs)) if errs else math.nan


def _means(result, threshold=None) -> tuple[dict, dict, dict]:
    """(per_pair {pair: {method: err}}, mean over pairs, median over pairs)."""
    names = [p["pair"] for p in result.pairs]
    per_pair = {p: {m: pair_error(result, p, m, threshold) for m in result.methods}
                for p in names}
    mean = {m: float(np.mean([per_pair[p][m] for p in names])) if names else math.nan
            for m in result.methods}
    median = {m: float(np.median([per_pair[p][m] for p in names])) if names else math.nan
              for m in result.methods}
    return per_pair, mean, median


def _best(means: dict, group) -> str | None:
    cands = [m for m in group if m in means and np.isfinite(means[m])]
    return min(cands, key=lambda m: means[m]) if cands else None


def json_summary(result) -> dict:
    """The JSON document.

    Keys: ``per_pair`` (pair → method → mean_error_px, the mean over seeds;
    null for a failure), ``mean_error_px`` (method → mean over pairs; null
    if a pair failed), ``median_error_px``, ``peers``/``hafpipe``/
    ``flagged`` (method names; ``flagged`` maps to the reason),
    ``best_peer``, ``best_hafpipe``, ``skipped`` (method → reason),
    ``pairs`` (match counts, GT inlier ratio, the truth's own error,
    ``validation``: ``annotated`` or ``grid``),
    ``threshold_px``, ``sweep`` (threshold → {mean_error_px, median_error_px,
    best_peer, best_hafpipe}, the reported threshold included), ``seeds``,
    ``seconds``.
    """
    per_pair, mean, median = _means(result)
    peers = [m for m in result.methods if m in result.roles["peers"]]
    ours = [m for m in result.methods if m in result.roles["hafpipe"]]
    sweep = {}
    for thr in [result.threshold] + list(result.sweep):
        _, mn, md = _means(result, thr)
        sweep[f"{thr:g}"] = {"mean_error_px": mn, "median_error_px": md,
                             "best_peer": _best(mn, peers), "best_hafpipe": _best(mn, ours)}
    return {
        "dataset": DATASETS[result.dataset][1],
        "command": result.command,
        "per_pair": per_pair,
        "mean_error_px": mean,
        "median_error_px": median,
        "peers": peers,
        "hafpipe": ours,
        "flagged": {m: FLAG_NOTE for m in result.methods
                    if m in result.roles["flagged"]},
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


def csv_rows(result) -> list[dict]:
    """One row per pair, threshold, method and seed."""
    return [dict(r) for r in result.runs]


def _n_validation(p: dict) -> str:
    return f"{p['n_validation']} *" if p.get("validation") == "grid" else str(p["n_validation"])


def _label(result, m: str) -> str:
    return (f"{m} †" if m in result.roles["flagged"]
            else (f"{m} ‡" if m in result.roles["ablation"] else m))


def _timing(result) -> dict:
    """method → (median seconds, median over pairs of its time / OpenCV's), at the
    reported threshold."""
    runs = [r for r in result.runs if r["threshold_px"] == result.threshold]
    if not runs or "opencv" not in result.methods:
        return {}
    return report.median_times(((r["method"], r["pair"], r["seconds"]) for r in runs),
                               result.methods)


def markdown(result) -> str:
    """The report: per-pair errors, means, medians, the comparison."""
    f = report.fmt
    per_pair, mean, median = _means(result)
    title, _, data = DATASETS[result.dataset]
    lines = [f"# {title}: single-homography accuracy\n", report.run_header(result.command)]
    lines.append(f"{data}; mean over {result.seeds} seed(s). Matches: the pipeline's ASIFT "
                 "with its affine frames; refined ACs by photometric refinement. Inlier "
                 f"threshold {result.threshold:g} px for every method.\n")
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
          _n_validation(p), f"{p['truth_error_px']:.1e}"] for p in result.pairs]))
    grid = [p for p in result.pairs if p.get("validation") == "grid"]
    if grid and result.dataset == "homogr":
        cols, rows = grid[0]["grid"]
        lines.append(f"\n\\* {', '.join(p['pair'] for p in grid)}: no annotated points (only "
                     f"`_model.txt`); scored on the points of a {cols}×{rows} grid over image "
                     "A that the ground-truth H maps inside image B.\n")
    elif grid:
        cols, rows = grid[0]["grid"]
        lines.append(f"\n\\* validation points: the cell centres of a {cols}×{rows} grid "
                     "over image 1 that the ground-truth H maps inside image k.\n")
    lines.append("\n## Mean transfer error (px) on the validation points\n")
    rows = [[p] + [f(per_pair[p][m], 2) for m in result.methods] for p in per_pair]
    rows.append(["**mean**"] + [f"**{f(mean[m], 2)}**" for m in result.methods])
    rows.append(["median"] + [f(median[m], 2) for m in result.methods])
    lines.append(report.markdown_table(["pair"] + [_label(result, m) for m in result.methods],
                                       rows))
    peers = [m for m in result.methods if m in result.roles["peers"]]
    ours = [m for m in result.methods if m in result.roles["hafpipe"]]
    bp, bo = _best(mean, peers), _best(mean, ours)
    if bp and bo:
        worst_peer = max(mean[m] for m in peers)
        verdict = ("at or below every peer's mean" if mean[bo] <= min(mean[m] for m in peers)
                   else f"above the best peer ({bp}, {f(mean[bp], 2)} px)")
        lines.append(f"\nBest hafpipe method: `{bo}` {f(mean[bo], 2)} px mean — {verdict}. "
                     f"Best peer: `{bp}` {f(mean[bp], 2)} px; worst peer "
                     f"{f(worst_peer, 2)} px.\n")
    if any(m in result.roles["ablation"] for m in result.methods):
        lines.append("‡ an OpenCV peer on hafpipe's refined subset (the matches whose AC the "
                     "refinement accepted, with the refined points): an ablation, not a peer.\n")
    if any(m in result.roles["flagged"] for m in result.methods):
        lines.append(f"† {FLAG_NOTE}.\n")
    timing = _timing(result)
    if timing:
        lines.append("\n## Time per estimate (same run, same data)\n")
        lines.append("Median over pairs × seeds of the wall time of one estimate, and the median "
                     "over pairs of its ratio to OpenCV RANSAC's median on the same pair.\n")
        lines.append(report.markdown_table(
            ["method", "median ms", "× OpenCV RANSAC"],
            [[_label(result, m), f(1e3 * timing[m][0], 2), f(timing[m][1], 2)]
             for m in result.methods if m in timing]))
    if result.sweep:
        lines.append("\n## Threshold sensitivity: mean (median) over the pairs, px\n")
        rows = []
        for thr in sorted([result.threshold] + list(result.sweep)):
            _, mn, md = _means(result, thr)
            rows.append([f"{thr:g}" + (" (reported)" if thr == result.threshold else "")]
                        + [f"{f(mn[m], 2)} ({f(md[m], 2)})" for m in result.methods]
                        + [f"{_best(mn, ours) or '—'} / {_best(mn, peers) or '—'}"])
        lines.append(report.markdown_table(
            ["threshold (px)"] + [_label(result, m) for m in result.methods]
            + ["best hafpipe / best peer"], rows))
    if result.skipped:
        lines.append("Skipped: " + "; ".join(f"`{m}` ({why})"
                                             for m, why in result.skipped.items()) + ".\n")
    failures = [r for r in result.runs if r["failure"]]
    if failures:
        lines.append("Failures (counted as an infinite error): " + "; ".join(
            f"{r['pair']} {r['method']} seed {r['seed']}: {r['failure']}"
            for r in failures) + ".\n")
    lines.append("Protocol: see the docstring of `hafpipe/eval/homogr.py`"
                 + (" and `hafpipe/eval/oxford.py`" if result.dataset == "oxford" else "")
                 + ".\n")
    return "\n".join(lines)
