"""The outputs of ``hafpipe eval planes``: the summary figures of a
:class:`~hafpipe.eval.planes.PlanesResult`, its markdown report, CSV rows
and JSON document (docs/formats.md, "Evaluation outputs")."""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from .. import report
from .planes_match import match_planes

__all__ = ["summary", "sensitivity", "json_summary", "csv_rows", "markdown"]

#: The support thresholds (px) the report re-scores the same runs at.
SENSITIVITY_PX = (2.0, 5.0)


def _finite(values) -> list[float]:
    return [float(v) for v in values if v is not None and math.isfinite(v)]


def summary(result) -> dict:
    """The headline figures: counts, mean/max normal error, coverage, the target.

    Returns
    -------
    dict with ``n_pairs``, ``n_pairs_failed``, ``n_gt_planes`` (scored
    plane × pair), ``n_found``, ``n_within_target``, ``n_spurious`` (and per
    kind), ``mean_normal_error_deg``, ``median_normal_error_deg``,
    ``max_normal_error_deg``, ``mean_coverage`` (over found planes),
    ``target_deg`` and ``target_met`` (every plane found within
    ``target_deg`` and no spurious plane).
    """
    rows = result.per_plane
    errs = _finite(r["normal_error_deg"] for r in rows if r["found"])
    target = result.config.target_deg
    within = sum(1 for r in rows if r["found"] and r["normal_error_deg"] is not None
                 and math.isfinite(r["normal_error_deg"]) and r["normal_error_deg"] <= target)
    kinds = {}
    for s in result.spurious:
        kinds[s["kind"]] = kinds.get(s["kind"], 0) + 1
    cover = _finite(r["coverage"] for r in rows if r["found"])
    return {
        "n_pairs": len(result.runs),
        "n_pairs_failed": sum(1 for r in result.runs if not r.ok),
        "n_gt_planes": len(rows),
        "n_found": sum(1 for r in rows if r["found"]),
        "n_within_target": within,
        "n_spurious": len(result.spurious),
        "spurious_by_kind": kinds,
        "mean_normal_error_deg": float(np.mean(errs)) if errs else math.nan,
        "median_normal_error_deg": float(np.median(errs)) if errs else math.nan,
        "max_normal_error_deg": float(np.max(errs)) if errs else math.nan,
        "mean_coverage": float(np.mean(cover)) if cover else math.nan,
        "target_deg": target,
        "target_met": bool(rows) and within == len(rows) and not result.spurious,
    }


def sensitivity(result, support_px=SENSITIVITY_PX) -> list[tuple[float, dict]]:
    """The headline figures of the same runs re-scored at other ``support_px``.

    Returns
    -------
    list of (support_px, :func:`summary` dict), the evaluation's own
    threshold included, in increasing order.
    """
    out = []
    for px in sorted({*support_px, result.config.support_px}):
        cfg = dataclasses.replace(result.config, support_px=px)
        again = dataclasses.replace(result, config=cfg, per_plane=[], spurious=[], unscored=[])
        for name, found, planes in result.scored_inputs:
            m = match_planes(found, planes, cfg)
            again.per_plane += [{"pair": name, **r} for r in m.per_plane]
            again.spurious += [{"pair": name, **r} for r in m.spurious]
        out.append((px, summary(again)))
    return out


def json_summary(result) -> dict:
    """The JSON document (keys ``per_plane``, ``spurious``, ``mean_normal_error_deg``, …)."""
    s = summary(result)
    keep = ("pair", "gt_plane", "n_points", "found", "normal_error_deg", "coverage", "plane",
            "n_inliers", "purity", "points_normal_error_deg", "nearest_normal_deg")
    return {
        "sequence": result.sequence,
        "command": result.command,
        "per_plane": [{k: r[k] for k in keep} for r in result.per_plane],
        "spurious": [{k: r[k] for k in ("pair", "plane", "n_inliers", "reason", "kind",
                                        "shares")} for r in result.spurious],
        "unscored": list(result.unscored),
        "mean_normal_error_deg": s["mean_normal_error_deg"],
        "summary": s,
        "pairs": [{"pair": r.pair, "ok": r.ok, "error": r.error, "n_matches": r.n_matches,
                   "n_found_planes": r.n_found, "stage_seconds": r.stage_seconds}
                  for r in result.runs],
        "ground_truth_planes": [{"plane": f"P{k}", "n_points": len(p.points),
                                 "normal_world": [float(v) for v in p.n], "d": float(p.d),
                                 "rms": float(p.rms),
                                 "scored": len(p.points) >= result.config.min_points}
                                for k, p in enumerate(result.world_planes)],
        "config": {"evaluation": result.config.settings(),
                   "pipeline": result.pipeline_config},
    }


