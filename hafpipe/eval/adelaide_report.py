"""The outputs of ``hafpipe eval adelaide``: per-method summaries of an
:class:`~hafpipe.eval.adelaide.AdelaideResult`, its markdown report, CSV
rows and JSON document."""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import asdict

import numpy as np

from .. import report

__all__ = ["PROGRESSIVE_X_MEAN", "summary", "json_summary", "csv_rows", "markdown"]

#: Published anchor (Barath & Matas, Progressive-X, ICCV 2019): mean
#: misclassification over the 19 AdelaideRMF homography sequences, 4 px.
PROGRESSIVE_X_MEAN = 0.064


def summary(result, method: str) -> dict:
    """``{"per_sequence": {seq: {...}}, "mean_misclassification": float, …}`` of a method.

    Per sequence: ``misclassification`` (mean over seeds, 0–1),
    ``misclassification_per_seed``, ``n_planes_true``, ``n_planes_found``
    (the most frequent count over seeds), ``n_planes_found_per_seed``,
    ``seconds`` (median over seeds and repeats). Also the mean over
    sequences of each seed (``mean_misclassification_per_seed``).
    """
    per = {}
    for s in result.sequences:
        runs = sorted((r for r in result.runs
                       if r["sequence"] == s["sequence"] and r["method"] == method),
                      key=lambda r: r["seed"])
        if not runs:
            continue
        found = [r["n_planes_found"] for r in runs]
        per[s["sequence"]] = {
            "misclassification": float(np.mean([r["misclassification"] for r in runs])),
            "misclassification_per_seed": [r["misclassification"] for r in runs],
            "n_planes_true": s["n_planes_true"],
            "n_planes_found": Counter(found).most_common(1)[0][0],
            "n_planes_found_per_seed": found,
            "seconds": float(np.median([r["seconds"] for r in runs])),
        }
    per_seed = np.array([v["misclassification_per_seed"] for v in per.values()])
    return {
        "description": result.descriptions[method],
        "per_sequence": per,
        "mean_misclassification": float(np.mean([v["misclassification"] for v in per.values()]))
        if per else math.nan,
        "mean_misclassification_per_seed": per_seed.mean(axis=0).tolist() if per else [],
    }


def json_summary(result) -> dict:
    """The JSON document.

    Top level: the default method (the first of ``result.methods``) —
    ``method``, ``per_sequence`` (seq → {misclassification (0–1),
    n_planes_true, n_planes_found, seconds, …}) and
    ``mean_misclassification``; ``methods``: the same structure for every
    method run (the default included); ``baselines``: the names of the
    others; ``skipped`` (method → why it was not run: its ACs need images
    that a sequence lacks; empty normally); plus ``options``, ``seeds``,
    ``repeats``, ``sequences`` (data and AC statistics, ``ac_valid_*`` null
    for a sequence without images) and the published ``anchor``.
    """
    main = result.methods[0]
    sums = {m: summary(result, m) for m in result.methods}
    return {
        "dataset": "AdelaideRMF homography sequences (Wong et al., ICCV 2011)",
        "command": result.command,
        "method": main,
        "per_sequence": sums[main]["per_sequence"],
        "mean_misclassification": sums[main]["mean_misclassification"],
        "methods": sums,
        "baselines": [m for m in result.methods if m != main],
        "seeds": result.seeds,
        "repeats": result.repeats,
        "options": asdict(result.options),
        "refined_acs": result.refined_acs,
        "skipped": dict(result.skipped),
        "sequences": {s["sequence"]: {k: v for k, v in s.items() if k != "sequence"}
                      for s in result.sequences},
        "anchor": {"progressive_x_mean_misclassification": PROGRESSIVE_X_MEAN,
                   "note": "Barath & Matas, ICCV 2019: 19 sequences, 4 px threshold"},
        "seconds": result.seconds,
    }


def csv_rows(result) -> list[dict]:
    """One row per sequence, method and seed."""
    return [dict(r) for r in result.runs]


