"""Bad input raises the documented errors with a message naming the problem:
InputError (a ValueError) for what the caller got wrong, and
DegenerateConfigurationError when the data do not determine H — never a
silently wrong matrix."""
from __future__ import annotations

import numpy as np
import pytest

import hafpipe
from hafpipe import DegenerateConfigurationError, InputError, estimate_homography
from hafpipe.geometry import affine_from_homography, apply_homography

FORMS = {
    "LIN": dict(normalize=False, refine=False),
    "Norm": dict(normalize=True, refine=False),
    "LM": dict(normalize=True, refine=True),
}


@pytest.fixture
def data(scene):
    """(x1, x2, A, F) of the exact shared scene, 10 correspondences."""
    return scene.x1[:10].copy(), scene.x2[:10].copy(), scene.A[:10].copy(), scene.F.copy()


def test_error_hierarchy():
    assert issubclass(InputError, ValueError)
    assert issubclass(DegenerateConfigurationError, ValueError)
    assert issubclass(InputError, hafpipe.HafpipeError)
    assert issubclass(DegenerateConfigurationError, hafpipe.HafpipeError)


# -- shapes ----------------------------------------------------------------------

@pytest.mark.parametrize("arg, value, match", [
    ("x1", np.zeros((10, 3)), r"x1 must have shape \(N, 2\)"),
    ("x1", np.zeros(20), r"x1 must have shape \(N, 2\)"),
    ("x1", np.zeros((10, 2, 1)), r"x1 must have shape \(N, 2\)"),
    ("x2", np.zeros((9, 2)), r"x2 has 9 rows, expected 10"),
    ("x2", np.zeros((10, 3)), r"x2 must have shape \(N, 2\)"),
    ("affines", np.zeros((10, 2, 3)), r"affines must have shape \(10, 2, 2\)"),
    ("affines", np.zeros((9, 2, 2)), r"affines must have shape \(10, 2, 2\)"),
    ("affines", np.zeros((10, 4)), r"affines must have shape \(10, 2, 2\)"),
    ("F", np.zeros((3, 4)), r"F must have shape \(3, 3\)"),
    ("F", np.zeros(9), r"F must have shape \(3, 3\)"),
])
def test_wrong_shapes(data, arg, value, match):
    kw = dict(zip(("x1", "x2", "affines", "F"), data))
    kw[arg] = value
    with pytest.raises(InputError, match=match):
        estimate_homography(**kw, method="haf")


def test_non_numeric_input(data):
    x1, x2, A, F = data
    with pytest.raises(InputError, match="x1 must be a numeric"):
        estimate_homography([["a", "b"]] * 10, x2, A, F, method="haf")


