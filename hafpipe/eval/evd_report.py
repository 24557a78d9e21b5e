"""The outputs of ``hafpipe eval evd``: the summary of an
:class:`~hafpipe.eval.evd.EVDResult`, its markdown report, CSV rows and JSON
document (docs/formats.md, "Evaluation outputs")."""
from __future__ import annotations

import dataclasses
import math

from .. import report
from .evd_baseline import BASELINE_NAME

__all__ = ["verdict", "summary", "markdown", "csv_rows", "json_summary"]


def _px(v) -> str:
    return "—" if v is None or not math.isfinite(v) else f"{v:.1f} px"


def verdict(ps, limit: float) -> str:
    """hafpipe's outcome on a pair in words: ``solved, 0.9 px``, ``not
    solved, 494.0 px``, ``no plane (exit 3)`` (the message is in the JSON),
    ``failed: <message>``."""
    if ps.status != "done":
        return "no plane (exit 3)" if ps.status == "no_plane" else f"failed: {ps.error}"
    if ps.solved(limit):
        return f"solved, {_px(ps.error_px)}"
    return f"not solved, {_px(ps.error_px)}"


def _baseline_verdict(ps, limit: float) -> str:
    ok = ps.baseline_solved(limit)
    if ok is None:
        return "not run"
    if ps.baseline_error_px is None or not math.isfinite(ps.baseline_error_px):
        return "no H"
    return f"{'solved' if ok else 'not solved'}, {_px(ps.baseline_error_px)}"


def summary(result) -> dict:
    """The headline figures.

    Returns
    -------
    dict with ``n_pairs``, ``solved`` / ``baseline_solved`` (counts; the
    latter None without a baseline), ``no_plane``, ``failed``,
    ``seconds_total`` / ``baseline_seconds_total``, ``solved_px``.
    """
    limit = result.config.solved_px
    ps = result.pairs
    base = [p for p in ps if p.baseline_error_px is not None]
    return {
        "n_pairs": len(ps),
        "solved": sum(p.solved(limit) for p in ps),
        "baseline_solved": sum(bool(p.baseline_solved(limit)) for p in base) if base else None,
        "no_plane": sum(p.status == "no_plane" for p in ps),
        "failed": sum(p.status == "failed" for p in ps),
        "seconds_total": float(sum(p.seconds for p in ps)),
        "baseline_seconds_total": (float(sum(p.baseline_seconds for p in base))
                                   if base else None),
        "solved_px": limit,
    }


def markdown(result) -> str:
    """The report: the per-pair table (hafpipe beside the baseline), the
    totals, and how the H is chosen and scored."""
    limit = result.config.solved_px
    s = summary(result)
    lines = ["# EVD: extreme-view planar pairs", "",
             report.run_header(result.command), "",
             "Data: EVD, the extreme-view pairs published with MODS (D. Mishkin, J. Matas, "
             "M. Perdoch, \"MODS: Fast and robust method for two-view matching\", CVIU 141, "
             "2015). Ground truth: each pair's verified (label 1) correspondences; a pair is "
             f"**solved** when the H maps them A → B with a mean error ≤ {limit:g} px.", "",
             "hafpipe: `hafpipe run A B` (config "
             f"{result.config.preset or 'default'}"
             + (", " + ", ".join(f"`--set {o}`" for o in result.config.overrides)
                if result.config.overrides else "")
             + "). **The H scored is that of the run's largest plane (plane 0), from the "
             "method the normals stage uses** (the first of haf, ha, 3pt, magsac, opencv "
             "with an H); the ground truth never chooses. `oracle` is the smallest error over "
             "every plane and method of the run (diagnosis only, not the score). "
             f"Peer, in the same run: {BASELINE_NAME} (3 px).", ""]
    header = ["pair", "verified", "hafpipe", "plane (support)", "method", "oracle",
              "F model", "time", "baseline", "baseline inliers", "baseline time"]
    rows = []
    for p in result.pairs:
        rows.append([p.pair, str(p.n_verified), verdict(p, limit),
                     "—" if p.plane is None else f"{p.plane} ({p.plane_support})",
                     p.method or "—", _px(p.oracle_px), p.fundamental_model or "—",
                     f"{p.seconds:.1f} s", _baseline_verdict(p, limit),
                     "—" if p.baseline_inliers is None
                     else f"{p.baseline_inliers}/{p.baseline_matches}",
                     "—" if p.baseline_seconds is None else f"{p.baseline_seconds:.1f} s"])
    lines += [report.markdown_table(header, rows), ""]
    base = ("" if s["baseline_solved"] is None else
            f"; baseline {s['baseline_solved']}/{s['n_pairs']} in "
            f"{s['baseline_seconds_total']:.1f} s")
    lines += [f"**Solved: hafpipe {s['solved']}/{s['n_pairs']}** in {s['seconds_total']:.1f} s"
              f"{base}. No plane found: {s['no_plane']}; failed: {s['failed']}.", "",
              "Times are wall times of each call on this machine (hafpipe: the pipeline "
              "through `estimate`; a reused run folder skips its up-to-date stages).", ""]
    return "\n".join(lines)


def _row(p, limit: float) -> list[dict]:
    rows = [{"pair": p.pair, "system": "hafpipe", "status": p.status, "solved": p.solved(limit),
             "error_px": p.error_px, "oracle_px": p.oracle_px, "plane": p.plane,
             "plane_support": p.plane_support, "method": p.method, "n_matches": p.n_matches,
             "n_planes": p.n_planes, "fundamental_model": p.fundamental_model,
             "seconds": p.seconds, "n_verified": p.n_verified}]
    if p.baseline_error_px is not None:
        rows.append({"pair": p.pair, "system": "opencv-asift-magsac", "status": "done",
                     "solved": p.baseline_solved(limit), "error_px": p.baseline_error_px,
                     "oracle_px": None, "plane": None, "plane_support": p.baseline_inliers,
                     "method": "USAC_MAGSAC", "n_matches": p.baseline_matches, "n_planes": None,
                     "fundamental_model": None, "seconds": p.baseline_seconds,
                     "n_verified": p.n_verified})
    return rows


def csv_rows(result) -> list[dict]:
    """One row per pair and system (``hafpipe``, ``opencv-asift-magsac``)."""
    return [r for p in result.pairs for r in _row(p, result.config.solved_px)]


def json_summary(result) -> dict:
    """``evd.json``: ``kind``, ``command``, ``summary``, ``pairs`` (one dict per
    pair, :class:`~hafpipe.eval.evd.PairScore` fields plus ``solved`` and
    ``baseline_solved``), ``config`` (the evaluation's settings),
    ``pipeline_config``, ``seconds``."""
    limit = result.config.solved_px
    pairs = [{**dataclasses.asdict(p), "solved": p.solved(limit),
              "baseline_solved": p.baseline_solved(limit)} for p in result.pairs]
    return {"kind": "hafpipe-eval-evd", "command": result.command, "dataset": result.dataset,
            "summary": summary(result), "pairs": pairs, "config": result.config.settings(),
            "pipeline_config": result.pipeline_config, "seconds": result.seconds}
