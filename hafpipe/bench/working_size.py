"""``hafpipe bench working-size`` — what the working size costs and buys.

ASIFT matching alone (:func:`hafpipe.features.asift.match`, default options
but ``max_image_side``) of large pairs at several working sizes, each in its
own child process: wall time, peak resident memory (the child's ``VmHWM``,
:mod:`.peak`; the figures in docs/bench/working_size.md were taken with
``os.wait4``'s ``ru_maxrss``, which is at least the parent's resident size —
here far below them), matches,
the matches within 3 working pixels of the true homography ("correct"),
their median error, and the accuracy of a homography fitted to each true
plane's correct matches (OpenCV USAC_MAGSAC), as the mean transfer distance
to the true H over a 20×20 grid of the image, in original pixels.

Pairs: the bundled sample resized to 24 MP (three true planes, see
:mod:`.scale_inputs`) and, when ``../shared/data`` holds them, the homogr
pairs whose images are 1712 px long (Boston, BruggeSquare, CapitalRegion:
one annotated plane each; 0 = matched at full size).
"""
from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from ..report import fmt, host_summary, load_summary, markdown_table, run_header, write_report
from .common import DATA_ROOT
from .scale import _env, run_child
from .scale_inputs import SAMPLE_DIR, resample_matrix, write_scaled_sample

DEFAULT_SIDES = (1000, 1400, 1800, 2000)
HOMOGR_PAIRS = ("Boston", "BruggeSquare")


def _truth(kind: str, path: str, shape):
    """(image1, image2, [true H in the original pixels])."""
    if kind == "homogr":
        from ..datasets.homogr import find_pairs, read_truth

        root = Path(path)
        pair = next(p for p in find_pairs(root.parent) if p.name == root.name)
        return pair.image_a, pair.image_b, [read_truth(pair).H_ab]
    truth = json.loads((SAMPLE_DIR / "truth.json").read_text())
    w0, h0 = truth["image_size"]
    T = resample_matrix(shape[1] / w0, shape[0] / h0)
    return (Path(path) / "corner_1.png", Path(path) / "corner_2.png",
            [T @ np.asarray(p["H"]) @ np.linalg.inv(T) for p in truth["planes"]])


def measure_one(kind: str, path: str, side: int) -> dict:
    """Match one pair at one working size (in this process); the figures as a dict."""
    import cv2

    from ..features import asift
    from ..features.asift import working_scale
    from ..geometry import apply_homography
    from ..io.images import read_grey

    image1, image2, _ = _truth(kind, path, (1, 1))
    g1, g2 = read_grey(image1), read_grey(image2)
    h, w = g1.shape
    Hs = _truth(kind, path, g1.shape)[2]
    t0 = time.perf_counter()
    m = asift.match(g1, g2, dict(max_image_side=int(side)))
    seconds = time.perf_counter() - t0
    factor = max(1.0, max(h, w) / max(working_scale(g1.shape, int(side))[0]))
    errs = np.stack([np.linalg.norm(apply_homography(H, m.x1) - m.x2, axis=1) for H in Hs]) \
        if len(m) else np.zeros((len(Hs), 0))
    err, plane = errs.min(axis=0), errs.argmin(axis=0)
    thr = 3.0 * factor
    ok = err < thr
    xs, ys = np.meshgrid(np.linspace(0, w - 1, 20), np.linspace(0, h - 1, 20))
    grid = np.stack([xs.ravel(), ys.ravel()], axis=1)
    h_err = []
    for k, H in enumerate(Hs):
        sel = ok & (plane == k)
        He = None
        if sel.sum() >= 8:
            He, _ = cv2.findHomography(m.x1[sel], m.x2[sel], cv2.USAC_MAGSAC, thr)
        h_err.append(float(np.mean(np.linalg.norm(apply_homography(He, grid)
                                                  - apply_homography(H, grid), axis=1)))
                     if He is not None else math.nan)
    return {"pair": Path(path).name if kind == "homogr" else "sample 24 MP", "kind": kind,
            "side": int(side), "width": w, "height": h, "seconds": seconds,
            "matches": len(m), "correct": int(ok.sum()),
            "median_error_px": float(np.median(err[ok])) if ok.any() else math.nan,
            "h_error_px": h_err}


def run(out_dir, work_dir, sides=DEFAULT_SIDES, data_root=DATA_ROOT,
        command: str = "hafpipe bench working-size", log=None) -> Path:
    """Measure every pair at every working size; write ``working_size.{md,csv,json}``.

    Returns
    -------
    Path of ``working_size.md``.
    """
    log = log or (lambda m: None)
    sample = write_scaled_sample(Path(work_dir) / "inputs_24mp", 24.0)
    pairs = [("sample", str(sample.image1.parent))]
    for name in HOMOGR_PAIRS:
        if (Path(data_root) / "homogr" / name).is_dir():
            pairs.append(("homogr", str(Path(data_root) / "homogr" / name)))
    rows = []
    for kind, path in pairs:
        for side in (*sides, 0) if kind == "homogr" else sides:
            r = run_child([sys.executable, "-m", "hafpipe.bench.working_size", kind, path,
                           str(side)], env=_env(), capture=True)
            if r.returncode != 0:
                log(f"working-size: {path} {side}: failed: {r.stderr.strip()[-300:]}")
                continue
            row = json.loads(r.stdout.strip().splitlines()[-1])
            row["peak_rss_bytes"] = r.peak_rss
            rows.append(row)
            log(f"working-size: {row['pair']} at {side or 'full'}: {row['seconds']:.1f} s, "
                f"{r.peak_rss / 1e9:.2f} GB, {row['matches']} matches")
    table = [[r["pair"], f"{r['width']}×{r['height']}", r["side"] or "full",
              fmt(r["seconds"], 1), f"{r['peak_rss_bytes'] / 1e9:.2f}", r["matches"],
              r["correct"], fmt(r["median_error_px"], 2),
              ", ".join(fmt(e, 2) for e in r["h_error_px"])] for r in rows]
    md = "\n".join([
        "# Working size: ASIFT matching of large pairs against `match.max_image_side`", "",
        run_header(command), f"Machine: {host_summary()}; {load_summary()}.", "",
        "ASIFT matching alone, each size in its own process (time and peak RSS include "
        "reading both images at full size). Correct: within 3 working pixels of the true H "
        "(of the nearest true plane). H error: a homography fitted (USAC_MAGSAC) to each "
        "true plane's correct matches against the true H, mean transfer distance over a "
        "20×20 grid of the whole image, original pixels. The sample at 24 MP is the "
        "640×480 sample upsampled 8.8×: above ~1200 px it has no detail the smaller "
        "working sizes lack.", "",
        markdown_table(["pair", "image", "working side", "seconds", "peak RSS (GB)",
                        "matches", "correct", "median error (px)", "H error (px, per plane)"],
                       table)]) + "\n"
    csv_rows = [{k: (v if not isinstance(v, list) else ";".join(f"{e:.4g}" for e in v))
                 for k, v in r.items()} for r in rows]
    return write_report(out_dir, "working_size", md, csv_rows,
                        {"command": command, "machine": host_summary(), "rows": rows})["md"]


if __name__ == "__main__":     # one measurement, in a child process of run()
    print(json.dumps(measure_one(sys.argv[1], sys.argv[2], int(sys.argv[3]))))
