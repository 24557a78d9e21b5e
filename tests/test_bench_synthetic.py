"""``hafpipe bench synthetic`` on a tiny run: the files are written, the
numbers are sane against ground truth, and the same seed gives the same CSV."""
from __future__ import annotations

import csv

import numpy as np
import pytest
from click.testing import CliRunner

from hafpipe.bench import synthetic as bench
from hafpipe.cli import cli

TINY = ["--planes", "3", "--sigmas", "0,1", "--points", "20", "--seed", "7"]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    result = CliRunner().invoke(cli, ["bench", "synthetic", *TINY, "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out


def read_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_writes_csv_markdown_and_plots(tiny_run):
    for name in ("synthetic.csv", "synthetic.md", "synthetic_methods.png",
                 "synthetic_ha.png", "synthetic_haf.png"):
        assert (tiny_run / name).stat().st_size > 0, name
    for name in ("synthetic_methods.png", "synthetic_ha.png", "synthetic_haf.png"):
        assert (tiny_run / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tiny_run.glob(".hafpipe-tmp-*"))  # atomic writes left nothing behind


def test_csv_is_long_format_and_complete(tiny_run):
    rows = read_rows(tiny_run / "synthetic.csv")
    assert list(rows[0]) == ["regime", "sigma", "plane", "method", "error_px"]
    per_regime = {r: sum(r in spec.regimes for spec in bench.METHODS.values())
                  for r in bench.REGIMES}
    assert len(rows) == 3 * 2 * sum(per_regime.values())  # planes × σ × methods
    keys = {(r["regime"], r["sigma"], r["plane"], r["method"]) for r in rows}
    assert len(keys) == len(rows)
    errors = np.array([float(r["error_px"]) for r in rows])
    assert np.all(np.isfinite(errors)) and np.all(errors >= 0)


def test_errors_match_ground_truth(tiny_run):
    rows = read_rows(tiny_run / "synthetic.csv")
    err = {(int(r["regime"]), float(r["sigma"]), r["method"]): [] for r in rows}
    for r in rows:
        err[int(r["regime"]), float(r["sigma"]), r["method"]].append(float(r["error_px"]))
    # Exact points and affines: every method recovers H (OpenCV to its own LM
    # tolerance, ours to round-off).
    regime1 = [m for m, spec in bench.METHODS.items() if 1 in spec.regimes]
    for method in regime1:
        tol = 1e-4 if method == "OpenCV" else 1e-8
        assert max(err[1, 0.0, method]) < tol, method
    # With 1 px noise the errors are sub-pixel to a few pixels, and knowing F
    # and exact affines helps: HAF beats OpenCV on every plane here.
    for method in regime1:
        assert 0.01 < np.median(err[1, 1.0, method]) < 3.0, method
    assert np.all(np.array(err[1, 1.0, "Norm HAF"]) < np.array(err[1, 1.0, "OpenCV"]))


def test_markdown_tables(tiny_run):
    md = (tiny_run / "synthetic.md").read_text()
    for regime in bench.REGIMES:
        assert f"## Regime {regime}:" in md
    assert md.count("| method | σ=0 | σ=1 |") == 3 * len(bench.REGIMES)
    assert md.count("| OpenCV | — | 1.00 |") == len(bench.REGIMES)  # its own ratio
    assert "--planes 3 --sigmas 0,1 --points 20 --affine-noise 0.02 --seed 7" in md


def test_same_seed_gives_identical_csv(tiny_run, tmp_path):
    result = CliRunner().invoke(cli, ["bench", "synthetic", *TINY, "--no-plots",
                                      "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "synthetic.csv").read_bytes() == (tiny_run / "synthetic.csv").read_bytes()


@pytest.mark.parametrize("args, message", [
    (["--sigmas", "0,a"], "not a comma-separated list of numbers"),
    (["--sigmas", "-1"], "non-negative"),
    (["--planes", "0"], "--planes"),
    (["--points", "5"], "--points"),
])
def test_bad_options_are_rejected(args, message, tmp_path):
    result = CliRunner().invoke(cli, ["bench", "synthetic", *args, "--out", str(tmp_path)])
    assert result.exit_code == 2
    assert message in result.output
    assert not (tmp_path / "synthetic.csv").exists()


def test_local_affines_are_exact_for_an_affine_map(rng):
    """The regime-3 fit returns the true Jacobian where the map is affine."""
    x1 = rng.uniform(0, 500, (30, 2))
    M = np.array([[1.2, -0.3], [0.25, 0.8]])
    A = bench.local_affines(x1, x1 @ M.T + [5.0, -7.0])
    np.testing.assert_allclose(A, np.broadcast_to(M, (30, 2, 2)), atol=1e-12)