def csv_rows(result) -> list[dict]:
    """One row per scored ground-truth plane and pair, then one per spurious plane."""
    rows = []
    for r in result.per_plane:
        rows.append({"kind": "gt_plane", "pair": r["pair"], "gt_plane": r["gt_plane"],
                     "plane": r["plane"], "n_points": r["n_points"],
                     "n_inliers": r["n_inliers"], "found": r["found"],
                     "normal_error_deg": r["normal_error_deg"],
                     "points_normal_error_deg": r["points_normal_error_deg"],
                     "coverage": r["coverage"], "purity": r["purity"], "reason": None})
    for r in result.spurious:
        rows.append({"kind": "spurious", "pair": r["pair"], "gt_plane": None,
                     "plane": r["plane"], "n_points": None, "n_inliers": r["n_inliers"],
                     "found": None, "normal_error_deg": None, "points_normal_error_deg": None,
                     "coverage": None, "purity": None, "reason": r["reason"]})
    return rows


def _sensitivity_text(result) -> str:
    """The summary at other support thresholds (empty without stored inputs)."""
    if not result.scored_inputs:
        return ""
    rows = [[f"{px:g}" + (" (this report)" if px == result.config.support_px else ""),
             f"{s['n_found']}/{s['n_gt_planes']}", f"{s['n_within_target']}/{s['n_gt_planes']}",
             _deg(s["mean_normal_error_deg"]), str(s["n_spurious"])]
            for px, s in sensitivity(result)]
    return ("Re-scored at other support thresholds (same runs, same rules):\n\n"
            + report.markdown_table(["support (px)", "found", f"within "
                                     f"{result.config.target_deg:g}°", "mean normal error",
                                     "spurious"], rows) + "\n")


def _deg(v) -> str:
    return report.fmt(v, 2) + "°" if v is not None and math.isfinite(v) else "—"


