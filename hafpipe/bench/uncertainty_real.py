"""The real-plane part of ``hafpipe bench uncertainty``: Model House.

``eval vgg``'s ground truth (:mod:`hafpipe.datasets.vgg_truth`): per
consecutive pair of views its planes, their ground-truth corner matches and
the *floor* — the ground-truth H's own RMS error on them. The pair is matched
by the pipeline's matcher (ASIFT, cached), the correspondences selected on
each plane as ``eval vgg`` does (:func:`hafpipe.eval.vgg.select_on_planes`),
and a seeded half of them fits H by DLT, 3PT, HA and HAF with the ASIFT ACs
(the registry's RANSAC entries, the pipeline's ``[estimate]`` section).

Per plane and method: the **predicted** RMS transfer σ at the ground-truth
corners (√mean trace Σ_x) against the **actual** error there, taken as the
*excess over the floor* ``√max(rms² − floor², 0)`` (the estimate's share of
its RMS error on the corner matches, the corners' own noise removed), and
the error against the ground-truth H at the corners (``‖H x − H_gt x‖``,
RMS; H_gt from the cameras has errors of its own).
"""
from __future__ import annotations

import logging

import numpy as np

from .. import report
from ..errors import HafpipeError
from ..geometry import apply_homography
from ..metrics import rms_transfer_error
from .common import DATA_ROOT

log = logging.getLogger(__name__)

__all__ = ["run_real", "markdown_real", "REAL_METHODS", "SEQUENCE"]

#: The specs fitted on each real plane.
REAL_METHODS = ("dlt", "3pt", "ha@asift", "haf@asift")
#: The sequence under the data folder.
SEQUENCE = "vgg/model_house"


def run_real(data_root=None, cache_dir=None, methods=REAL_METHODS, pairs=None,
             progress=None) -> list:
    """Predicted against actual transfer error on the Model House planes.

    Parameters
    ----------
    data_root : the shared data folder (default ``../shared/data``).
    cache_dir : the match cache (None: match afresh).
    methods : specs (:data:`REAL_METHODS`).
    pairs : only the first this many pairs (None: all).
    progress : :class:`hafpipe.progress.Progress`, optional.

    Returns
    -------
    list of ``{pair, plane, method, n_fit, n_corners, floor_px, pred_px,
    rms_px, excess_px, vs_gt_px, sigma0}`` (empty, with a warning, when the
    sequence is absent).
    """
    from ..config import load_config
    from ..eval.vgg import VGGConfig, pair_correspondences, select_on_planes
    from ..eval.vgg_methods import affines
    from ..methods import PlaneInput, parse_method
    from ..progress import counted

    root = (DATA_ROOT if data_root is None else data_root) / SEQUENCE
    if not root.is_dir():
        log.warning("bench uncertainty: %s absent, real planes skipped", root)
        return []
    from ..datasets.vgg_truth import read_truth

    cfg = load_config(None)
    section = dict(cfg["estimate"])
    vcfg = VGGConfig(pairs=pairs)
    gt = read_truth(root, vcfg, pairs)
    rows = []
    for ip, truth in enumerate(counted(gt.pairs(), progress, "real pairs", "pair",
                                       total=len(gt.view_pairs))):
        if not truth.planes:
            continue
        corr = pair_correspondences(truth.view1, truth.view2, cfg["match"], cache_dir,
                                    refine=False)
        for plane, idx in zip(truth.planes, select_on_planes(truth, corr.x1, corr.x2, vcfg)):
            if len(idx) < vcfg.min_correspondences:
                continue
            rng = np.random.default_rng((vcfg.seed, ip, plane.index))
            n_fit = max(int(round(vcfg.fit_fraction * len(idx))), 4)
            fit = np.sort(rng.choice(idx, min(n_fit, len(idx)), replace=False))
            for spec in methods:
                ms = parse_method(spec)
                x1, x2, A = corr.x1[fit], corr.x2[fit], None
                if ms.method.needs_acs:
                    x2, A = affines(ms.source, corr, fit, truth.F, cfg["affine"]["max_edge_factor"])
                    ok = np.all(np.isfinite(A), axis=(1, 2))
                    x1, x2, A = x1[ok], x2[ok], A[ok]
                row = {"pair": truth.name, "plane": plane.name, "method": spec,
                       "n_fit": len(x1), "n_corners": len(plane.x1),
                       "floor_px": float(plane.floor_px)}
                try:
                    r = ms.method.run(PlaneInput(x1, x2, A, truth.F), section)
                except HafpipeError as exc:
                    log.warning("pair %s, %s, %s: %s", truth.name, plane.name, spec, exc)
                    continue
                if r.covariance is None:
                    continue
                rms = rms_transfer_error(r.H, plane.x1, plane.x2)
                pred = float(np.sqrt(np.mean(r.covariance.transfer_sigma(plane.x1) ** 2)))
                d = apply_homography(r.H, plane.x1) - apply_homography(plane.H, plane.x1)
                row.update(pred_px=pred, rms_px=float(rms),
                           excess_px=float(np.sqrt(max(rms ** 2 - plane.floor_px ** 2, 0.0))),
                           vs_gt_px=float(np.sqrt(np.mean(np.sum(d ** 2, axis=1)))),
                           sigma0=float(r.covariance.sigma0 * r.covariance.point_sigma))
                rows.append(row)
    return rows


