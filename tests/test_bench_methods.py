"""A method registered in the method registry runs through the benchmarks."""
from __future__ import annotations

import csv

import pytest
from click.testing import CliRunner

from hafpipe.cli import cli
from hafpipe.methods import REGISTRY, Method, register, unregister


@pytest.fixture
def toy():
    """``toy``: hafpipe's HA-RANSAC under another name (so its figures are known)."""
    calls = []

    def estimate(inp, section):
        calls.append(inp.n)
        return REGISTRY["ha"].estimate(inp, section)

    register(Method("toy", "HA-RANSAC in disguise (test)", estimate,
                    needs=frozenset({"points", "acs"}), sample_size=2, solver="ha"))
    try:
        yield calls
    finally:
        unregister("toy")
    assert "toy" not in REGISTRY


def test_toy_method_runs_through_bench_robustness(tmp_path, toy):
    out = tmp_path / "bench"
    res = CliRunner().invoke(cli, ["bench", "robustness", "--out", str(out), "--seeds", "2",
                                   "--points", "200", "--outliers", "50",
                                   "--speed-trials", "1", "--blas-threads", "0",
                                   "--methods", "HA-RSC,cv2 RANSAC,toy"])
    assert res.exit_code == 0, res.output
    assert toy == [200, 200]                          # one call per data set
    with open(out / "robustness.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["method"] for r in rows] == ["HA-RSC", "cv2 RANSAC", "toy"] * 2
    by = {(r["seed"], r["method"]): r for r in rows}
    for seed in ("0", "1"):
        ha, mine = by[seed, "HA-RSC"], by[seed, "toy"]
        # Same data, same seed, same RANSAC: the same H, inliers and iterations.
        for k in ("found", "error_px", "failed", "iterations", "n_inliers"):
            assert mine[k] == ha[k], k
        assert float(mine["error_px"]) < 1.0 and mine["failed"] == "0"
    assert "| toy |" in (out / "robustness.md").read_text()


def test_unknown_method_is_refused(tmp_path, capsys):
    from hafpipe.cli import main

    with pytest.raises(SystemExit) as ex:
        main(["bench", "robustness", "--out", str(tmp_path), "--seeds", "1", "--points", "100",
              "--speed-trials", "1", "--blas-threads", "0", "--methods", "nope"])
    assert ex.value.code == 2 and "nope" in capsys.readouterr().err
    assert not (tmp_path / "robustness.csv").exists()


def test_toy_method_runs_through_bench_affine_rows(toy):
    """The affine benchmark's homography part takes registry names too."""
    from hafpipe.bench.affine_measure import plane_methods

    specs = [str(s) for s in plane_methods(False, ["asift", "delaunay"],
                                           ("opencv", "3pt", "toy", "rhe"))]
    # 3pt needs F (none here), RHE a calibration: both left out; toy once per AC source.
    assert specs == ["opencv", "toy@asift", "toy@delaunay"]
    specs = [str(s) for s in plane_methods(True, ["asift"], ("3pt", "toy"))]
    assert specs == ["3pt", "toy@asift"]


@pytest.mark.parametrize("name, why", [("ha@refined", "no @SOURCE"),
                                       ("rhe", "calibration and images"),
                                       ("rhe-min", "calibration and images"),
                                       ("nope", "unknown method")])
def test_robustness_rows_refuse_what_the_trials_cannot_run(name, why, capsys):
    """Sources and methods that need a calibration or images would fail (or
    be ignored) on every trial: refused up front, naming --methods."""
    from hafpipe.bench.robustness import method_rows
    from hafpipe.cli import main
    from hafpipe.errors import InputError

    with pytest.raises(InputError, match=why) as exc:
        method_rows(["HA-RSC", name])
    assert str(exc.value).startswith("--methods: ")
    with pytest.raises(SystemExit) as ex:
        main(["bench", "robustness", "--seeds", "1", "--methods", name])
    err = capsys.readouterr().err.strip().splitlines()
    assert ex.value.code == 2 and err == [f"hafpipe: error: {exc.value}"]


def test_robustness_run_method_counts_failures_but_not_input_errors():
    from hafpipe.bench.robustness import make_trial, run_method
    from hafpipe.errors import EstimationError, InputError

    trial = make_trial(0, 0.5, n=100)

    def fails(inp, section):
        raise EstimationError("no model")

    def wrong(inp, section):
        raise InputError("a bug of the caller")

    register(Method("toy-fails", "always fails (test)", fails, frozenset({"points"}),
                    sample_size=4, solver="dlt"))
    register(Method("toy-wrong", "a wrong call (test)", wrong, frozenset({"points"})))
    try:
        H, its, nin, _, _ = run_method("toy-fails", trial, 3.0, 50, 0.99, 0)
        assert H is None and nin == 0 and its == 50
        with pytest.raises(InputError, match="a bug of the caller"):
            run_method("toy-wrong", trial, 3.0, 50, 0.99, 0)
    finally:
        unregister("toy-fails")
        unregister("toy-wrong")