def markdown(result) -> str:
    """The report: settings, per-sequence table of every method, notes."""
    f = report.fmt
    o = result.options
    sums = {m: summary(result, m) for m in result.methods}
    lines = ["# AdelaideRMF multi-plane segmentation\n", report.run_header(result.command)]
    lines.append("Data: AdelaideRMF homography sequences, H. S. Wong, T.-J. Chin, J. Yu, "
                 "D. Suter, \"Dynamic and hierarchical multi-structure geometric model "
                 "fitting\", ICCV 2011. The given labelled correspondences are segmented (no "
                 "matching). Metric: misclassification error — share of all points (gross "
                 "outliers included) whose label differs from the ground truth after the best "
                 "one-to-one matching of found to true planes (outliers are a class of their "
                 "own).\n")
    lines.append(f"Settings (the same for every sequence): RANSAC threshold "
                 f"{o.find_threshold:g} px, assignment threshold {o.assign_threshold:g} px, "
                 f"min support {o.min_support}, ≤ {o.max_planes} planes, merge when ≤ "
                 f"{100 * o.merge_max_lost:g} % of the union is lost and the mixing index is ≥ "
                 f"{o.merge_min_mixing:g} ({o.mixing_neighbours}-NN); spatial term "
                 f"λ = {o.spatial_weight:g} on the {o.spatial_neighbours}-NN graph, "
                 f"coherence ≥ {o.min_coherence:g}, label cost {o.merge_label_cost:g} × "
                 f"min support; ACs refined "
                 f"(patch radius {o.refine_patch_radius:g} px, NCC ≥ {o.refine_min_ncc:g})"
                 + ("" if result.refined_acs else " — refinement unavailable: neighbour fits")
                 + f". {result.seeds} seed(s) per method; errors are means over seeds, "
                 f"seconds the median segmentation time (ACs excluded). Total "
                 f"{result.seconds:.0f} s.\n")
    lines.append("Methods:\n")
    lines += [f"- `{m}` — {result.descriptions[m]}" for m in result.methods]
    lines.append("\n## Misclassification (%) per sequence\n")
    header = ["sequence", "points", "outliers", "planes"]
    for m in result.methods:
        header += [f"{m} (%)", f"{m} planes"]
    header.append(f"{result.methods[0]} s")
    rows = []
    for s in result.sequences:
        row = [s["sequence"], s["n"], f"{100 * s['n_outliers'] / s['n']:.0f} %",
               s["n_planes_true"]]
        for m in result.methods:
            v = sums[m]["per_sequence"].get(s["sequence"])
            row += [f(100 * v["misclassification"], 2) if v else "—",
                    v["n_planes_found"] if v else "—"]
        v = sums[result.methods[0]]["per_sequence"].get(s["sequence"])
        row.append(f(v["seconds"], 2) if v else "—")
        rows.append(row)
    mean_row = ["**mean**", "", "", ""]
    for m in result.methods:
        mean_row += [f"**{f(100 * sums[m]['mean_misclassification'], 2)}**", ""]
    mean_row.append("")
    rows.append(mean_row)
    lines.append(report.markdown_table(header, rows))
    if result.seeds > 1:
        lines.append("\nMean over the sequences, per seed (%):\n")
        lines.append(report.markdown_table(
            ["method"] + [f"seed {i}" for i in range(result.seeds)] + ["worst"],
            [[m] + [f(100 * v, 2) for v in sums[m]["mean_misclassification_per_seed"]]
             + [f(100 * max(sums[m]["mean_misclassification_per_seed"]), 2)]
             for m in result.methods]))
    if any(s["ac_seconds"] is not None for s in result.sequences):
        lines.append("\n## ACs of the given points\n")
        lines.append(report.markdown_table(
            ["sequence", "accepted (inliers)", "accepted (outliers)", "seconds"],
            [[s["sequence"], "— (no images)" if s["ac_valid_inliers"] is None
              else f"{100 * s['ac_valid_inliers']:.0f} %",
              "—" if s["ac_valid_outliers"] is None else f"{100 * s['ac_valid_outliers']:.0f} %",
              f(s["ac_seconds"], 2)] for s in result.sequences]))
    if result.skipped:
        lines.append("\nSkipped: " + "; ".join(f"`{m}` ({why})"
                                               for m, why in result.skipped.items()) + ".\n")
    lines.append(f"\nPublished anchor: Progressive-X (Barath & Matas, ICCV 2019) "
                 f"{100 * PROGRESSIVE_X_MEAN:.1f} % mean over the 19 sequences of the full set "
                 f"(4 px). This folder has {len(result.sequences)} of them, so the means are "
                 "not directly comparable.\n")
    lines.append("Protocol and the reasons for each step: see the docstring of "
                 "`hafpipe/eval/adelaide.py`.\n")
    return "\n".join(lines)
