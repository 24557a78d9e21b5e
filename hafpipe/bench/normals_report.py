"""The report of ``hafpipe bench normals``: the sections of ``normals.md``, ``normals.csv``.

Each ``*_section`` function returns its markdown and appends its long-format
rows ``(dataset, run, plane, quantity, method, value)`` to ``csv_rows``.
"""
from __future__ import annotations

import numpy as np

from .. import report
from ..report import markdown_table
from .normals_geometry import CLASS_TOL_DEG, angle_deg
from .normals_runs import METHODS, MODEL_HOUSE_PAIRS, PERPENDICULAR, SOURCES, label

#: The paper's time per RHE estimate (section 4.2), seconds.
PAPER_RHE_SECONDS = 0.5
#: Targets reported as pass/fail.
TARGET_NORMAL_DEG = 1.0
TARGET_RHE_MIN_PX = 1.0

CSV_HEADER = ("dataset", "run", "plane", "quantity", "method", "value")


# ---------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------

def fmt(x, digits: int = 2) -> str:
    """A table cell: ``digits`` decimals; "—" for None, NaN and inf; non-numbers as text."""
    return report.fmt(x, digits, inf="—", text=True)


def csv_text(rows) -> str:
    """``normals.csv`` from (dataset, run, plane, quantity, method, value) rows.

    Floats to 9 digits, NaN/inf empty; cells unquoted, their commas written ";".
    """
    return report.csv_text(rows, CSV_HEADER, float_format="{:.9g}", nan="", inf="",
                           float_types=(float, np.floating), quote=False, comma=";")


def _ordered_methods(dicts) -> list:
    seen = []
    for d in dicts:
        for k in d:
            if k not in seen and k != "truth":
                seen.append(k)
    order = {m: i for i, m in enumerate(METHODS)}
    return sorted(seen, key=lambda m: order.get(m, len(order)))


def samples_section(planes, unmatched, run_root, csv_rows) -> str:
    """Section 1 of ``normals.md`` (data_samples); appends its CSV rows to ``csv_rows``."""
    ds = "data_samples"
    out = ["## 1. data_samples: the rendered building corner (exact truth)\n\n",
           f"Run folder: `{run_root}`. Found planes are matched to the true planes by "
           "`labels_1.png` under their points (majority label; purity = share of the "
           "found plane's points on the true plane). The errors below use the points of "
           "the found plane that lie on the true plane.\n\n"]
    rows = []
    for sp in planes:
        m = sp.match
        rows.append([sp.name, "not found" if m is None else m.found_id,
                     "—" if m is None else m.n_points,
                     "—" if m is None else f"{100 * m.purity:.1f} %"])
        if m is not None:
            csv_rows += [(ds, "corner", sp.name, "found_plane", "", m.found_id),
                         (ds, "corner", sp.name, "n_points", "", m.n_points),
                         (ds, "corner", sp.name, "purity", "", m.purity)]
    out.append(markdown_table(["true plane", "found plane", "points", "purity"], rows))
    if unmatched:
        out.append("\nOther found planes (not the match of a true plane): " + ", ".join(
            f"plane {k} ({n} points, mostly {'background' if t is None else f'true plane {t}'})"
            for k, t, n in unmatched) + ".\n")
    found = [sp for sp in planes if sp.match is not None]
    methods = _ordered_methods(sp.normal_err for sp in found)
    names = [sp.name for sp in found]

    out.append(f"\n### Normal from each method's H: angular error (°), target < "
               f"{TARGET_NORMAL_DEG:g}°\n\n")
    rows = [["true H (check)"] + [fmt(sp.normal_err.get("truth"), 3) for sp in found]]
    for spec in methods:
        cells = []
        for sp in found:
            v = sp.normal_err.get(spec)
            cells.append(fmt(v) + ("" if v is None or not np.isfinite(v) or
                                   v < TARGET_NORMAL_DEG else " ✗"))
            csv_rows.append((ds, "corner", sp.name, "normal_error_deg", spec, v))
        rows.append([label(spec)] + cells)
    out.append(markdown_table(["normal from"] + names, rows))
    out.append("\n✗ = misses the 1° target.\n")

    out.append("\n### Per-point normals of each AC source (°)\n\n"
               "Median angle of the per-point normals to the true normal, the angle of "
               "their robust mean (the `normal_from_points` of normals.json) and the "
               "number of points.\n\n")
    rows = []
    for src in SOURCES:
        if not any(src in sp.points_count for sp in found):
            continue
        cells = []
        for sp in found:
            cells.append(f"{fmt(sp.points_median_err.get(src))} / "
                         f"{fmt(sp.points_robust_err.get(src))} ({sp.points_count.get(src, 0)})")
            csv_rows += [(ds, "corner", sp.name, "point_normals_median_error_deg", src,
                          sp.points_median_err.get(src)),
                         (ds, "corner", sp.name, "point_normals_robust_mean_error_deg", src,
                          sp.points_robust_err.get(src)),
                         (ds, "corner", sp.name, "point_normals_count", src,
                          sp.points_count.get(src))]
        rows.append([src] + cells)
    out.append(markdown_table(["AC source"] + [f"{n}: median / robust mean (points)" for n in names],
                        rows))

    out.append(f"\n### Transfer error against the true H (px), target RHE MIN < "
               f"{TARGET_RHE_MIN_PX:g} px\n\n"
               "`vs truth` = mean ‖H x1 − H_true x1‖ over the plane's points (0 for the "
               "true H); `÷ OpenCV` = its ratio to OpenCV's (the paper's Table 3 gives such "
               "ratios, of the RMS against the matched points); `RMS` = RMS transfer error "
               "against the matched points (the paper's metric: the true H's own RMS is the "
               "noise floor of the matches). RHE MIN picks its edge by this RMS over all the "
               "plane's points, as in the paper.\n\n")
    header = ["method"]
    for n in names:
        header += [f"{n} vs truth", f"{n} ÷ OpenCV", f"{n} RMS"]
    rows = [["true H"] + sum(([fmt(0.0, 3), "—", fmt(sp.rms_px.get("truth"), 3)]
                              for sp in found), [])]
    for spec in methods:
        cells = []
        for sp in found:
            v = sp.vs_truth_px.get(spec)
            ref = sp.vs_truth_px.get("opencv")
            ratio = v / ref if v is not None and ref and np.isfinite(ref) and ref > 0 else None
            flag = ""
            if spec == "rhe-min" and v is not None and np.isfinite(v):
                flag = " ✓" if v < TARGET_RHE_MIN_PX else " ✗"
            cells += [fmt(v, 3) + flag, fmt(ratio), fmt(sp.rms_px.get(spec), 3)]
            csv_rows += [(ds, "corner", sp.name, "mean_transfer_vs_truth_px", spec, v),
                         (ds, "corner", sp.name, "ratio_to_opencv", spec, ratio),
                         (ds, "corner", sp.name, "rms_vs_matches_px", spec,
                          sp.rms_px.get(spec))]
        rows.append([label(spec)] + cells)
    out.append(markdown_table(header, rows))
    for sp in found:
        csv_rows.append((ds, "corner", sp.name, "rms_vs_matches_px", "truth",
                         sp.rms_px.get("truth")))
    rhe_rows = []
    for sp in found:
        e = sp.rhe.get("rhe-min") or sp.rhe.get("rhe")
        if e:
            rhe_rows.append([sp.name, e.get("n_edges"), e.get("n_edges_ok"),
                             fmt(e.get("rhe_avg_rms_px"), 3)])
            csv_rows.append((ds, "corner", sp.name, "rhe_avg_rms_px", "rhe",
                             e.get("rhe_avg_rms_px")))
    if rhe_rows:
        out.append("\nRHE edges per plane and RHE AVG (mean over the edges of their RMS on "
                   "the plane's points, the paper's \"RHE AVG\"):\n\n")
        out.append(markdown_table(["true plane", "edges", "edges with a plane", "RHE AVG RMS (px)"],
                            rhe_rows))
    return "".join(out)


