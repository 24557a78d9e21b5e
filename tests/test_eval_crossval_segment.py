"""``hafpipe eval crossval`` on segmentation data: the choices on a known
error table, the option checks, and a run through the CLI on an AdelaideRMF
layout written by the test."""
from __future__ import annotations

import json

import numpy as np
import pytest

from hafpipe.cli import main as hafpipe_main
from hafpipe.errors import InputError
from hafpipe.eval import crossval_segment as cs

from test_eval_adelaide_homogr import _write_adelaide


def _result(errors, values=(0.0, 0.1), default=0.0):
    res = cs.SegmentCrossvalResult(command="", option="segment.spatial_weight",
                                   values=list(values), default=default,
                                   datasets={"A": "adelaide", "V": "planes"}, seeds=1)
    res.errors = errors
    return res


def test_choices_on_a_known_table():
    # A: 0.1 better on a and b, worse on c; V: 0.1 better.
    errors = {"0.0": {"A": {"a": 4.0, "b": 4.0, "c": 1.0}, "V": {"p": 3.0, "q": 1.0}},
              "0.1": {"A": {"a": 2.0, "b": 2.0, "c": 5.0}, "V": {"p": 1.0, "q": 1.0}}}
    s = cs.summary(_result(errors))
    a = s["A"]
    assert a["mean"] == {"0.0": pytest.approx(3.0), "0.1": pytest.approx(3.0)}
    assert a["in_sample"]["chosen"] == 0.0                 # a tie: the first value
    # leave a out: 0.0 → (4+1)/2 = 2.5, 0.1 → 3.5 → 0.0, a's error 4.0;
    # leave b out: the same → 4.0; leave c out: 0.0 → 4.0, 0.1 → 2.0 → 0.1, c's 5.0
    loo = a["leave_one_out"]
    assert loo["chosen"] == {"a": 0.0, "b": 0.0, "c": 0.1}
    assert loo["mean"] == pytest.approx((4 + 4 + 5) / 3) and loo["worst"] == 5.0
    assert a["leave_one_dataset_out"]["chosen"] == 0.1     # chosen on V
    assert s["V"]["leave_one_dataset_out"]["chosen"] == 0.0    # chosen on A (tie → first)
    assert s["V"]["in_sample"] == {"chosen": 0.1, "mean": 1.0, "worst": 1.0}


def test_options_are_checked():
    with pytest.raises(InputError, match="segment"):
        cs.evaluate("estimate.threshold", [1.0, 2.0], {"x": ("adelaide", "nowhere")})
    with pytest.raises(InputError, match="two different"):
        cs.evaluate("segment.spatial_weight", [0.1, 0.1], {"x": ("adelaide", "nowhere")})
    with pytest.raises(InputError, match="not a setting of eval adelaide"):
        cs.evaluate("segment.use_fundamental_inliers", [True, False],
                    {"x": ("adelaide", "nowhere")})


def test_cli_on_a_written_adelaide_layout(tmp_path, capsys):
    rng = np.random.default_rng(3)
    data = tmp_path / "adel"
    for name in ("one", "two"):
        _write_adelaide(data, name, rng)
    out = tmp_path / "out"
    hafpipe_main(["eval", "crossval", "--option", "segment.spatial_weight",
                  "--values", "0,0.06", "--adelaide", str(data), "--seeds", "1",
                  "--out", str(out)])
    doc = json.loads((out / "crossval-segment.spatial_weight.json").read_text())
    s = doc["summary"]["adel"]
    assert set(doc["per_item"]["0.0"]["adel"]) == {"one", "two"}
    # two clean planes of separate regions: both values segment them well
    assert s["leave_one_out"]["worst"] < 10.0
    assert "Leave one item out" in (out / "crossval-segment.spatial_weight.md").read_text()
