"""The outputs of ``hafpipe eval vgg``: the summaries of a
:class:`~hafpipe.eval.vgg.VGGResult` (floors, ratios, sparse medians), its
markdown report, long-format CSV rows and JSON document."""
from __future__ import annotations

import math

import numpy as np

from .. import report
from ..methods import MethodSpec
from .vgg_methods import SIMULATED, SOURCES, dense_label, ratio_pairs, sparse_label

__all__ = ["dense_timing", "relative_to", "floors", "sparse_medians", "sparse_ratios",
           "json_summary", "csv_rows", "markdown"]


def dense_timing(result) -> dict:
    """method → (median seconds, median over planes of its time / OpenCV RSC's)."""
    return report.median_times(((r["method"], (r["pair"], r["plane"]), r["seconds"])
                                for r in result.dense if "seconds" in r),
                               result.dense_methods)


def _dense_by_plane(result) -> dict:
    """{(pair, plane): {method: rms}}."""
    out: dict = {}
    for r in result.dense:
        out.setdefault((r["pair"], r["plane"]), {})[r["method"]] = r["rms_px"]
    return out


def relative_to(result, reference: str) -> dict:
    """method → mean over planes of rms / rms_reference (planes where both are finite)."""
    by_plane = _dense_by_plane(result)
    out = {}
    for m in result.dense_methods:
        ratios = [v[m] / v[reference] for v in by_plane.values()
                  if reference in v and m in v and np.isfinite(v[m]) and np.isfinite(v[reference])
                  and v[reference] > 0]
        out[m] = float(np.mean(ratios)) if ratios else math.nan
    return out


def floors(result) -> dict:
    """{(pair, plane): floor_px} of the evaluated planes."""
    return {(r["pair"], r["plane"]): r["floor_px"] for r in result.plane_rows if r["evaluated"]}


def sparse_medians(result, excess: bool = False):
    """method → {k: median rms over all draws (failures = ∞)}, and failure counts.

    With ``excess`` each draw's error is first reduced to its excess over the
    plane's floor, ``√max(rms² − floor², 0)`` — the part of the error due to
    the estimate if it and the ground truth's own error were independent (an
    approximation, for reading ratios between methods near the floor).
    """
    fl = floors(result)   # sparse draws exist on evaluated planes only
    med, fails = {}, {}
    for m in result.sparse_methods:
        for k in result.ks:
            rows = [r for r in result.sparse if r["method"] == m and r["k"] == k]
            if not rows:
                continue
            v = np.array([r["rms_px"] for r in rows], dtype=np.float64)
            if excess:
                f = np.array([fl[(r["pair"], r["plane"])] for r in rows])
                with np.errstate(invalid="ignore"):
                    v = np.where(np.isfinite(v), np.sqrt(np.maximum(v ** 2 - f ** 2, 0.0)), v)
            med.setdefault(m, {})[k] = float(np.median(v))
            fails.setdefault(m, {})[k] = int(np.sum(~np.isfinite(v)))
    return med, fails


def sparse_ratios(med: dict) -> list[tuple[str, str, dict]]:
    """(numerator, denominator, {k: ratio of medians}) of HA/DLT and HAF/3PT per source."""
    out = []
    for num_family, den in ratio_pairs():
        for s in (*SOURCES, *SIMULATED):
            num = str(MethodSpec(num_family, s))
            for d in ([den, str(MethodSpec(den, "refined"))] if s == "refined" else [den]):
                if num in med and d in med:
                    r = {k: med[num][k] / med[d][k] for k in med[num] if k in med[d]
                         and med[d][k] > 0}
                    if r:
                        out.append((num, d, r))
    return out


def json_summary(result) -> dict:
    """The ``--json`` document (keys per_plane, relative_to_opencv, floor_px, sparse)."""
    fl = floors(result)
    med, _ = sparse_medians(result)
    return {
        "per_plane": [{"pair": r["pair"], "plane": r["plane"], "method": r["method"],
                       "rms_px": r["rms_px"]} for r in result.dense],
        "relative_to_opencv": relative_to(result, "opencv") if "opencv" in result.dense_methods
        else {},
        "floor_px": float(np.mean(list(fl.values()))) if fl else math.nan,
        "sparse": {m: {str(k): v for k, v in ks.items()} for m, ks in med.items()},
        "sparse_excess": {m: {str(k): v for k, v in ks.items()}
                          for m, ks in sparse_medians(result, excess=True)[0].items()},
    }


