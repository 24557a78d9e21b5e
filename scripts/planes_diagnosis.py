"""Why a found plane's normal misses the truth: segmentation or estimation?

    python scripts/planes_diagnosis.py SEQUENCE RUNS [--plane P2]

SEQUENCE is a calibrated VGG sequence (e.g. ../shared/data/vgg/model_house),
RUNS the run folders of ``hafpipe eval planes SEQUENCE --out DIR``
(``DIR/cache/planes-<name>``). For each pair and each scored ground-truth
plane (or only ``--plane``), the found plane on it (the one whose inliers
support it most, :func:`hafpipe.eval.planes_match.support_labels`) and the
normal error (degrees, camera-1 frame) of homographies fitted to several
point sets, by the points alone (DLT + LM) and by HAF on the ASIFT ACs:

* ``found``: the found plane's inliers (what the estimate stage is given);
  ``est``: the run's own estimates (estimates.json) on them;
* ``pure``: the found inliers that support the plane (the mixed-in points
  of other planes and of no plane left out);
* ``oracle-excl``: every F-consistent match that supports the plane and no
  other ground-truth plane maps within 3 px (the best an exclusive
  one-label-per-match segmentation can give);
* ``oracle``: every F-consistent match that supports the plane, the points
  shared with another plane along their intersection included.

Also the truncated-quadratic (MSAC) cost at 3 px and the inliers at 1 px of
the ground-truth H and of the found H over the found plane's inliers and
the outliers (the points its search could choose from at the end): whether
the search's objective can tell the right H from the found one.
A diagnosis tool, not part of the package; its figures are in
docs/results/planes-diagnosis.md.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from hafpipe.datasets.vgg_truth import read_truth
from hafpipe.errors import HafpipeError
from hafpipe.eval.planes import PlanesConfig, pair_ground_truth
from hafpipe.eval.planes_match import support_labels
from hafpipe.geometry import transfer_error
from hafpipe.geometry.normals import angle_between, normal_from_homography
from hafpipe.pipeline import Workspace
from hafpipe.solvers.problem import estimate_homography
from hafpipe.stages import affine as affine_stage
from hafpipe.stages import estimate as estimate_stage
from hafpipe.stages import fundamental as fundamental_stage
from hafpipe.stages import match as match_stage
from hafpipe.stages import segment as segment_stage


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sequence")
    ap.add_argument("runs")
    ap.add_argument("--plane", default=None, help="only this ground-truth plane (e.g. P2)")
    args = ap.parse_args(argv)
    cfg = PlanesConfig()
    gt = read_truth(args.sequence, cfg)
    print("| pair | GT | found (inl, purity) | est: haf / 3pt / ha / dlt | found dlt / haf | "
          "pure | oracle-excl | oracle | MSAC 3 px GT / found | inl 1 px GT / found |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for v1, v2 in gt.view_pairs:
        name = f"{v1.id}-{v2.id}"
        ws = Workspace(Path(args.runs) / name)
        m, f = match_stage.load(ws), fundamental_stage.load(ws)
        planes_npz, est = segment_stage.load(ws), estimate_stage.load(ws)
        K1, K2, R, t = f.calibration
        A = affine_stage.select(affine_stage.load(ws), "asift", len(m.x1))[0]
        has_ac = np.all(np.isfinite(A), axis=(1, 2))
        truth = pair_ground_truth(gt, v1, v2, cfg.min_points)
        sl = support_labels(m.x1, m.x2, truth)
        E = np.array([transfer_error(p.H, m.x1, m.x2) for p in truth])
        lab = planes_npz.labels
        for k, gp in enumerate(truth):
            if not gp.scored or (args.plane and gp.name != args.plane):
                continue

            def err(H):
                return float(np.degrees(angle_between(
                    normal_from_homography(H, K1, K2, R, t)[0], gp.normal)))

            def fits(sel):
                out = []
                for meth in ("dlt", "haf"):
                    s = sel & has_ac if meth == "haf" else sel
                    try:
                        H = estimate_homography(m.x1[s], m.x2[s], A[s] if meth == "haf" else None,
                                                f.F if meth == "haf" else None, method=meth)
                        out.append(f"{err(H):.2f}")
                    except HafpipeError:
                        out.append("–")
                return " / ".join(out) + f" ({int(sel.sum())})"

            j = int(np.argmax([np.sum((lab == i) & (sl == k)) for i in range(len(planes_npz.H))]))
            inl = lab == j
            rec = est.planes[j]["methods"]
            ests = " / ".join(f"{err(np.array(rec[mm]['H'])):.2f}" if rec.get(mm, {}).get("H")
                              else "–" for mm in ("haf", "3pt", "ha", "dlt"))
            others = np.delete(E, k, axis=0)
            oracle = f.inliers & (sl == k)
            excl = oracle & np.all(others >= cfg.support_px, axis=0)
            avail = f.inliers & ((lab == j) | (lab < 0))
            Hf = planes_npz.H[j]
            cost = [float(np.minimum(transfer_error(H, m.x1[avail], m.x2[avail]) ** 2, 9).sum())
                    for H in (gp.H, Hf)]
            one = [int(np.sum(transfer_error(H, m.x1[avail], m.x2[avail]) < 1)) for H in (gp.H, Hf)]
            print(f"| {name} | {gp.name} | {j} ({int(inl.sum())}, {np.mean(sl[inl] == k):.2f}) | "
                  f"{ests} | {fits(inl)} | {fits(inl & (sl == k))} | {fits(excl)} | "
                  f"{fits(oracle)} | {cost[0]:.0f} / {cost[1]:.0f} | {one[0]} / {one[1]} |")


if __name__ == "__main__":
    main()
