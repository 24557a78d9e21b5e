"""The method registry: spec parsing, every entry on exact data, a toy method
registered from a test and run through the estimate stage."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from hafpipe import InputError
from hafpipe.config import load_config
from hafpipe.geometry import affine_from_homography, transfer_error
from hafpipe.methods import (AC_SOURCES, REGISTRY, Calibration, Method, MethodSpec,
                             PlaneInput, PlaneResult, describe, estimate_plane, get_method,
                             method_names, parse_method, register, rhe_candidates,
                             unregister)
from hafpipe.solvers import dlt

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "data_samples"
SECTION = load_config(None)["estimate"]


# --- specs ----------------------------------------------------------------------

def test_parse_valid_specs():
    assert parse_method("ha@refined") == MethodSpec("ha", "refined")
    assert str(parse_method(" haf @ delaunay ")) == "haf@delaunay"
    s = parse_method("opencv")
    assert s.source is None and s.method is REGISTRY["opencv"] and s.text == "opencv"
    assert parse_method(s) == s
    assert parse_method("rhe-ncc") == MethodSpec("rhe")       # alias of the NCC pick
    assert len({parse_method("ha@asift"), MethodSpec("ha", "asift")}) == 1


@pytest.mark.parametrize("text", ["nope", "ha@", "@refined", "", "HA"])
def test_unknown_or_malformed_spec_names_spec_and_known(text):
    with pytest.raises(InputError) as exc:
        parse_method(text, what="estimate.methods")
    msg = str(exc.value)
    assert "estimate.methods" in msg and repr(text) in msg and "opencv" in msg


@pytest.mark.parametrize("text", ["ha@sim1", "dlt@refined", "rhe@asift", "opencv@refined"])
def test_source_not_accepted(text):
    with pytest.raises(InputError, match="not accepted"):
        parse_method(text)


def test_caller_widens_sources():
    assert parse_method("ha@sim1", ac_sources=("sim1",)).source == "sim1"
    assert parse_method("dlt@refined", point_sources=("refined",)).source == "refined"
    assert parse_method("opencv@refined", point_sources=("refined",)).name == "opencv"
    with pytest.raises(InputError):        # an AC source is no point source
        parse_method("dlt@sim1", ac_sources=("sim1",))
    assert parse_method("whatever@x", check=False) == MethodSpec("whatever", "x")


def test_registry_lists_the_builtin_methods():
    assert method_names()[:8] == ("opencv", "magsac", "dlt", "3pt", "ha", "haf", "rhe",
                                  "rhe-min")
    assert {m: REGISTRY[m].sample_size for m in ("dlt", "3pt", "ha", "haf")} == {
        "dlt": 4, "3pt": 3, "ha": 2, "haf": 1}
    assert REGISTRY["ha"].sources == AC_SOURCES and REGISTRY["dlt"].sources == ()
    assert REGISTRY["haf"].needs == {"points", "acs", "F"}
    assert REGISTRY["rhe"].needs_calibration and REGISTRY["rhe"].needs_images
    from hafpipe.stages.affine import SOURCES
    assert AC_SOURCES == SOURCES
    assert all(name in describe() for name in method_names())


def test_missing_input_is_input_error(scene):
    with pytest.raises(InputError, match="needs acs"):
        REGISTRY["ha"].run(PlaneInput(scene.x1, scene.x2), SECTION)
    with pytest.raises(InputError, match="needs F"):
        REGISTRY["3pt"].run(PlaneInput(scene.x1, scene.x2), SECTION)


# --- every entry on exact data ----------------------------------------------------

def exact_input(scene):
    return PlaneInput(scene.x1, scene.x2, affine_from_homography(scene.H, scene.x1), scene.F)


@pytest.mark.parametrize("name", ["opencv", "magsac", "dlt", "3pt", "ha", "haf"])
def test_robust_entries_recover_H_on_exact_data(name, scene, homography_error):
    res = REGISTRY[name].run(exact_input(scene), SECTION)
    assert isinstance(res, PlaneResult)
    assert homography_error(res.H, scene.H) < 1e-6
    assert res.inliers.shape == (len(scene.x1),) and res.inliers.all()
    if REGISTRY[name].solver is not None:
        assert res.details.n_inliers == len(scene.x1)          # the RansacResult


@pytest.mark.parametrize("name", ["opencv", "dlt", "3pt", "ha", "haf"])
def test_one_shot_fit_recovers_H_on_exact_data(name, scene, homography_error):
    H = REGISTRY[name].fit(exact_input(scene))
    assert homography_error(H, scene.H) < 1e-6


def test_estimate_plane_wrapper_matches_the_entry(scene):
    inp = exact_input(scene)
    H, inl = estimate_plane("ha", inp.x1, inp.x2, inp.A, inp.F, SECTION)
    np.testing.assert_array_equal(H, REGISTRY["ha"].run(inp, SECTION).H)
    assert inl.all()


def rendered_plane(seed=3):
    """A textured plane seen by two calibrated cameras (image 2 = image 1 warped by H)."""
    import cv2

    from hafpipe.synthetic import random_plane_scene

    rng = np.random.default_rng(seed)
    scene = random_plane_scene(rng, n_points=40)
    noise = rng.random((600, 800)).astype(np.float32)
    im1 = cv2.GaussianBlur(noise, (0, 0), 3.0)
    im1 = (im1 - im1.min()) / (im1.max() - im1.min())
    im2 = cv2.warpPerspective(im1, scene.H, (800, 600), flags=cv2.INTER_LINEAR)
    return scene, im1, im2


@pytest.mark.parametrize("name", ["rhe", "rhe-min"])
def test_rhe_entries_on_a_rendered_plane(name):
    """RHE searches the plane's angle (to ``tol`` 1e-4 rad) and scores it by NCC
    on resampled patches: close, not exact — the test asks for sub-pixel."""
    scene, im1, im2 = rendered_plane()
    shared = {}
    inp = PlaneInput(scene.x1, scene.x2, calibration=Calibration(scene.K1, scene.K2,
                                                                   scene.R, scene.t),
                     images=(im1, im2), shared=shared)
    res = REGISTRY[name].run(inp, SECTION)
    assert np.median(transfer_error(res.H, scene.x1, scene.x2)) < 0.5
    assert res.extra["n_edges_ok"] >= 1 and res.extra["rhe_avg_rms_px"] >= 0
    c = rhe_candidates(inp, SECTION)
    assert shared["rhe"] is c                       # computed once per plane
    assert res.extra["rhe_avg_rms_px"] == c.avg_rms
    if name == "rhe-min":
        rms = np.sqrt(np.mean(transfer_error(res.H, scene.x1, scene.x2) ** 2))
        assert rms == pytest.approx(min(c.rms), rel=1e-9, abs=1e-12)


# --- a toy method, registered from a test ------------------------------------------

def toy_estimate(inp: PlaneInput, section) -> PlaneResult:
    """A non-robust 4-point DLT of all the points (the "one solver file")."""
    H, ok = dlt(inp.x1, inp.x2)
    if not ok:
        raise InputError("toy: degenerate")
    H = H / H[2, 2]
    return PlaneResult(H, transfer_error(H, inp.x1, inp.x2) < section["threshold"],
                       {"toy": True})


@pytest.fixture
def toy():
    m = register(Method("toy-dlt", "a test's DLT of all points", toy_estimate,
                        sample_size=4, solver="dlt", robust=False))
    yield m
    unregister("toy-dlt")
    assert "toy-dlt" not in REGISTRY


def test_toy_method_is_a_registry_entry(toy, scene, homography_error):
    assert get_method("toy-dlt") is toy and parse_method("toy-dlt").method is toy
    assert "toy-dlt" in describe()
    res = toy.run(exact_input(scene), SECTION)
    assert homography_error(res.H, scene.H) < 1e-6
    with pytest.raises(InputError, match="already registered"):
        register(toy)


def test_unregistered_toy_is_unknown():
    with pytest.raises(InputError, match="unknown method"):
        parse_method("toy-dlt")


@pytest.mark.slow
def test_toy_method_through_the_estimate_stage(toy, tmp_path):
    from click.testing import CliRunner

    from hafpipe.cli.app import cli

    for p in SAMPLES.iterdir():
        shutil.copy(p, tmp_path / p.name)
    out = tmp_path / "run"
    r = CliRunner().invoke(cli, [
        "-q", "run", str(tmp_path / "corner_1.png"), str(tmp_path / "corner_2.png"),
        "--cameras", str(tmp_path / "corner_1.P"), str(tmp_path / "corner_2.P"),
        "--out", str(out), "--config", "fast", "--until", "estimate",
        "--set", 'estimate.methods=["dlt", "toy-dlt", "ha@refined"]'])
    assert r.exit_code == 0, r.output
    est = json.loads((out / "estimates.json").read_text())
    assert len(est["planes"]) >= 3
    m = np.load(out / "matches.npz")
    for plane in est["planes"]:
        toy_e, dlt_e = plane["methods"]["toy-dlt"], plane["methods"]["dlt"]
        assert toy_e["H"] is not None and toy_e["toy"] is True
        # The plane's points are (nearly) all inliers of one plane: the toy's
        # least-squares H transfers them about as well as hafpipe's RANSAC.
        assert toy_e["median_px"] < 2.0 and dlt_e["median_px"] < 2.0
        idx = np.asarray(plane["inliers"])
        e = transfer_error(np.array(toy_e["H"]), m["x1"][idx], m["x2"][idx])
        assert np.isclose(np.median(e), toy_e["median_px"])
    # an unknown method is a one-line input error naming the known ones
    r = CliRunner().invoke(cli, ["estimate", "--out", str(out), "--set",
                                 'estimate.methods=["nope"]'])
    assert isinstance(r.exception, InputError)
    assert "estimate.methods" in str(r.exception) and "known: opencv" in str(r.exception)
    assert "\n" not in str(r.exception)


def test_stage_config_is_checked_against_the_registry(toy):
    from hafpipe.stages.estimate import best_method, parse_methods

    specs = parse_methods({"methods": ["opencv", "ha@refined", "toy-dlt"]})
    assert [str(s) for s in specs] == ["opencv", "ha@refined", "toy-dlt"]
    with pytest.raises(InputError, match="estimate.methods.*'nope'.*known: opencv"):
        parse_methods({"methods": ["opencv", "nope"]})
    with pytest.raises(InputError, match="estimate.methods.*not accepted"):
        parse_methods({"methods": ["dlt@refined"]})
    rec = {"methods": {"opencv": {"H": [[1]]},
                       "ha@delaunay": {"H": [[1]], "affine_source": "delaunay"},
                       "ha@refined": {"H": [[1]], "affine_source": "refined"},
                       "haf": {"H": None}, "toy-dlt": {"H": [[1]]}}}
    assert best_method(rec) == "ha@refined"
    assert best_method(rec, prefer=("toy-dlt",)) == "toy-dlt"
    # Aliases are resolved on both sides.
    rec = {"methods": {"rhe-ncc": {"H": [[1]]}}}
    assert best_method(rec, prefer=("rhe",)) == "rhe-ncc"
    assert best_method({"methods": {"rhe": {"H": [[1]]}}}, prefer=("rhe-ncc",)) == "rhe"


def test_stage_rejects_repeated_specs_after_canonicalisation():
    from hafpipe.stages.estimate import parse_methods

    for methods in (["rhe", "rhe-ncc"], ["ha", " ha"], ["ha@refined", "ha @refined"]):
        with pytest.raises(InputError, match=r"^estimate\.methods: .* repeats") as exc:
            parse_methods({"methods": methods})
        assert "\n" not in str(exc.value)
    assert [str(s) for s in parse_methods({"methods": [" ha", "ha@refined"]})] == \
        ["ha", "ha@refined"]


def test_stage_offers_its_ac_sources_to_a_registered_ac_method():
    from hafpipe.stages.estimate import parse_methods

    m = register(Method("toy-ac", "ACs, no sources of its own", toy_estimate,
                        needs=frozenset({"points", "acs"})))
    try:
        assert m.sources == ()
        assert [str(s) for s in parse_methods({"methods": ["toy-ac@refined"]})] == \
            ["toy-ac@refined"]
        with pytest.raises(InputError, match="not accepted"):
            parse_method("toy-ac@refined")      # without the stage's sources
    finally:
        unregister("toy-ac")


def test_estimate_help_lists_a_method_registered_after_import(toy):
    from click.testing import CliRunner

    from hafpipe.cli.app import cli

    r = CliRunner().invoke(cli, ["estimate", "--help"])
    assert r.exit_code == 0, r.output
    assert "toy-dlt" in r.output and "a test's DLT of all points" in r.output


# --- the registry's rules ---------------------------------------------------------

def test_specs_sort_by_name_then_source():
    specs = [parse_method("ha@asift"), parse_method("ha"), parse_method("dlt"),
             parse_method("ha@delaunay")]
    assert [str(s) for s in sorted(specs)] == ["dlt", "ha", "ha@asift", "ha@delaunay"]
    assert MethodSpec("ha") < MethodSpec("ha", "asift") <= MethodSpec("ha", "asift")


def test_replace_keeps_the_entry_in_place():
    order = method_names()
    old = REGISTRY["dlt"]
    new = register(Method("dlt", "replaced", old.estimate, sample_size=4, solver="dlt"),
                   replace=True)
    try:
        assert method_names() == order and get_method("dlt") is new
    finally:
        register(old, replace=True)
    assert method_names() == order and REGISTRY["dlt"] is old


def test_a_name_that_was_an_alias_is_not_shadowed():
    from hafpipe.methods import canonical_name

    assert canonical_name("rhe-ncc") == "rhe"
    with pytest.raises(InputError, match="already registered"):
        register(Method("rhe-ncc", "x", toy_estimate))
    m = register(Method("rhe-ncc", "takes the alias over", toy_estimate), replace=True)
    try:
        assert get_method("rhe-ncc") is m and parse_method("rhe-ncc").name == "rhe-ncc"
        assert get_method("rhe").name == "rhe"
    finally:
        unregister("rhe-ncc")
    # rhe's alias is gone with the take-over; the entry itself is untouched.
    register(REGISTRY["rhe"], replace=True)
    assert get_method("rhe-ncc") is REGISTRY["rhe"]


@pytest.mark.parametrize("aliases", [("Bad",), ("a b",), ("x@y",), ("",), ("dlt",),
                                     ("toy-2", "toy-2"), ("toy-a",)])
def test_aliases_are_checked_like_names(aliases):
    with pytest.raises(InputError):
        register(Method("toy-a", "x", toy_estimate, aliases=aliases))
    assert "toy-a" not in REGISTRY
