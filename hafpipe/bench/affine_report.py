"""The report of ``hafpipe bench affine``: ``affine.md`` and ``affine.csv``."""
from __future__ import annotations

import math

import numpy as np

from ..report import csv_text, fmt, markdown_table
from .affine_measure import (ACCURACY_SOURCES, CORRECT_PX, DELAUNAY_GRID_PX, ECC_TIMING_ACS,
                             METHODS, SOURCES, SPARSE_POINTS, PairResult, plane_methods)
from .affine_pairs import DATASETS

__all__ = ["CSV_FIELDS", "summary_accuracy", "render_markdown", "render_csv"]


def _pct(v) -> str:
    return "—" if v is None or not np.isfinite(v) else f"{100 * v:.1f} %"


def _cell(row: dict) -> str:
    """A homography error cell: the median, and how many draws failed."""
    v = row["error_px"]
    text = "∞" if v == math.inf else fmt(v, inf="—")
    return text + (f" ({row['n_failed']} failed)" if row["n_failed"] else "")


def _source_key(name: str) -> str:
    if name.startswith("delaunay"):
        return "delaunay-grid" if name.endswith("grid") else "delaunay"
    return name


def summary_accuracy(accuracy: list[dict]) -> list[dict]:
    """Per data set and source: the medians over its pairs are not pooled —
    the median over pairs of the per-pair medians (one pair, one vote)."""
    out = []
    for ds in DATASETS:
        rows = [r for r in accuracy if r["dataset"] == ds]
        if not rows:
            continue
        entry = {"dataset": ds, "pairs": len({r["pair"] for r in rows})}
        for s in ACCURACY_SOURCES:
            v = [r["err_median"] for r in rows if _source_key(r["source"]) == s
                 and np.isfinite(r["err_median"])]
            entry[s] = float(np.median(v)) if v else math.nan
        out.append(entry)
    return out


#: How the prose names a registered method (others: the name in capitals).
_DISPLAY = {"opencv": "OpenCV", "magsac": "MAGSAC"}


def _method_prose(methods) -> tuple[str, str]:
    """("HA/HAF", "OpenCV, MAGSAC, 3PT"): the run's AC methods and point
    methods as the prose of part 2 names them (RHE-like methods, never run, left out)."""
    from ..methods import get_method

    ms = [get_method(n) for n in dict.fromkeys(methods)]
    ms = [m for m in ms if not (m.needs_calibration or m.needs_images)]
    name = lambda m: _DISPLAY.get(m.name, m.name.upper())  # noqa: E731
    return ("/".join(name(m) for m in ms if m.needs_acs) or "AC methods",
            ", ".join(name(m) for m in ms if not m.needs_acs) or "point methods")