def house_section(runs: list, notes: list, csv_rows) -> str:
    """Section 2 of ``normals.md`` (Model House); appends its CSV rows to ``csv_rows``."""
    ds = "model_house"
    out = ["## 2. VGG Model House (Werner & Zisserman, ECCV 2002)\n\n"]
    out += [n + "\n\n" for n in notes]
    if not runs:
        return "".join(out)
    out.append(f"How the planes are named: {runs[0].reference_how}. A plane whose normal "
               f"(normals.json: the pipeline's choice, {runs[0].class_method}) is within "
               f"{CLASS_TOL_DEG:g}° of the vertical is horizontal (the largest: ground), "
               f"within {CLASS_TOL_DEG:g}° of horizontal a wall (front wall: within "
               f"{CLASS_TOL_DEG:g}° of vertical × long edges; side wall: of the long edges), "
               "otherwise slanted (the largest: roof).\n\n")
    out.append("### Planes found\n\n")
    rows = []
    for r in runs:
        for k in sorted(r.classes):
            rows.append([r.name, k, r.sizes.get(k), r.classes[k], fmt(r.to_vertical.get(k), 1),
                         "—" if r.class_normal.get(k) is None else
                         "(" + ", ".join(f"{c:.3f}" for c in r.class_normal[k]) + ")"])
            csv_rows += [(ds, r.name, f"plane {k}", "class", "", r.classes[k]),
                         (ds, r.name, f"plane {k}", "n_points", "", r.sizes.get(k)),
                         (ds, r.name, f"plane {k}", "angle_to_vertical_deg", "normals.json",
                          r.to_vertical.get(k))]
    out.append(markdown_table(["pair", "plane", "points", "class", "normal ∠ vertical (°)",
                         "normal (camera 1)"], rows))

    sources = []
    for r in runs:
        for s in r.normals:
            if s not in sources:
                sources.append(s)
    names = [r.name for r in runs]

    def table(value, deviation):
        """Rows = normal sources, columns = runs (+ mean |deviation| over the runs)."""
        rows = []
        for s in sources:
            vals = [value(r, s) for r in runs]
            dev = [deviation(v) for v in vals if v is not None and np.isfinite(v)]
            rows.append([s] + [fmt(v, 1) for v in vals]
                        + [fmt(np.mean(dev), 1) if dev else "—"])
        return rows

    for a, b in PERPENDICULAR:
        have = [r for r in runs if r.plane_of(a) is not None and r.plane_of(b) is not None]
        if not have:
            continue

        def value(r, s, a=a, b=b):
            if r.plane_of(a) is None or r.plane_of(b) is None:
                return None
            v = angle_deg(r.normals.get(s, {}).get(r.plane_of(a)),
                          r.normals.get(s, {}).get(r.plane_of(b)))
            csv_rows.append((ds, r.name, f"{a} – {b}", "angle_deg", s, v))
            return v

        out.append(f"\n### Angle between the {a} and {b} normals (°), truth 90°\n\n")
        out.append(markdown_table(["normal from"] + names + ["mean abs(angle − 90°)"],
                            table(value, lambda v: abs(v - 90.0))))
    for c in ("ground", "front wall", "side wall"):
        if not any(r.plane_of(c) is not None and c in r.references for r in runs):
            continue

        def value(r, s, c=c):
            if r.plane_of(c) is None or c not in r.references:
                return None
            v = angle_deg(r.normals.get(s, {}).get(r.plane_of(c)), r.references[c])
            csv_rows.append((ds, r.name, c, "angle_to_reference_deg", s, v))
            return v

        ref = {"ground": "the vertical (downwards)",
               "front wall": "vertical × long edges",
               "side wall": "the long edges"}[c]
        out.append(f"\n### {c[0].upper() + c[1:]} normal: angle to the 3D-line reference, "
                   f"{ref} (°)\n\n")
        if c == "ground":
            out.append("The \"ground\" the pipeline finds is mostly the carpet around the "
                       "base plate, which need not be exactly level with the house.\n\n")
        out.append(markdown_table(["normal from"] + names + ["mean"], table(value, lambda v: v)))
    return "".join(out)


