"""The built-in registry entries (registered on import of :mod:`hafpipe.methods`).

The order here is the order of ``hafpipe estimate --help``.
"""
from __future__ import annotations

from .registry import AC_SOURCES, Method, register
from .rhe_entries import rhe_estimator
from .ransac_entries import opencv_estimator, opencv_fit, ransac_estimator

_POINTS = frozenset({"points"})

BUILTIN = (
    Method("opencv", "cv2.findHomography(…, RANSAC) (4-point, LM-refined)",
           opencv_estimator("RANSAC"), _POINTS, sample_size=4, one_shot=opencv_fit),
    Method("magsac", "cv2.findHomography(…, USAC_MAGSAC)",
           opencv_estimator("USAC_MAGSAC"), _POINTS, sample_size=4, one_shot=opencv_fit),
    Method("dlt", "hafpipe RANSAC with the normalized DLT (4 points)",
           ransac_estimator("dlt", False, False), _POINTS, sample_size=4, solver="dlt"),
    Method("3pt", "hafpipe RANSAC with 3PT (3 points + F)",
           ransac_estimator("3pt", False, True), frozenset({"points", "F"}), sample_size=3,
           solver="3pt"),
    Method("ha", "hafpipe RANSAC with HA (2 ACs)",
           ransac_estimator("ha", True, False), frozenset({"points", "acs"}), sample_size=2,
           sources=AC_SOURCES, solver="ha"),
    Method("haf", "hafpipe RANSAC with HAF (1 AC + F)",
           ransac_estimator("haf", True, True), frozenset({"points", "acs", "F"}),
           sample_size=1, sources=AC_SOURCES, solver="haf"),
    Method("rhe", "RHE on the plane's Delaunay edges (calibrated): the candidate plane with "
           "the best NCC over the whole plane",
           rhe_estimator("ncc"), frozenset({"points", "calibration", "images"}),
           aliases=("rhe-ncc",)),
    Method("rhe-min", "RHE: the edge with the lowest RMS on the plane's points (RHE MIN)",
           rhe_estimator("rms"), frozenset({"points", "calibration", "images"})),
)

for _m in BUILTIN:
    register(_m)