def render_markdown(results: list[PairResult], command: str, notes: list[str],
                    started: str, seconds: float, machine: str,
                    sparse_points: int = SPARSE_POINTS, methods=METHODS) -> str:
    """``affine.md``: the three parts (AC accuracy, homographies, refinement speed).

    ``methods``: the run's registry methods (``--methods``), which give the
    order of the homography columns and the methods the prose names.
    """
    acc = [r for res in results for r in res.accuracy]
    hom = [r for res in results for r in res.homography]
    spd = [res.speed for res in results]
    lines = ["# AC accuracy and its effect on homographies (`hafpipe bench affine`)", "",
             f"Command: `{command}`  ", f"Date: {started}, {seconds:.0f} s in total  ",
             f"Machine: {machine}", ""]
    lines += [
        "Data: the rendered `data_samples/` corner; Oxford graf (Mikolajczyk et al., IJCV 2005); "
        "the Lebeda–Matas homogr pairs (Lebeda, Matas & Chum, BMVC 2012); Oxford VGG Model House "
        "(Werner & Zisserman, ECCV 2002). Protocol: see the docstring of "
        "`hafpipe/bench/affine.py`. In short: a match is *correct* when its transfer error under "
        f"its true plane's H is < {CORRECT_PX:g} px; AC error = ‖A − J‖_F/‖J‖_F against the "
        "true Jacobian J of that H, over the correct matches that have an AC of the source. "
        "`delaunay/3pt` = the paper's Delaunay/3PT affines with the true F, on the true plane's "
        "correct matches (an ideal segmentation), averaged per point; on single-plane pairs "
        "(graf, homogr) F is not defined, so `delaunay/affine` — each triangle's exact affine map "
        "of its 3 vertices, averaged per point — takes its place. `delaunay-grid` = the same on "
        "the correct matches thinned to the best-ratio match per "
        f"{DELAUNAY_GRID_PX:g} px cell of image 1 (larger triangles; accuracy only). "
        "`refined` = photometric LK "
        "refinement of the ASIFT AC (accepted ACs only); `refined+epi` = then made consistent "
        "with the true F (data_samples, Model House).", ""]
    if notes:
        lines += ["Notes:", ""] + [f"- {s}" for s in notes] + [""]

    lines += ["## 1. AC accuracy", "",
              "Median relative error per data set and source (median over the pairs' medians):", ""]
    summ = summary_accuracy(acc)
    header = ["data set", "pairs"] + list(ACCURACY_SOURCES)
    lines.append(markdown_table(header,
                                [[e["dataset"], str(e["pairs"])]
                                 + [_pct(e[s]) for s in ACCURACY_SOURCES] for e in summ],
                                align="ll".ljust(len(header), "r")))
    target = [r for r in acc if r["source"] == "refined"
              and (r["dataset"], r["pair"]) in (("graf", "1-2"), ("data_samples", "corner"))]
    if target:
        lines += ["Target (refined ≤ 3 % median on graf 1→2 and on the rendered scene): "
                  + "; ".join(f"{r['dataset']} {r['pair']}: {_pct(r['err_median'])} "
                              f"({'met' if r['err_median'] <= 0.03 else 'missed'})"
                              for r in target), ""]
    lines += ["Per pair (correct = matches within 3 px of the true H; ACs = correct matches with "
              "an AC of the source; accepted = share of the correct matches whose refinement "
              "was accepted):", ""]
    lines.append(markdown_table(
        ["data set", "pair", "source", "matches", "correct", "ACs", "accepted", "median", "p90"],
        [[r["dataset"], r["pair"], r["source"], str(r["n_matches"]), str(r["n_correct"]),
          str(r["n_acs"]), _pct(r["accepted_share"]), _pct(r["err_median"]), _pct(r["err_p90"])]
         for r in acc], align="lllrrrrrr"))

    ac_names, point_names = _method_prose(methods)
    lines += ["## 2. Effect on the homographies", "",
              "Each plane's methods run on the same points: its correct matches that have an AC "
              f"from every source ({ac_names} with refined ACs use the refined x2, with "
              f"`refined+epi` the corrected x1, x2; {point_names} the matches as detected). "
              "Error in px: "
              "homogr — mean transfer error on the annotated validation points (A → B); "
              "data_samples, graf — mean ‖H(x1) − H_true(x1)‖ over the plane's points used; "
              "Model House — RMS on the plane's ground-truth corner matches (`true H` = the "
              "floor set by the corners' own noise). RANSAC threshold "
              "and iterations from the `estimate` section. — = not applicable (no F); "
              "\"(k failed)\" = draws where the method returned no H, counted as an infinite "
              "error in the median. Data-set rows: median over its planes.", ""]
    labels = []
    for r in hom:
        if r["method"] not in labels:
            labels.append(r["method"])
    # Columns: the floor, then the methods in the order of a pair with F.
    order = ["true H"] + [str(spec) for spec in plane_methods(True, SOURCES, methods)]
    labels = [lb for lb in order if lb in labels] + [lb for lb in labels if lb not in order]
    for setting, title in (("all", "all common points"),
                           ("sparse", f"{sparse_points} random common points, median over draws")):
        rows = [r for r in hom if r["setting"] == setting]
        if not rows:
            continue
        planes = []
        for r in rows:
            key = (r["dataset"], r["pair"], r["plane"])
            if key not in planes:
                planes.append(key)
        table = []
        for key in planes:
            got = {r["method"]: r for r in rows if (r["dataset"], r["pair"], r["plane"]) == key}
            npts = next(iter(got.values()))["n_points"]
            table.append([key[0], key[1], key[2], str(npts)]
                         + [_cell(got[lb]) if lb in got else "—" for lb in labels])
        for ds in DATASETS:
            drows = [r for r in rows if r["dataset"] == ds]
            if not drows:
                continue
            cells = []
            for lb in labels:
                v = [r["error_px"] for r in drows if r["method"] == lb]
                cells.append(fmt(float(np.median(v)), inf="—") if v else "—")
            table.append([f"**{ds} median**", "", "", ""] + cells)
        lines += [f"### Setting `{setting}`: {title}", ""]
        header = ["data set", "pair", "plane", "points"] + labels
        lines.append(markdown_table(header, table, align="lll".ljust(len(header), "r")))

    lines += ["## 3. Refinement speed", "",
              "Batched LK refinement of each pair's correct matches (one timed call; wall and "
              "CPU ms per AC on a shared machine), per-patch ECC on "
              f"≤ {ECC_TIMING_ACS} of them; ASIFT matching time of the pair for scale "
              "(from the cache's first run).", ""]
    lines.append(markdown_table(
        ["data set", "pair", "ACs", "accepted", "LK ms/AC wall", "LK ms/AC CPU",
         "ECC ms/AC wall", "ECC ms/AC CPU", "ASIFT s"],
        [[r["dataset"], r["pair"], str(r["n_acs"]), _pct(r["accepted_share"]),
          fmt(r["lk_ms_per_ac_wall"], inf="—"), fmt(r["lk_ms_per_ac_cpu"], inf="—"),
          fmt(r["ecc_ms_per_ac_wall"], inf="—"), fmt(r["ecc_ms_per_ac_cpu"], inf="—"),
          fmt(r["match_seconds"], 1, inf="—")] for r in spd], align="llrrrrrrr"))
    return "\n".join(lines)


CSV_FIELDS = ("section", "dataset", "pair", "plane", "source", "setting", "method",
              "n_matches", "n_correct", "n_acs", "accepted_share", "err_median", "err_p90",
              "n_points", "n_draws", "n_failed", "error_px", "error_mean_px", "error_kind",
              "lk_ms_per_ac_wall", "lk_ms_per_ac_cpu", "ecc_ms_per_ac_wall", "ecc_ms_per_ac_cpu",
              "match_seconds")


def render_csv(results: list[PairResult]) -> str:
    """One CSV for all three parts (``section`` column), blank where not applicable."""
    rows = [row for res in results for row in res.accuracy + res.homography + [res.speed]]
    return csv_text(rows, CSV_FIELDS, float_format="{:.6g}", nan="", inf="")