def markdown_real(result) -> list:
    """The real-plane section of ``uncertainty.md`` (lines)."""
    rows = result.real
    lines = ["## Real planes: Model House", "",
             "`eval vgg`'s ground truth: per pair and plane (≥ 20 selected correspondences) a "
             "seeded half of the correspondences fits H (the pipeline's `[estimate]`: RANSAC, "
             "2 px threshold, MAGSAC++; HA/HAF with the ASIFT ACs). Predicted: the RMS transfer "
             "σ at the ground-truth corners; actual: the excess of the RMS error on the corner "
             "matches over the floor (√max(rms² − floor², 0)), and the RMS distance to the "
             "ground-truth H's transfer at the corners (that H has errors of its own). σ̂ "
             "points: the a posteriori point noise of the fit (px, residual of both images).",
             ""]
    lines.append(report.markdown_table(
        ["pair", "plane", "method", "fit", "floor px", "σ̂ points px", "predicted px",
         "excess px", "vs GT H px", "excess / predicted"],
        [[r["pair"], r["plane"], r["method"], r["n_fit"], f"{r['floor_px']:.2f}",
          f"{r['sigma0']:.2f}", f"{r['pred_px']:.3f}", f"{r['excess_px']:.3f}",
          f"{r['vs_gt_px']:.3f}",
          f"{r['excess_px'] / r['pred_px']:.1f}" if r["pred_px"] > 0 else "—"]
         for r in rows]))
    by = {}
    for r in rows:
        by.setdefault(r["method"], []).append(r)
    lines += ["", "Per method (medians over planes; the floor hides the excess on half of "
              "them, so the distance to the ground-truth H is the better yardstick):", ""]
    lines.append(report.markdown_table(
        ["method", "planes", "predicted px", "vs GT H px", "vs GT H / predicted", "excess px",
         "excess ≤ 2 × predicted"],
        [[m, len(v), f"{np.median([r['pred_px'] for r in v]):.3f}",
          f"{np.median([r['vs_gt_px'] for r in v]):.3f}",
          f"{np.median([r['vs_gt_px'] / r['pred_px'] for r in v]):.1f}",
          f"{np.median([r['excess_px'] for r in v]):.3f}",
          f"{np.mean([r['excess_px'] <= 2 * r['pred_px'] for r in v]) * 100:.0f} %"]
         for m, v in by.items()]))
    ratios = [r["vs_gt_px"] / r["pred_px"] for r in rows]
    lines += ["", f"Reading: on real planes the distance to the ground-truth H is "
              f"{np.min(ratios):.1f}–{np.max(ratios):.1f}× (median {np.median(ratios):.1f}×) "
              "the predicted σ. The prediction assumes independent Gaussian errors per "
              "correspondence; neighbouring ASIFT matches share their errors (one detector, "
              "overlapping patches), real planes are not exactly planar, and the ground-truth "
              "H from the cameras has errors of its own — so read `transfer_sigma_px` on real "
              "images as a lower bound, a few times too small, that ranks planes and methods "
              "(fewer points, an oblique plane, point-only methods: larger)."]
    lines.append("")
    return lines
