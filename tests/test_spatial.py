"""Spatial coherence of multi-plane labellings (hafpipe.robust.spatial)."""
import itertools

import numpy as np
import pytest

from hafpipe.geometry import apply_homography
from hafpipe.robust import spatial
from hafpipe.robust.merge import spatial_reassign
from hafpipe.robust.sequential import segment_planes
from test_sequential import multi_plane_scene


def _random_problem(rng, n=9, k=3, t=1.0):
    R = rng.uniform(0, 1.5 * t, (k, n))
    x = rng.uniform(0, 10, (n, 2))
    G = spatial.neighbourhood_graph(x, x, 3)
    return R, G


def test_expansion_move_is_the_best_move_brute_force():
    """One α-expansion (a max-flow cut) is the best of all 2^F expansion moves."""
    rng = np.random.default_rng(1)
    for trial in range(8):
        R, G = _random_problem(rng)
        t, w = 1.0, float(rng.uniform(0.05, 0.8))
        D = spatial._unary(R, t)
        lab = spatial.spatial_labelling(R, t, G, 0.0)          # nearest plane
        i, j = spatial._edges(G)
        for alpha in range(R.shape[0]):
            got = spatial._expand(D, lab, alpha, i, j, w)
            e_got = spatial.potts_energy(R, got, t, G, w)
            free = np.flatnonzero(np.isfinite(D[alpha]) & (lab != alpha))
            best = spatial.potts_energy(R, lab, t, G, w)
            for bits in itertools.product([0, 1], repeat=free.size):
                cand = lab.copy()
                cand[free[np.asarray(bits, bool)]] = alpha
                best = min(best, spatial.potts_energy(R, cand, t, G, w))
            assert e_got == pytest.approx(best, abs=1e-2 * max(w, 1e-3) + 1e-6), trial


def test_labelling_never_worse_than_start_and_within_twice_the_optimum():
    rng = np.random.default_rng(2)
    for _ in range(3):
        R, G = _random_problem(rng, n=6, k=3)
        t, w = 1.0, 0.4
        start = spatial.spatial_labelling(R, t, G, 0.0)
        got = spatial.spatial_labelling(R, t, G, w, start)
        e = spatial.potts_energy(R, got, t, G, w)
        assert e <= spatial.potts_energy(R, start, t, G, w) + 1e-9
        opt = np.inf
        for lab in itertools.product(range(-1, 3), repeat=R.shape[1]):
            opt = min(opt, spatial.potts_energy(R, np.array(lab), t, G, w))
        assert e <= 2 * opt + 1e-6          # α-expansion's bound for Potts energies


def test_outliers_stay_outliers_and_weight_zero_is_nearest():
    R = np.array([[0.1, 5.0, 0.3], [0.2, 6.0, 0.1]])
    x = np.array([[0, 0], [1, 0], [2, 0]], float)
    G = spatial.neighbourhood_graph(x, x, 2)
    assert spatial.spatial_labelling(R, 1.0, G, 0.0).tolist() == [0, -1, 1]
    assert spatial.spatial_labelling(R, 1.0, G, 10.0)[1] == -1


def test_potts_term_separates_interleaved_planes():
    """Two planes whose homographies both map a band of points within the
    threshold: nearest-plane labels interleave there, the Potts labels split
    the band where the planes meet."""
    rng = np.random.default_rng(0)
    x = np.stack(np.meshgrid(np.arange(40.0), np.arange(20.0)), -1).reshape(-1, 2) * 5
    truth = (x[:, 0] >= 100).astype(int)
    t = 3.0
    # residuals: own plane |N(0, 0.8)|, other plane |N(0, 0.8)| + 0.5 in a band
    # of 60 px around the meeting line, far beyond t elsewhere.
    own = np.abs(rng.normal(0, 0.8, len(x)))
    band = np.abs(x[:, 0] - 100) < 30
    other = np.where(band, np.abs(rng.normal(0, 0.8, len(x))) + 0.5, 50.0)
    R = np.where(truth == 0, [own, other], [other, own])
    G = spatial.neighbourhood_graph(x, x, 8)
    near = spatial.spatial_labelling(R, t, G, 0.0)
    coh = spatial.spatial_labelling(R, t, G, 0.1)
    err_near = np.mean(near[band] != truth[band])
    err_coh = np.mean(coh[band] != truth[band])
    assert err_near > 0.2
    assert err_coh < 0.06
    # and the Potts labels are (nearly) one region per plane: few edges join two planes
    i, j = spatial._edges(G)
    assert np.sum(coh[i] != coh[j]) * 3 < np.sum(near[i] != near[j])
    for k in (0, 1):
        parts = spatial.coherent_parts(np.flatnonzero(coh == k), G)
        assert len(parts[0]) >= 0.98 * np.sum(coh == k)


