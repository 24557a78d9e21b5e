"""``hafpipe eval wadham`` — a sanity check of the fundamental and segment
stages against matches made by hand (:mod:`hafpipe.datasets.wadham`).

Every pair 1 → k with a ``corrPnts<k>.mat`` is run by
:func:`hafpipe.pipeline.run_pipeline` (the code of ``hafpipe run``,
uncalibrated, through the ``segment`` stage) into ``<runs>/<pair>/``; a
rerun skips what is up to date. The hand-made matches are never shown to
the pipeline. Then, in full-resolution pixels:

* **F**: the Sampson distance of every hand-made match under the run's F
  (``fundamental.npz``): median, mean and the share within
  ``close_px``; beside it the *floor*: the same for an F fitted to the
  hand-made matches themselves (OpenCV USAC_MAGSAC at ``close_px``, the
  best any F does on them — clicked points are off by a pixel or more);
* **planes**: the number of planes the run found and the share of the
  hand-made matches that one of them explains (forward transfer error of
  its segmentation H within ``segment.threshold`` × the run's pixel
  scale), beside the share the run's own matches have on planes.

A sanity check, not an accuracy figure: a run whose F explains the hand
matches at about the floor and whose planes take in most of them has its
geometry right; a large gap names the stage to look at.
"""
from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DegenerateConfigurationError, EstimationError, InputError, NoPlaneError
from ..progress import counted, steps_only
from .. import report

log = logging.getLogger(__name__)

__all__ = ["WadhamResult", "evaluate", "command_line", "run"]


@dataclass
class WadhamResult:
    """Everything measured: one dict per pair (see :func:`evaluate`)."""

    command: str
    close_px: float
    pairs: list = field(default_factory=list)
    seconds: float = 0.0


def _floor_F(x1, x2, close_px: float):
    import cv2

    F, _ = cv2.findFundamentalMat(x1.astype(np.float64), x2.astype(np.float64),
                                  cv2.USAC_MAGSAC, close_px, 0.999, 10000)
    return None if F is None or F.shape != (3, 3) else F


def evaluate(data, config=None, *, runs_dir, close_px: float = 2.0, force: bool = False,
             command: str = "", progress=None) -> WadhamResult:
    """Run the pipeline on every pair and score its F and planes on the hand-made matches.

    Parameters
    ----------
    data : a folder (:func:`hafpipe.datasets.wadham.find_pairs`) or a list of
        :class:`~hafpipe.datasets.wadham.HandPair`.
    config : the resolved pipeline configuration (default: the defaults).
    runs_dir : folder of the run folders ``<runs_dir>/<pair>/``.
    close_px : the Sampson distance (px) counted as explained, and the
        floor fit's threshold.
    force : redo every stage (after editing hafpipe's code).
    command : the command line for the report.
    progress : optional ``progress(message)``.

    Returns
    -------
    WadhamResult
        ``pairs``: per pair ``pair``, ``n_hand``, ``n_matches``, ``ok``,
        ``error``, ``F`` {median_px, mean_px, close_share}, ``floor``
        {median_px, mean_px, close_share}, ``n_planes``, ``hand_on_planes``,
        ``matches_on_planes``, ``seconds``.
    """
    from ..config import load_config
    from ..datasets.wadham import find_pairs
    from ..geometry import transfer_error
    from ..pipeline import Workspace, run_pipeline
    from ..stages import fundamental as fundamental_stage
    from ..stages import match as match_stage
    from ..stages import segment as segment_stage

    if not (math.isfinite(close_px) and close_px > 0):
        raise InputError(f"close_px must be a positive number, got {close_px}")
    cfg = load_config() if config is None else config
    pairs = find_pairs(data) if isinstance(data, (str, Path)) else list(data)
    result = WadhamResult(command=command, close_px=float(close_px))
    t_all = time.perf_counter()
    for hp in counted(pairs, progress, "pairs", "pair"):
        run_dir = Path(runs_dir) / hp.name
        row = {"pair": hp.name, "n_hand": len(hp.x1), "ok": False, "error": None}
        t0 = time.perf_counter()
        try:
            run_pipeline(hp.image1, hp.image2, run_dir, cfg, overwrite=force, until="segment",
                         progress=steps_only(progress))
            row["ok"] = True
        except (NoPlaneError, EstimationError, DegenerateConfigurationError) as exc:
            row["error"] = str(exc)
            log.warning("%s: the run failed: %s", hp.name, exc)
        row["seconds"] = time.perf_counter() - t0
        ws = Workspace(run_dir)
        floor = _floor_F(hp.x1, hp.x2, close_px)
        sampson = fundamental_stage.sampson_distance
        row["floor"] = None if floor is None else _stats(sampson(floor, hp.x1, hp.x2), close_px)
        row["F"] = row["n_planes"] = row["hand_on_planes"] = row["matches_on_planes"] = None
        m = match_stage.load(ws) if ws.exists("match") else None
        row["n_matches"] = None if m is None else len(m.x1)
        if ws.exists("fundamental"):
            f = fundamental_stage.load(ws)
            row["F"] = _stats(sampson(f.F, hp.x1, hp.x2), close_px)
        if row["ok"] and ws.exists("segment"):
            planes = segment_stage.load(ws)
            thr = m.threshold(cfg["segment"]["threshold"])
            row["n_planes"] = int(len(planes.H))
            if len(planes.H):
                err = np.min([transfer_error(H, hp.x1, hp.x2) for H in planes.H], axis=0)
                row["hand_on_planes"] = float(np.mean(err < thr))
            else:
                row["hand_on_planes"] = 0.0
            row["matches_on_planes"] = float(np.mean(planes.labels >= 0))
        result.pairs.append(row)
        if progress is not None:
            progress(f"{hp.name}: F median {report.fmt((row['F'] or {}).get('median_px'), 2)} px "
                     f"(floor {report.fmt((row['floor'] or {}).get('median_px'), 2)}), "
                     f"{row['n_planes']} planes, hand matches on planes "
                     f"{report.fmt(row['hand_on_planes'], 2)}")
    result.seconds = time.perf_counter() - t_all
    return result