def markdown(result) -> str:
    """The report: settings, ground-truth planes, per plane and pair, spurious planes."""
    f = report.fmt
    o = result.config
    s = summary(result)
    lines = [f"# The main job end to end: planes and normals on {result.sequence}\n",
             report.run_header(result.command),
             f"Time: {result.seconds:.0f} s for {s['n_pairs']} pairs in this invocation "
             "(up-to-date stages are skipped); the runs' own stage times: "
             f"{sum(r.stage_seconds or 0.0 for r in result.runs):.0f} s.\n",
             "Protocol: `hafpipe/eval/planes.py` and `hafpipe/eval/planes_match.py` "
             "(docstrings). `hafpipe run` (the same code) on every consecutive calibrated "
             "pair, from the images and the cameras; ground-truth planes by sequential "
             "RANSAC on the published 3D points; a found plane is on a ground-truth plane "
             "when the majority of its inliers support it (transfer error under the plane's "
             "ground-truth H and position inside its projected region); normals compared "
             "in the camera-1 frame.\n",
             f"Settings: pipeline config `{o.preset or 'default'}`"
             + (f" with {', '.join(f'`{x}`' for x in o.overrides)}" if o.overrides else "")
             + f"; 3D plane threshold {o.plane_threshold:g} × scene scale, planes of "
             f"≥ {o.plane_min_points} points ≥ {o.plane_min_angle_deg:g}° apart, scored with "
             f"≥ {o.min_points} points; in a pair, ≥ {o.min_corners} of its points seen in "
             f"both views (reprojected within {o.corner_max_reprojection_px:g} px); support: "
             f"transfer < {o.support_px:g} px inside the region + {o.region_margin_px:g} px; "
             f"majority > {o.majority:g}; seed {o.seed}.\n",
             "## Summary\n",
             report.key_value_table([
                 ("ground-truth planes (plane × pair)", str(s["n_gt_planes"])),
                 ("found", f"{s['n_found']}/{s['n_gt_planes']}"),
                 (f"normal within {o.target_deg:g}°", f"{s['n_within_target']}/"
                                                      f"{s['n_gt_planes']}"),
                 ("mean / median / max normal error", f"{_deg(s['mean_normal_error_deg'])} / "
                  f"{_deg(s['median_normal_error_deg'])} / {_deg(s['max_normal_error_deg'])}"),
                 ("mean coverage of the found planes", f(s["mean_coverage"], 2)),
                 ("spurious planes", str(s["n_spurious"]) + (
                     " (" + ", ".join(f"{k} {v}" for k, v in s["spurious_by_kind"].items())
                     + ")" if s["spurious_by_kind"] else "")),
                 ("pairs whose run failed", f"{s['n_pairs_failed']}/{s['n_pairs']}"),
                 ("target (every plane found within "
                  f"{o.target_deg:g}°, no spurious plane)", "met" if s["target_met"]
                  else "not met"),
             ]) + "\n",
             _sensitivity_text(result),
             "## Ground-truth planes (world frame of the P matrices)\n",
             report.markdown_table(
                 ["plane", "3D points", "normal (world)", "d", "RMS distance", "scored"],
                 [[f"P{k}", len(p.points), "(" + ", ".join(f"{v:+.3f}" for v in p.n) + ")",
                   f"{p.d:.3f}", f"{p.rms:.4f}", "yes" if len(p.points) >= o.min_points
                   else "no"] for k, p in enumerate(result.world_planes)]),
             "\n## Per ground-truth plane and pair\n",
             report.markdown_table(
                 ["pair", "GT plane", "corners", "found", "plane", "inliers", "purity",
                  "normal error", "AC normals' error", "coverage", "nearest normal"],
                 [[r["pair"], r["gt_plane"], r["n_points"], "yes" if r["found"] else "**no**",
                   "—" if r["plane"] is None else r["plane"], r["n_inliers"] or "—",
                   f(r["purity"], 2), _deg(r["normal_error_deg"]),
                   _deg(r["points_normal_error_deg"]), f(r["coverage"], 2),
                   _deg(r["nearest_normal_deg"])] for r in result.per_plane]),
             "\n*corners*: the plane's 3D points seen in both views; *purity*: the share of "
             "the found plane's inliers that support it; *normal error*: the run's "
             "`normals.json` normal (from its best H) against the truth, *AC normals' "
             "error*: the robust mean of its per-point normals from the ACs; *coverage*: "
             "the share of its corners (projected into image 1) inside the found plane's "
             "Delaunay mesh; *nearest normal*: the smallest angle between the truth and any "
             "found plane's normal (for a missed plane: how far the nearest one is).\n"]
    lines.append("\n## Spurious planes\n")
    if result.spurious:
        lines.append(report.markdown_table(
            ["pair", "plane", "inliers", "reason"],
            [[r["pair"], r["plane"], r["n_inliers"], r["reason"]] for r in result.spurious],
            align="lrrl"))
    else:
        lines.append("None.\n")
    if result.unscored:
        lines.append("\nFound planes on ground-truth planes too small to be scored: "
                     + "; ".join(f"{r['pair']} plane {r['plane']} on {r['gt_plane']} "
                                 f"({r['n_inliers']} inliers)" for r in result.unscored)
                     + ".\n")
    failed = [r for r in result.runs if not r.ok]
    lines.append("\n## Runs\n")
    lines.append(report.markdown_table(
        ["pair", "matches", "planes found", "stage seconds", "run"],
        [[r.pair, r.n_matches if r.n_matches is not None else "—", r.n_found,
          f(r.stage_seconds, 1), "ok" if r.ok else f"failed: {r.error}"] for r in result.runs],
        align="lrrrl"))
    if failed:
        lines.append("\nA failed run finds no plane.\n")
    return "\n".join(lines)