def test_coherent_parts():
    x = np.array([[0, 0], [1, 0], [2, 0], [50, 0], [51, 0], [100, 0]], float)
    G = spatial.neighbourhood_graph(x, x, 1)
    parts = spatial.coherent_parts(np.array([0, 1, 2, 3, 4]), G)
    assert [sorted(p.tolist()) for p in parts] == [[0, 1, 2], [3, 4]]
    parts = spatial.coherent_parts(np.array([0, 2, 4, 5]), G)     # 1 and 3 left out
    assert [sorted(p.tolist()) for p in parts] == [[4, 5], [0], [2]]
    assert spatial.coherent_parts(np.array([], int), G) == []


def test_spatial_reassign_on_two_exact_planes_keeps_the_truth():
    x1, x2, _, _, lab, Hs = multi_plane_scene(3, sizes=(150, 120), n_outliers=30)
    G = spatial.neighbourhood_graph(x1, x2, 16)
    H2, got = spatial_reassign(x1, x2, list(Hs), lab, 3.0, 20, G, 0.05)
    assert len(H2) == len(Hs)
    assert np.mean(got == lab) > 0.98


def test_segment_planes_with_coherence_on_exact_planes():
    """Planes that are one region each: the coherence rule changes nothing."""
    x1, x2, A, F, lab, Hs = multi_plane_scene(0)
    G = spatial.neighbourhood_graph(x1, x2, 16)
    assert all(len(spatial.coherent_parts(np.flatnonzero(lab == k), G)) <= 2 for k in range(3))
    plain = segment_planes(x1, x2, A, F, "ha", threshold=1.0, min_support=15, seed=0)
    coh = segment_planes(x1, x2, A, F, "ha", threshold=1.0, min_support=15, seed=0,
                         min_coherence=0.5)
    assert coh.n_planes == plain.n_planes == 3
    assert np.array_equal(coh.labels, plain.labels)


def test_coherence_rejects_a_plane_scattered_over_the_others():
    """A 'plane' whose inliers lie one by one between two real planes' points
    (in both images) is no region: the search refits it on its largest part,
    which is below min_support, so it is not a plane."""
    rng = np.random.default_rng(4)
    g = np.stack(np.meshgrid(np.arange(30.0), np.arange(20.0)), -1).reshape(-1, 2) * 10
    x1 = g + rng.uniform(-1, 1, g.shape)
    x2 = x1 + 5.0                                # one plane: a translation
    scattered = rng.choice(len(x1), 40, replace=False)
    x2s = x2.copy()
    x2s[scattered] += 0.8                        # these also fit a second "plane"
    from hafpipe.geometry import affine_from_homography
    A = np.broadcast_to(np.eye(2), (len(x1), 2, 2)).copy()
    G = spatial.neighbourhood_graph(x1, x2s, 16)
    parts = spatial.coherent_parts(scattered, G)
    assert len(parts[0]) < 10
    res = segment_planes(x1, x2s, A, method="ha", threshold=1.0, min_support=20, seed=0,
                         min_coherence=0.5)
    assert res.n_planes == 1


def test_a_start_label_beyond_the_threshold_is_replaced():
    R = np.array([[5.0, 0.1, 0.2], [0.5, 0.3, 9.0]])
    x = np.array([[0, 0], [1, 0], [2, 0]], float)
    G = spatial.neighbourhood_graph(x, x, 2)
    got = spatial.spatial_labelling(R, 1.0, G, 0.1, labels=np.array([0, 0, 1]))
    assert got[0] == 1 and got[2] in (0, -1) and got[2] != 1
    assert np.isfinite(spatial.potts_energy(R, got, 1.0, G, 0.1))



