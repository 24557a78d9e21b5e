"""The shared CSV writer (hafpipe.report.csv_text) in the benchmarks' settings."""
import math

import numpy as np
import pytest

from hafpipe import report
from hafpipe.bench import affine_speed, normals_report, robustness, synthetic


def test_csv_text_default_is_the_evaluations_format():
    text = report.csv_text([{"a": 1, "b": math.nan}, {"a": 0.1 + 0.2, "c": 'x,"y"'}])
    assert text == 'a,b,c\n1,,\n0.30000000000000004,,"x,""y"""\n'


def test_csv_text_options():
    rows = [(1.0, math.inf, None, "p,q"), (2.5, math.nan, np.float32(0.5), "r")]
    text = report.csv_text(rows, ("x", "y", "z", "w"), float_format="{:.2f}",
                           formats={"x": "{:g}"}, nan="NaN", inf="INF",
                           float_types=(float, np.floating), quote=False, comma=";",
                           lineterminator="\r\n")
    assert text == "x,y,z,w\r\n1,INF,,p;q\r\n2.5,NaN,0.50,r\r\n"
    with pytest.raises(ValueError):
        report.csv_text([{"a": 1, "b": 2}], ("a",))


def test_benchmark_writers():
    assert synthetic.csv_text([(1, 0.5, 3, "HA", math.inf), (2, 1.0, 4, "HAF", 1 / 3)]) == (
        "regime,sigma,plane,method,error_px\n1,0.5,3,HA,nan\n2,1,4,HAF,0.333333333\n")
    rec = dict(ratio=0.5, seed=0, method="HA-RSC", found=True, error=0.1481239, failed=False,
               iterations=None, n_inliers=435, ms=12.80812)
    assert robustness.csv_text([rec]).splitlines()[1] == "0.5,0,HA-RSC,1,0.148124,0,,435,12.808"
    assert affine_speed._csv([{"a": 1.5, "b": math.nan}]) == "a,b\r\n1.5,nan\r\n"
    assert affine_speed._csv([]) == ""
    assert normals_report.csv_text([("d", "r", "a, b", "q", "", math.inf)]).splitlines()[1] \
        == "d,r,a; b,q,,"
    assert normals_report.fmt("not found") == "not found" and normals_report.fmt(math.inf) == "—"
    assert report.fmt(math.inf) == "∞" and report.fmt(2.0, 1, inf="—") == "2.0"
    with pytest.raises(ValueError):
        report.fmt("text")