@pytest.mark.parametrize("arg", ["x1", "x2", "affines", "F"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_values(data, arg, bad):
    kw = dict(zip(("x1", "x2", "affines", "F"), data))
    kw[arg].flat[3] = bad
    with pytest.raises(InputError, match=f"{arg} contains NaN or inf"):
        estimate_homography(**kw, method="haf")


def test_zero_fundamental_matrix(data):
    x1, x2, A, _ = data
    with pytest.raises(InputError, match="F is all zeros"):
        estimate_homography(x1, x2, A, np.zeros((3, 3)), method="3pt")


# -- missing inputs, counts, options --------------------------------------------

@pytest.mark.parametrize("method, missing, match", [
    ("ha", "affines", r"method 'ha' needs affines"),
    ("haf", "affines", r"method 'haf' needs affines"),
    ("3pt", "F", r"method '3pt' needs the fundamental matrix F"),
    ("haf", "F", r"method 'haf' needs the fundamental matrix F"),
])
def test_missing_affines_or_F(data, method, missing, match):
    kw = dict(zip(("x1", "x2", "affines", "F"), data))
    kw[missing] = None
    with pytest.raises(InputError, match=match):
        estimate_homography(**kw, method=method)


@pytest.mark.parametrize("method, needed", [("dlt", 4), ("3pt", 3), ("ha", 2), ("haf", 1)])
def test_too_few_correspondences(data, method, needed):
    x1, x2, A, F = data
    n = needed - 1
    with pytest.raises(InputError, match=f"method '{method}' needs at least {needed} "
                                         f"correspondences, got {n}"):
        estimate_homography(x1[:n], x2[:n], A[:n], F, method=method)


def test_unknown_method(data):
    with pytest.raises(InputError, match=r"unknown method 'rhe'.*dlt, 3pt, ha, haf"):
        estimate_homography(*data, method="rhe")


@pytest.mark.parametrize("kw, match", [
    (dict(point_sigma=0.0), "point_sigma must be a positive number"),
    (dict(point_sigma=np.nan), "point_sigma must be a positive number"),
    (dict(affine_sigma=-0.1), "affine_sigma must be a positive number"),
    (dict(affine_sigma=np.inf), "affine_sigma must be a positive number"),
    (dict(affine_weights=np.ones(9)), r"affine_weights must be a finite \(10,\) array"),
    (dict(affine_weights=np.full(10, np.nan)), r"affine_weights must be a finite"),
])
def test_bad_options(data, kw, match):
    with pytest.raises(InputError, match=match):
        estimate_homography(*data, method="ha", **kw)


# -- degenerate configurations ------------------------------------------------------

def correspondences(H, x1):
    return x1, apply_homography(H, x1), affine_from_homography(H, x1)


ON_A_LINE = np.array([200.0, 150.0]) + np.outer([0, 7, 19, 33, 40, 52], [3.0, 1.0])


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("case, method, x1", [
    ("dlt: 4 points, 3 collinear", "dlt",
     np.array([[200.0, 150.0], [230.0, 160.0], [275.0, 175.0], [500.0, 400.0]])),
    ("dlt: 4 collinear points", "dlt", ON_A_LINE[:4]),
    ("dlt: 6 collinear points", "dlt", ON_A_LINE),
    ("dlt: 4 coincident points", "dlt", np.full((4, 2), 321.0)),
    ("3pt: 3 collinear points", "3pt", ON_A_LINE[:3]),
    ("3pt: 6 collinear points", "3pt", ON_A_LINE),
    ("ha: the same AC twice", "ha", np.array([[200.0, 150.0], [200.0, 150.0]])),
])
def test_degenerate_configurations_raise(scene, case, method, x1, form):
    x1, x2, A = correspondences(scene.H, x1)
    with pytest.raises(DegenerateConfigurationError, match="do not determine a homography"):
        estimate_homography(x1, x2, A, scene.F, method=method, **FORMS[form])


def test_collinear_acs_are_not_degenerate(scene, homography_error):
    """Affines fix what collinear points leave open: HA and HAF still recover H."""
    x1, x2, A = correspondences(scene.H, ON_A_LINE)
    for method in ("ha", "haf"):
        H = estimate_homography(x1, x2, A, scene.F, method=method)
        assert homography_error(H, scene.H) < 1e-9


# -- argument types and ranges of the public API ---------------------------------

def _is_input_error(exc_info, arg):
    """The error is hafpipe's InputError (a ValueError) and names the argument."""
    assert isinstance(exc_info.value, hafpipe.HafpipeError)
    assert isinstance(exc_info.value, ValueError)
    assert arg in str(exc_info.value)


@pytest.mark.parametrize("kw, arg", [
    (dict(seed="x"), "seed"),
    (dict(seed=-1), "seed"),
    (dict(seed=1.5), "seed"),
    (dict(seed=True), "seed"),
    (dict(threshold="2"), "threshold"),
    (dict(threshold=1e308), "threshold"),
    (dict(threshold=-1.0), "threshold"),
    (dict(threshold=np.nan), "threshold"),
    (dict(confidence="x"), "confidence"),
    (dict(confidence=1.5), "confidence"),
    (dict(max_iterations="x"), "max_iterations"),
    (dict(max_iterations=np.inf), "max_iterations"),
    (dict(max_iterations=2.5), "max_iterations"),
    (dict(batch_size=0), "batch_size"),
    (dict(batch_size=-3), "batch_size"),
    (dict(batch_size="64"), "batch_size"),
    (dict(min_inliers=0), "min_inliers"),
    (dict(min_inliers="x"), "min_inliers"),
    (dict(max_threshold=1e308), "max_threshold"),
    (dict(point_sigma="1"), "point_sigma"),
    (dict(scoring=["msac"]), "scoring"),
    (dict(method=["ha"]), "method"),
    (dict(affine_weights=-np.ones(10)), "affine_weights"),
])
def test_bad_ransac_arguments(data, kw, arg):
    with pytest.raises(InputError) as exc_info:
        hafpipe.ransac_homography(*data, **{"method": "ha", **kw})
    _is_input_error(exc_info, arg)


def test_valid_seeds_are_accepted(data):
    """Integers ≥ 0 (also NumPy's), SeedSequence and Generator stay valid and
    give the result of the same integer seed."""
    ref = hafpipe.ransac_homography(*data, method="ha", seed=7)
    for seed in (np.int64(7), np.random.SeedSequence(7), np.random.default_rng(7)):
        res = hafpipe.ransac_homography(*data, method="ha", seed=seed)
        assert np.array_equal(res.H, ref.H) and np.array_equal(res.inliers, ref.inliers)


@pytest.mark.parametrize("arg", ["x1", "x2", "affines"])
@pytest.mark.parametrize("kind, match", [("complex", "must be real numbers"),
                                         ("bool", "must be numbers, got a boolean array")])
def test_complex_and_boolean_arrays(data, arg, kind, match):
    kw = dict(zip(("x1", "x2", "affines", "F"), data))
    kw[arg] = kw[arg] + 0j if kind == "complex" else kw[arg] > kw[arg].mean()
    for fit in (estimate_homography, hafpipe.ransac_homography):
        with pytest.raises(InputError, match=f"{arg} {match}"):
            fit(**kw, method="haf")


@pytest.mark.parametrize("kind", ["complex", "bool"])
def test_complex_and_boolean_fundamental_matrix(data, kind):
    x1, x2, A, F = data
    F = F + 0j if kind == "complex" else F > 0
    with pytest.raises(InputError, match="F must be"):
        estimate_homography(x1, x2, A, F, method="haf")


@pytest.mark.parametrize("arg", ["x1", "x2", "affines"])
def test_huge_coordinates(data, arg):
    """Coordinates × 1e200 would overflow the solvers: refused, naming the array."""
    kw = dict(zip(("x1", "x2", "affines", "F"), data))
    kw[arg] = kw[arg] * 1e200
    for fit in (estimate_homography, hafpipe.ransac_homography):
        with pytest.raises(InputError, match=f"{arg} has entries of magnitude"):
            fit(**kw, method="haf")


def test_large_exact_coordinates_still_work(scene, homography_error):
    """Exact data far from the origin (1e6 px offsets) is valid and recovered."""
    shift = np.array([[1, 0, 1e6], [0, 1, -2e6], [0, 0, 1]])
    H = shift @ scene.H @ np.linalg.inv(shift)
    x1 = scene.x1 + [1e6, -2e6]
    x2 = apply_homography(H, x1)
    assert homography_error(estimate_homography(x1, x2, method="dlt"), H) < 1e-6


@pytest.mark.parametrize("H, x1, arg", [
    (np.eye(2), np.zeros((4, 2)), "H"),
    (np.eye(3)[:, :2], np.zeros((4, 2)), "H"),
    ("eye", np.zeros((4, 2)), "H"),
    (np.eye(3) + 0j, np.zeros((4, 2)), "H"),
    (np.eye(3) > 0, np.zeros((4, 2)), "H"),
    (np.eye(3), np.zeros((4, 3)), "x1"),
    (np.eye(3), np.zeros(2), "x1"),
    (np.stack([np.eye(3)] * 3), np.zeros((2, 5, 2)), "batch axes"),
])
def test_affine_from_homography_bad_input(H, x1, arg):
    with pytest.raises(InputError) as exc_info:
        hafpipe.affine_from_homography(H, x1)
    _is_input_error(exc_info, arg)


def test_affine_from_homography_batches_still_work(scene):
    """Batched H (K, 3, 3) with points (K, 1, 2), as the feature code calls it."""
    Hs = np.stack([scene.H, 2 * scene.H])
    A = affine_from_homography(Hs, scene.x1[:2, None, :])
    assert A.shape == (2, 1, 2, 2)
    assert np.allclose(A[:, 0], affine_from_homography(scene.H, scene.x1[:2]))


# -- near-degenerate configurations: judged by conditioning ------------------------

OFF_LINE = np.array([-1.0, 3.0]) / np.sqrt(10)      # unit normal of ON_A_LINE's direction


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("case, method, x1", [
    ("dlt: 6 points 1e-6 px off a line", "dlt",
     ON_A_LINE + 1e-6 * np.array([1, -1, 2, 0.5, -2, 1])[:, None] * OFF_LINE),
    ("dlt: 4 points, 3 of them 1e-6 px off a line", "dlt",
     np.array([[200.0, 150.0], [230.0, 160.0], [275.0, 175.0 + 1e-6], [500.0, 400.0]])),
    ("3pt: 3 points 1e-6 px off a line", "3pt",
     ON_A_LINE[:3] + 1e-6 * np.array([1, -1, 1])[:, None] * OFF_LINE),
])
def test_nearly_collinear_points_raise(scene, rng, case, method, x1, form):
    """A millipixel of noise would decide H: refused, saying why, not a wrong H."""
    x1, x2, A = correspondences(scene.H, x1)
    x2 = x2 + rng.normal(0, 1e-3, x2.shape)
    with pytest.raises(DegenerateConfigurationError) as exc_info:
        estimate_homography(x1, x2, A, scene.F, method=method, **FORMS[form])
    msg = str(exc_info.value)
    assert "do not determine a homography" in msg and "nearly) collinear" in msg
    assert isinstance(exc_info.value, ValueError)


def test_valid_configurations_are_well_above_the_conditioning_tolerance():
    """Minimal samples of the paper's synthetic scenes (the benchmarks' data)
    are orders of magnitude away from the tolerance."""
    from hafpipe.solvers.conditioning import POINT_CONDITION_TOL, point_conditioning
    from hafpipe.synthetic import random_plane_scene

    worst = {"dlt": np.inf, "3pt": np.inf}
    for seed in range(200):
        s = random_plane_scene(np.random.default_rng(seed), n_points=4)
        for method, k in (("dlt", 4), ("3pt", 3)):
            worst[method] = min(worst[method], point_conditioning(s.x1[:k], method),
                                point_conditioning(s.x2[:k], method))
    assert worst["dlt"] > 30 * POINT_CONDITION_TOL
    assert worst["3pt"] > 30 * POINT_CONDITION_TOL


def test_large_exact_coordinates_are_well_conditioned(scene, homography_error):
    """Conditioning does not depend on where the points are: 1e9 px offsets."""
    from hafpipe.solvers.conditioning import point_conditioning

    far = scene.x1[:4] + [1e9, -1e9]
    assert np.isclose(point_conditioning(far, "dlt"), point_conditioning(scene.x1[:4], "dlt"),
                      rtol=1e-4)


def test_ransac_still_skips_degenerate_samples(scene, homography_error):
    """RANSAC draws (nearly) collinear minimal samples all the time; they are
    rejected silently (the solver's ok=False), never raised."""
    x1 = np.vstack([ON_A_LINE + 1e-6 * OFF_LINE, scene.x1])
    x2 = apply_homography(scene.H, x1)
    for method in ("dlt", "3pt"):
        res = hafpipe.ransac_homography(x1, x2, None, scene.F, method=method, threshold=1.0)
        assert res.inliers.all()
        assert homography_error(res.H, scene.H) < 1e-6