def _stats(d: np.ndarray, close_px: float) -> dict:
    return {"median_px": float(np.median(d)), "mean_px": float(np.mean(d)),
            "close_share": float(np.mean(d < close_px))}


def json_summary(result: WadhamResult) -> dict:
    """The JSON document: ``pairs`` (as :func:`evaluate`), ``close_px``, ``command``,
    ``seconds``, and ``median_F_over_floor`` (median over pairs of the run's
    median Sampson distance ÷ the floor's)."""
    ratios = [p["F"]["median_px"] / p["floor"]["median_px"] for p in result.pairs
              if p["F"] and p["floor"] and p["floor"]["median_px"] > 0]
    return {"dataset": "Wadham College hand-made matches (Werner & Zisserman, ECCV 2002)",
            "command": result.command, "close_px": result.close_px, "pairs": result.pairs,
            "median_F_over_floor": float(np.median(ratios)) if ratios else None,
            "seconds": result.seconds}


def markdown(result: WadhamResult) -> str:
    """The report: one row per pair."""
    f = report.fmt
    doc = json_summary(result)
    lines = ["# Wadham College: F and planes against hand-made matches\n",
             report.run_header(result.command),
             "Data: Wadham College (Werner & Zisserman, ECCV 2002), views 1 → k with the "
             "matches made by hand at half resolution (`corrPnts<k>.mat`), here in full-"
             "resolution pixels. The pipeline never sees them. F: Sampson distance (px) of "
             "the hand-made matches under the run's F, beside the floor (an F fitted to the "
             f"hand-made matches themselves, USAC_MAGSAC at {result.close_px:g} px). Planes: "
             "the share of hand-made matches that one of the run's segmentation H explains "
             "within the segment threshold. A sanity check of the two stages, not an "
             "accuracy figure (clicked points are off by a pixel or more). Protocol: the "
             "docstring of `hafpipe/eval/wadham.py`.\n"]

    def stat(s, key, pct=False):
        if not s:
            return "—"
        return f"{100 * s[key]:.0f} %" if pct else f(s[key], 2)

    lines.append(report.markdown_table(
        ["pair", "hand matches", "matches", "F median (px)", "floor median (px)",
         f"F < {result.close_px:g} px", f"floor < {result.close_px:g} px", "planes",
         "hand matches on planes", "matches on planes", "run"],
        [[p["pair"], p["n_hand"], "—" if p["n_matches"] is None else p["n_matches"],
          stat(p["F"], "median_px"), stat(p["floor"], "median_px"),
          stat(p["F"], "close_share", True), stat(p["floor"], "close_share", True),
          "—" if p["n_planes"] is None else p["n_planes"],
          "—" if p["hand_on_planes"] is None else f"{100 * p['hand_on_planes']:.0f} %",
          "—" if p["matches_on_planes"] is None else f"{100 * p['matches_on_planes']:.0f} %",
          "ok" if p["ok"] else f"failed: {p['error']}"] for p in result.pairs]))
    if doc["median_F_over_floor"] is not None:
        lines.append(f"\nMedian over pairs of the run's median Sampson distance ÷ the floor's: "
                     f"**{f(doc['median_F_over_floor'], 2)}**.\n")
    return "\n".join(lines) + "\n"


def command_line(directory, out_dir, preset, close_px, json_path) -> str:
    """The ``hafpipe eval wadham`` command equivalent to the parameters."""
    parts = ["hafpipe eval wadham", str(directory), "--out", str(out_dir)]
    if preset:
        parts += ["--config", str(preset)]
    if close_px != 2.0:
        parts += ["--close", f"{close_px:g}"]
    if json_path:
        parts += ["--json", str(json_path)]
    return " ".join(parts)


def run(directory, out_dir="docs/results", preset=None, overrides=(), close_px: float = 2.0,
        json_path=None, runs_dir=None, force: bool = False, progress=None) -> dict:
    """Evaluate and write ``wadham.md``, ``wadham.csv`` and the JSON.

    Parameters
    ----------
    directory : the sequence folder with ``corrPnts<k>.mat``.
    out_dir : output folder; the run folders go to
        ``<out_dir>/cache/wadham-<folder name>/`` unless ``runs_dir`` is given.
    preset, overrides : the pipeline's config preset and ``section.key=value`` overrides.
    close_px, force, progress : see :func:`evaluate`.
    json_path : where the JSON goes (default ``<out_dir>/wadham.json``).

    Returns
    -------
    dict of the paths written (``md``, ``csv``, ``json``).
    """
    from ..config import load_config

    cfg = load_config(preset, list(overrides))
    out = Path(out_dir)
    runs = Path(runs_dir) if runs_dir is not None else (
        out / "cache" / f"wadham-{Path(directory).resolve().name}")
    cmd = command_line(directory, out_dir, preset, close_px, json_path)
    result = evaluate(directory, cfg, runs_dir=runs, close_px=close_px, force=force,
                      command=cmd, progress=progress)
    rows = [{k: (json.dumps(v) if isinstance(v, dict) else v) for k, v in p.items()}
            for p in result.pairs]
    return report.write_report(out, "wadham", markdown(result), rows, json_summary(result),
                               json_path)