def speed_section(speed, where: str, n_edges: int, worst: dict, csv_rows) -> str:
    """Section 3 of ``normals.md`` (RHE timing); appends its CSV rows to ``csv_rows``."""
    paper_ms = PAPER_RHE_SECONDS * 1e3
    out = ["## 3. RHE time per point pair (real image patches)\n\n",
           f"{where}: {speed.n_pairs} of its {n_edges} RHE edges (the estimate stage's "
           "thinned Delaunay edges), the fast batched search and the paper's brute-force "
           "loop (0.25° steps) side by side in one process "
           "(`hafpipe.bench.rhe_speed` harness). Normal errors against the reference "
           "normal of that plane.\n\n", speed.table(), "\n\n",
           f"Against the paper's ~{PAPER_RHE_SECONDS:g} s per RHE estimate: fast "
           f"{speed.fast_ms:.1f} ms ({paper_ms / speed.fast_ms:.0f}× less), brute force "
           f"{speed.brute_ms:.0f} ms ({speed.brute_ms / paper_ms:.2f}× the paper's). "
           "Both CPU and wall-clock figures come from a machine shared with other jobs.\n"]
    if worst:
        out.append(f"\nLargest disagreement of the two searches: {worst['alpha_diff_deg']:.2f}° "
                   f"on a pair whose best NCC is {worst['fast_ncc']:.4f} (fast) vs "
                   f"{worst['brute_ncc']:.4f} (brute force, 0.25° grid).\n")
    for q, v in (("fast_ms", speed.fast_ms), ("fast_cpu_ms", speed.fast_cpu_ms),
                 ("fast_single_ms", speed.fast_single_ms), ("brute_ms", speed.brute_ms),
                 ("brute_cpu_ms", speed.brute_cpu_ms), ("ratio_wall", speed.ratio),
                 ("ratio_cpu", speed.cpu_ratio), ("paper_ms", paper_ms),
                 ("max_alpha_diff_deg", speed.max_alpha_diff_deg),
                 ("fast_normal_error_deg", speed.fast_normal_err_deg),
                 ("brute_normal_error_deg", speed.brute_normal_err_deg)):
        csv_rows.append(("rhe_speed", where, "", q, "", v))
    return "".join(out)


def command_line(params: dict) -> str:
    """The ``hafpipe bench normals`` command line of ``params`` (defaults left out)."""
    parts = ["hafpipe bench normals", f"--out {params['out']}"]
    if params.get("preset"):
        parts.append(f"--config {params['preset']}")
    for o in params.get("overrides", ()):
        parts.append(f"--set '{o}'")
    if params.get("pairs") != MODEL_HOUSE_PAIRS:
        parts.append("--pairs " + ",".join(f"{a}-{b}" for a, b in params["pairs"]))
    if params.get("rhe_pairs") != 10:
        parts.append(f"--rhe-pairs {params['rhe_pairs']}")
    if params.get("work") is not None:
        parts.append(f"--work {params['work']}")
    return " ".join(parts)
