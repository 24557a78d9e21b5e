"""A method registered in the method registry runs through the benchmarks."""
from __future__ import annotations

import csv

import pytest
from click.testing import CliRunner

from hafpipe.cli import cli
from hafpipe.methods import REGISTRY, Method, PlaneResult, register, unregister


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


def test_unknown_method_is_refused(tmp_path):
    res = CliRunner().invoke(cli, ["bench", "robustness", "--out", str(tmp_path),
                                   "--seeds", "1", "--points", "100", "--speed-trials", "1",
                                   "--blas-threads", "0", "--methods", "nope"])
    assert res.exit_code == 2 and "nope" in res.output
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