def csv_rows(result) -> list[dict]:
    """Long-format rows: every dense estimate, every sparse draw, every floor."""
    rows = []
    for r in result.plane_rows:
        for kind in ("floor_px", "fit_floor_px"):
            rows.append({"protocol": "truth", "pair": r["pair"], "plane": r["plane"],
                         "method": kind.replace("_px", ""), "k": None, "draw": None,
                         "rms_px": r[kind], "n": r["n_corners"]})
    for r in result.dense:
        rows.append({"protocol": "dense", "pair": r["pair"], "plane": r["plane"],
                     "method": r["method"], "k": None, "draw": None, "rms_px": r["rms_px"],
                     "n": r.get("n_fit")})
    for r in result.sparse:
        rows.append({"protocol": "sparse", "pair": r["pair"], "plane": r["plane"],
                     "method": r["method"], "k": r["k"], "draw": r["draw"],
                     "rms_px": r["rms_px"], "n": r["k"]})
    return rows


def markdown(result) -> str:
    """The report: planes, dense per plane, dense summary, sparse medians."""
    f = report.fmt
    lines = [f"# VGG real-data evaluation: {result.sequence} (Barath & Hajder, section 4.2)\n",
             report.run_header(result.command)]
    t = result.seconds
    lines.append(f"Time: {t.get('total', 0):.0f} s (matching {t.get('match', 0):.0f} s, "
                 f"refinement {t.get('refine', 0):.0f} s, dense {t.get('dense', 0):.0f} s, "
                 f"RHE {t.get('rhe', 0):.0f} s, sparse {t.get('sparse', 0):.0f} s; "
                 "cached matches cost nothing).\n")
    o = result.config
    if o is not None:
        lines.append(f"Settings: config `{result.preset or 'default'}`; 3D plane threshold "
                     f"{o.plane_threshold:g} × scene scale, ≥ {o.plane_min_points} points, "
                     f"≥ {o.plane_min_angle_deg:g}° apart; GT corners reprojected within "
                     f"{o.corner_max_reprojection_px:g} px, ≥ {o.min_corners} per plane and "
                     f"pair; selection: GT-H transfer < {o.select_px:g} px and Sampson "
                     f"< {o.epipolar_px:g} px; fit share {o.fit_fraction:g}; seed {o.seed}.\n")
    lines.append("Protocol: see the docstring of `hafpipe/eval/vgg.py`. Ground-truth planes "
                 "come from the 3D points; a plane's ground-truth H selects the pipeline's "
                 "correspondences on it (and only that); every error is the RMS transfer "
                 "error (px) on the plane's ground-truth corner matches, which no method "
                 "sees. Floor: the ground-truth H's own error on them; fit floor: a DLT "
                 "fitted to the corner matches themselves.\n")
    lines.append("## Ground-truth planes\n")
    lines.append(report.markdown_table(
        ["plane", "3D points", "normal (world)", "d", "RMS distance"],
        [[f"P{k}", len(p.points), "(" + ", ".join(f"{v:+.3f}" for v in p.n) + ")",
          f"{p.d:.3f}", f"{p.rms:.4f}"] for k, p in enumerate(result.planes3d)]))
    lines.append("\n" + report.markdown_table(
        ["pair", "plane", "GT corners", "correspondences", "floor (px)", "fit floor (px)",
         "evaluated"],
        [[r["pair"], r["plane"], r["n_corners"], r["n_correspondences"], f(r["floor_px"]),
          f(r["fit_floor_px"]), "yes" if r["evaluated"] else "no"] for r in result.plane_rows]))
    by_plane = _dense_by_plane(result)
    keys = list(by_plane)
    if keys:
        lines.append("\n## Dense: RMS error (px) per plane\n")
        fl = floors(result)
        rows = [[dense_label(m)] + [f(by_plane[key].get(m)) for key in keys]
                for m in result.dense_methods]
        rows.append(["*floor (GT H)*"] + [f(fl.get(key)) for key in keys])
        lines.append(report.markdown_table(["method"] + [f"{p} {q}" for p, q in keys], rows))
        lines.append("\n## Dense: summary over planes\n")
        rel_cv = relative_to(result, "opencv") if "opencv" in result.dense_methods else {}
        rel_mg = relative_to(result, "magsac") if "magsac" in result.dense_methods else {}
        rows = []
        for m in result.dense_methods:
            v = [by_plane[key].get(m, math.nan) for key in keys]
            rel_fl = [a / fl[key] for a, key in zip(v, keys) if np.isfinite(a) and key in fl]
            rows.append([dense_label(m), f(np.nanmean(v) if np.isfinite(v).any() else None),
                         f"{100 * rel_cv[m]:.0f} %" if np.isfinite(rel_cv.get(m, math.nan))
                         else "—",
                         f"{100 * rel_mg[m]:.0f} %" if np.isfinite(rel_mg.get(m, math.nan))
                         else "—",
                         f(np.mean(rel_fl), 2) if rel_fl else "—",
                         f"{int(np.isfinite(v).sum())}/{len(keys)}"])
        fv = list(fl.values())
        rows.append(["*floor (GT H)*", f(np.mean(fv)), "", "", "1.00", f"{len(fv)}/{len(keys)}"])
        lines.append(report.markdown_table(
            ["method", "mean RMS (px)", "vs OpenCV RSC", "vs MAGSAC", "× floor", "planes"], rows))
        lines.append("\n\"vs\" columns: mean over planes of the per-plane ratio (the paper's "
                     "Table 3: 3PT 79 %, HA 67 %, HAF 66 %, RHE AVG 119 %, RHE MIN 57 % of "
                     "OpenCV).\n")
        timing = dense_timing(result)
        if timing:
            lines.append("\n## Dense: time per estimate (same run, same data)\n")
            lines.append("Median over planes of one estimate's wall time, and the median over "
                         "planes of its ratio to OpenCV RSC on the same plane (RHE, timed per "
                         "plane for all its edges at once, is left out).\n")
            lines.append(report.markdown_table(
                ["method", "median ms", "× OpenCV RSC"],
                [[dense_label(m), f(1e3 * t, 2), f(r, 2)] for m, (t, r) in timing.items()]))
    med, fails = sparse_medians(result)
    if med:
        lines.append(f"\n## Sparse: median RMS error (px) from k correspondences "
                     f"({result.draws} draws per k and plane)\n")
        rows = []
        for m in result.sparse_methods:
            if m not in med:
                continue
            cells = []
            for k in result.ks:
                if k not in med[m]:
                    cells.append("")
                    continue
                c = f(med[m][k])
                if fails[m][k]:
                    c += f" ({fails[m][k]} failed)"
                cells.append(c)
            rows.append([sparse_label(m)] + cells)
        lines.append(report.markdown_table(["method"] + [f"k={k}" for k in result.ks], rows))
        lines.append("\nFailures (degenerate samples) count as an infinite error in the "
                     "median. Delaunay ACs of a draw come from the plane's full mesh. "
                     "\"refined points\": the points of the refined ACs (x2 moved by the "
                     "photometric refinement), the points HA/HAF (refined) use. "
                     "\"simulated ACs, σ\": the ground-truth plane H's affines at the "
                     "points, each entry perturbed by N(0, (σ‖A‖/2)²), on the matched "
                     "(ASIFT) points that DLT and 3PT use: what HA/HAF would reach with ACs "
                     "of that relative error on these planes and points.\n")
        exc, _ = sparse_medians(result, excess=True)
        lines.append("\n### Sparse: median excess over the floor, √max(rms² − floor², 0) (px)\n")
        lines.append(report.markdown_table(
            ["method"] + [f"k={k}" for k in result.ks],
            [[sparse_label(m)] + [f(exc[m].get(k)) if k in exc[m] else "" for k in result.ks]
             for m in result.sparse_methods if m in exc]))
        lines.append("\nThe ground-truth corners are themselves ~floor px off any plane-induced "
                     "H, so every error tends to the floor as k grows; the excess approximates "
                     "the estimate's own share (independence assumed).\n")
        ratios = sparse_ratios(med)
        if ratios:
            lines.append("\n### Sparse: ratios of the medians\n")
            rows = [[f"{sparse_label(a)} / {sparse_label(b)}"]
                    + [f(r.get(k), 2) if k in r else "" for k in result.ks]
                    for a, b, r in ratios]
            ratios_x = dict(((a, b), r) for a, b, r in sparse_ratios(exc))
            rows += [[f"{sparse_label(a)} / {sparse_label(b)}, excess"]
                     + [f(r.get(k), 2) if k in r else "" for k in result.ks]
                     for (a, b), r in ratios_x.items()]
            lines.append(report.markdown_table(["ratio"] + [f"k={k}" for k in result.ks], rows))
    return "\n".join(lines)
