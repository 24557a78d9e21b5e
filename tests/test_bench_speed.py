"""The speed benchmarks' pieces (no timing asserted): the synthetic match sets of
``bench stage-scaling`` lie on the sample's true planes; ``bench speed``'s report."""
from __future__ import annotations

import numpy as np

from hafpipe.bench import speed_pipeline, stage_scaling
from hafpipe.datasets.sample import read_sample
from hafpipe.geometry import affine_from_homography, apply_homography


def test_synthetic_matches_follow_the_true_planes():
    sample = read_sample()
    ms = stage_scaling.synthetic_matches(2000, seed=1, outliers=0.25, noise_px=0.0,
                                         affine_rel=0.0, sample=sample)
    assert len(ms.x1) == 2000 and ms.A.shape == (2000, 2, 2)
    h, w = sample.labels(1).shape
    on = 0
    for p in sample.truth.planes:
        err = np.linalg.norm(apply_homography(p.H, ms.x1) - ms.x2, axis=1)
        hit = err < 1e-9
        on += hit.sum()
        J = affine_from_homography(p.H, ms.x1[hit])
        assert np.allclose(ms.A[hit], J, atol=1e-12)
    assert on == 1500  # (1 − outliers)·N exactly on a plane, seen in both images
    for x in (ms.x1, ms.x2):
        assert np.all((x >= -0.5) & (x <= [w - 0.5, h - 0.5]))
    again = stage_scaling.synthetic_matches(2000, seed=1, outliers=0.25, sample=sample)
    assert np.array_equal(again.x1, stage_scaling.synthetic_matches(
        2000, seed=1, outliers=0.25, sample=sample).x1)


def test_slopes_of_a_linear_and_a_quadratic_stage():
    rows = [stage_scaling.ScalingRow(n, seconds={s: 1e-3 * n for s in stage_scaling.STAGES})
            for n in (1000, 10000, 100000)]
    for r in rows:
        r.seconds["segment"] = 1e-6 * r.n_matches ** 2
    sl = stage_scaling.slopes(rows)
    assert abs(sl["affine"] - 1.0) < 1e-9 and abs(sl["segment"] - 2.0) < 1e-9


def test_speed_report_gives_min_median_and_ratios():
    res = speed_pipeline.SpeedResult(old_ref="abc")
    res.runs = {"old": [dict(wall=10.0, stages={"match": 8.0}), dict(wall=12.0, stages={"match": 9.0}),
                        dict(wall=11.0, stages={"match": 7.0})],
                "new": [dict(wall=5.0, stages={"match": 4.0}), dict(wall=7.0, stages={"match": 3.0}),
                        dict(wall=6.0, stages={"match": 5.0})]}
    md, rows, js = speed_pipeline.report(res, "hafpipe bench speed --old abc")
    line = next(l for l in md.splitlines() if l.startswith("| wall (process)"))
    assert [float(c) for c in line.split("|")[2:8]] == [10, 11, 5, 6, 0.5, 0.55]
    assert len([r for r in rows if r["quantity"] == "match"]) == 6