def _facade_and_strip(rng, step_px, sigma=0.0):
    """A facade of 20 × 15 points (x2 = H x1) and a strip of 5 rows (100
    points) above it on a second plane whose transfer differs from the
    facade's by ``step_px`` at the strip (a recessed band, or a strip whose
    homography tilted to take points of the roof above it).
    Returns (x1, x2, H_facade, labels: 0 facade, 1 strip)."""
    g = np.stack(np.meshgrid(np.arange(20.0), np.arange(20.0)), -1).reshape(-1, 2) * 10 + 100
    x1 = g + rng.uniform(-2, 2, g.shape)
    H = np.array([[1.02, 0.01, 15.0], [0.005, 0.99, -8.0], [1e-5, 2e-5, 1.0]])
    x2 = apply_homography(H, x1)
    strip = x1[:, 1] < 150                      # the top 5 rows
    x2[strip, 0] += step_px
    x2 = x2 + rng.normal(0, sigma, x2.shape) if sigma else x2
    return x1, x2, H, strip.astype(int)


@pytest.mark.parametrize("step_px, merged", [(1.5, True), (5.0, False)])
def test_label_cost_merges_a_plane_worth_fewer_points_than_min_support(step_px, merged):
    """Exact data: the strip's 100 points 1.5 px from the facade's
    homography cost 100 × (1.5 / 3)² = 25 outliers when the facade's H takes
    them, fewer than min_support (60): the strip is not worth a label, and
    it and the facade become one plane. The labels alone keep the split
    (the Potts term's few boundary edges cost less than 25). At 5 px, beyond
    the threshold, even the union's compromise H (half the step on each
    side) costs more than 60: the strip is a plane of its own."""
    x1, x2, H, lab = _facade_and_strip(np.random.default_rng(1), step_px)
    from hafpipe.robust.merge import _fit, merge_cost
    Hs = [_fit(x1[lab == k], x2[lab == k]) for k in (0, 1)]
    G = spatial.neighbourhood_graph(x1, x2, 16)
    H_union = _fit(x1, x2)
    cost = merge_cost(x1, x2, Hs[0], Hs[1], H_union, lab == 0, lab == 1, 3.0)
    H_off, got0 = spatial_reassign(x1, x2, Hs, lab, 3.0, 60, G, 0.06)
    H_lc, got = spatial_reassign(x1, x2, Hs, lab, 3.0, 60, G, 0.06, label_cost=1.0)
    assert len(H_off) == 2 and np.array_equal(got0, lab)
    if merged:
        assert cost < 60
        assert len(H_lc) == 1 and np.all(got == 0)
    else:
        assert cost > 60
        assert len(H_lc) == 2 and np.array_equal(got, lab)


def test_label_cost_merges_a_split_plane_under_noise():
    """The same with noise (σ = 0.3 px) and the strip 1.5 px off: merged,
    every point on the one plane, whose H maps every point within 1 px of
    the facade's (a least-squares compromise between the two)."""
    rng = np.random.default_rng(2)
    x1, x2, H, lab = _facade_and_strip(rng, 1.5, sigma=0.3)
    from hafpipe.robust.merge import _fit
    Hs = [_fit(x1[lab == k], x2[lab == k]) for k in (0, 1)]
    G = spatial.neighbourhood_graph(x1, x2, 16)
    H_off, _ = spatial_reassign(x1, x2, Hs, lab, 3.0, 60, G, 0.06)
    assert len(H_off) == 2
    H_lc, got = spatial_reassign(x1, x2, Hs, lab, 3.0, 60, G, 0.06, label_cost=1.0)
    assert len(H_lc) == 1 and np.mean(got == 0) > 0.99
    assert np.max(np.linalg.norm(apply_homography(H_lc[0], x1) - apply_homography(H, x1),
                                 axis=1)) < 1.5


def test_label_cost_keeps_distinct_planes():
    """Planes of random scenes (distinct by construction), one of only 40
    points: a label cost of one min_support merges none of them."""
    for seed in (3, 5):
        x1, x2, _, _, lab, Hs = multi_plane_scene(seed, sizes=(150, 120, 40), n_outliers=30)
        G = spatial.neighbourhood_graph(x1, x2, 16)
        H2, got = spatial_reassign(x1, x2, list(Hs), lab, 3.0, 20, G, 0.05, label_cost=1.0)
        assert len(H2) == len(Hs)
        assert np.mean(got == lab) > 0.98
