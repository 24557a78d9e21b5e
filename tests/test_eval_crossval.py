"""``hafpipe eval crossval``: the three choices (in-sample, leave one data
set out, leave one pair out) on hand-made error tables whose answers are
known, value parsing and validation, and a tiny run through the CLI on a
homogr pair and an Oxford sequence written by the test."""
from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from hafpipe.cli import main as hafpipe_main
from hafpipe.errors import InputError
from hafpipe.eval import crossval


def _result(errors, values=(1.0, 2.0), default=2.0):
    """A CrossvalResult of one method ``m`` with ``errors[value][dataset][pair]``."""
    res = crossval.CrossvalResult(command="", option="estimate.threshold", values=list(values),
                                  default=default, methods=["m"],
                                  datasets={ds: "homogr" for ds in errors[str(values[0])]},
                                  seeds=1)
    res.errors = {"m": errors}
    return res


def test_choices_on_a_known_table():
    # X prefers 1.0 (0.5 vs 1.0), Y prefers 2.0 (1.0 vs 3.0); overall means
    # 1.0: (0.5 + 3.0)/2 = 1.75, 2.0: (1.0 + 1.0)/2 = 1.0 → in-sample 2.0.
    errors = {"1.0": {"X": {"a": 0.4, "b": 0.6}, "Y": {"c": 3.0}},
              "2.0": {"X": {"a": 1.0, "b": 1.0}, "Y": {"c": 1.0}}}
    s = crossval.summary(_result(errors))["m"]
    assert s["in_sample"] == {"chosen": 2.0, "error_px": pytest.approx(1.0)}
    lodo = s["leave_one_dataset_out"]
    # held-out X: chosen on Y → 2.0, X's error 1.0; the oracle on X is 1.0 (0.5)
    assert lodo["X"]["chosen"] == 2.0 and lodo["X"]["error_px"] == pytest.approx(1.0)
    assert lodo["X"]["oracle"] == 1.0 and lodo["X"]["oracle_error_px"] == pytest.approx(0.5)
    # held-out Y: chosen on X → 1.0, Y's error 3.0
    assert lodo["Y"]["chosen"] == 1.0 and lodo["Y"]["error_px"] == pytest.approx(3.0)
    assert lodo["Y"]["default_error_px"] == pytest.approx(1.0)
    # leave one pair out: without a: X mean 0.6 / 1.0 → 1.0: (0.6+3)/2=1.8, 2.0: 1.0 → 2.0;
    # without c: Y has no pair → X alone → 1.0 (0.5 < 1.0), c's error 3.0.
    loo = s["leave_one_pair_out"]
    assert loo["chosen"] == {"X/a": 2.0, "X/b": 2.0, "Y/c": 1.0}
    assert loo["error_px"] == pytest.approx(((1.0 + 1.0) / 2 + 3.0) / 2)


def test_a_failing_value_is_never_chosen():
    errors = {"1.0": {"X": {"a": 0.1, "b": math.inf}}, "2.0": {"X": {"a": 0.9, "b": 0.9}}}
    s = crossval.summary(_result(errors))["m"]
    assert s["in_sample"]["chosen"] == 2.0
    assert s["leave_one_pair_out"]["chosen"]["X/a"] == 2.0       # b fails at 1.0
    assert s["leave_one_pair_out"]["chosen"]["X/b"] == 1.0       # chosen on a alone
    assert s["leave_one_pair_out"]["error_px"] == math.inf       # … and fails on b


def test_value_parsing_and_validation():
    assert crossval.parse_values("estimate.magsac_cutoff", "2, 3.5,8") == [2.0, 3.5, 8.0]
    assert crossval.parse_values("estimate.scoring", 'msac,"magsac"') == ["msac", "magsac"]
    with pytest.raises(InputError, match="SECTION.KEY"):
        crossval.parse_values("threshold", "1,2")
    with pytest.raises(InputError, match="unknown option"):
        crossval.parse_values("estimate.nope", "1,2")
    with pytest.raises(InputError, match="at least two different values"):
        crossval.evaluate("estimate.threshold", [2.0, 2.0], {"x": ("homogr", "x")}, ["dlt"])
    with pytest.raises(InputError, match="estimate.scoring"):       # checked before any work
        crossval.evaluate("estimate.scoring", ["msac", "lmeds"], {"x": ("homogr", "x")},
                          ["dlt"])
    with pytest.raises(InputError, match="at least one data set"):
        crossval.evaluate("estimate.threshold", [1.0, 2.0], {}, ["dlt"])


def _texture(rng, w=320, h=240):
    img = cv2.GaussianBlur(rng.uniform(0, 255, (h, w)).astype(np.float32), (0, 0), 2.0)
    return ((img - img.min()) / (img.max() - img.min()) * 255).astype(np.uint8)


@pytest.mark.slow
def test_cli_run_on_written_layouts(tmp_path):
    rng = np.random.default_rng(11)
    H = np.array([[1.02, 0.03, -6.0], [-0.02, 0.99, 4.0], [2e-5, -1e-5, 1.0]])
    hg = tmp_path / "hg" / "tex"
    hg.mkdir(parents=True)
    ga = _texture(rng)
    cv2.imwrite(str(hg / "texA.png"), ga)
    cv2.imwrite(str(hg / "texB.png"), cv2.warpPerspective(ga, H, (320, 240)))
    Hi = np.linalg.inv(H)
    np.savetxt(hg / "tex_model.txt", Hi / Hi[2, 2])            # B → A, as the authors'
    ox = tmp_path / "seq"
    ox.mkdir()
    g1 = _texture(rng)
    cv2.imwrite(str(ox / "img1.png"), g1)
    cv2.imwrite(str(ox / "img2.png"), cv2.warpPerspective(g1, H, (320, 240)))
    np.savetxt(ox / "H1to2p", H)
    out = tmp_path / "out"
    hafpipe_main(["eval", "crossval", "--option", "estimate.threshold", "--values", "1.5,2",
                  "--homogr", str(tmp_path / "hg"), "--oxford", str(ox), "--methods",
                  "dlt,opencv", "--seeds", "1", "--out", str(out)])
    doc = json.loads((out / "crossval-estimate.threshold.json").read_text())
    assert doc["values"] == [1.5, 2.0] and doc["datasets"] == {"hg": "homogr", "seq": "oxford"}
    for m in ("dlt", "opencv"):
        s = doc["summary"][m]
        assert s["in_sample"]["chosen"] in (1.5, 2.0)
        assert s["in_sample"]["error_px"] < 1.0          # exact warps: sub-pixel everywhere
        assert set(s["leave_one_dataset_out"]) == {"hg", "seq"}
        assert set(s["leave_one_pair_out"]["chosen"]) == {"hg/tex", "seq/seq 1-2"}
        assert s["leave_one_pair_out"]["error_px"] < 1.0
    assert (out / "cache" / "homogr" / "tex.matches.npz").is_file()
    assert (out / "cache" / "oxford" / "seq_1-2.matches.npz").is_file()
    md = (out / "crossval-estimate.threshold.md").read_text()
    assert "# Cross-validation of `estimate.threshold`" in md and "Leave one pair out" in md
