#!/usr/bin/env python
"""Time and accuracy of match-option variants on the demo pair, side by side.

Each variant is a source tree and a set of ``[match]`` options. The script
times what the match stage runs (``features.on_demand.match_on_demand`` of
``data_samples/corner_1.png``, ``corner_2.png``) in one child process per
variant and round, the variants interleaved in every round, and records the
wall and the CPU time (``time.process_time``: every thread of the child);
``--images A B`` times another pair instead. Then (the demo only, unless
``--no-accuracy``) it runs ``hafpipe run`` of the demo once per
variant and scores each plane found against ``data_samples/truth.json``: the
mean transfer error of each method's H against the true H over the pixels of
the true plane (``labels_1.png``), and the normal's angle to the true one.
Prints markdown tables (min and median over the rounds). This is how
docs/bench/speed.md, "Less work: the candidates", was measured.

Usage::

    .venv/bin/python scripts/match_options.py --rounds 3 \\
        --variant "old=/tmp/old-tree" --variant "defaults=." \\
        --variant "half=.:tilted_scale=0.5" --variant "checks8=.:flann_checks=8"

A variant is ``LABEL=TREE[:KEY=VALUE,KEY=VALUE…]`` (values parsed as JSON,
else kept as text); the tree is a folder holding a ``hafpipe`` package (a git
worktree of an older commit: ``git worktree add --detach DIR REF``).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "data_samples"

CHILD = r'''
import json, sys, time
from hafpipe.io.images import read_image
from hafpipe.features.on_demand import match_on_demand
im1 = read_image(sys.argv[1])[0]; im2 = read_image(sys.argv[2])[0]
cfg = json.loads(sys.argv[3])
t = time.perf_counter(); c = time.process_time()
m, rec = match_on_demand(im1, im2, cfg or None)
print(json.dumps(dict(wall=time.perf_counter() - t, cpu=time.process_time() - c, n=len(m))))
'''


def parse_variant(text: str):
    label, _, rest = text.partition("=")
    tree, _, opts = rest.partition(":")
    cfg = {}
    for item in filter(None, opts.split(",")):
        key, _, value = item.partition("=")
        try:
            cfg[key] = json.loads(value)
        except json.JSONDecodeError:
            cfg[key] = value
    return label, str(Path(tree).resolve()), cfg


def env_for(tree: str) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("HAFPIPE_")}
    env["PYTHONPATH"] = tree
    return env


def time_once(tree: str, cfg: dict, images) -> dict:
    p = subprocess.run([sys.executable, "-c", CHILD, *map(str, images), json.dumps(cfg)],
                       cwd=tree, env=env_for(tree), capture_output=True, text=True)
    if p.returncode:
        raise SystemExit(f"{tree}: {p.stderr.strip()[-400:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def score_run(out: Path) -> list[str]:
    import cv2
    import numpy as np

    truth = json.loads((SAMPLES / "truth.json").read_text())
    labels = cv2.imread(str(SAMPLES / "labels_1.png"), cv2.IMREAD_UNCHANGED)
    planes = {p["id"]: p for p in truth["planes"]}
    summary = json.loads((out / "summary.json").read_text())
    x1 = np.load(out / "matches.npz")["x1"]
    ij = np.round(x1).astype(int)
    ids = labels[np.clip(ij[:, 1], 0, labels.shape[0] - 1),
                 np.clip(ij[:, 0], 0, labels.shape[1] - 1)]

    def apply(H, x):
        y = np.c_[x, np.ones(len(x))] @ np.asarray(H, float).T
        return y[:, :2] / y[:, 2:]

    rows = []
    for p in summary["planes"]:
        vals, counts = np.unique(ids[np.asarray(p["inliers"])], return_counts=True)
        tid = int(vals[counts.argmax()])
        if tid not in planes:
            rows.append(f"plane {p['id']}: on the background")
            continue
        r, c = np.nonzero(labels[::4, ::4] == tid)
        region = np.c_[c * 4, r * 4].astype(float)
        Ht = planes[tid]["H"]
        errs = {k: float(np.mean(np.linalg.norm(apply(H, region) - apply(Ht, region), axis=1)))
                for k, H in p["H"].items() if H is not None}
        normal = ""
        if p.get("normal") is not None:   # (a plane without a normal: H errors only)
            n = np.asarray(p["normal"])
            angle = np.degrees(np.arccos(min(1.0, abs(float(n @ np.asarray(
                planes[tid]["normal"]))))))
            normal = f"; normal ({p.get('normal_method')}) {angle:.3f}°"
        rows.append(f"true plane {tid}: {len(p['inliers'])} inliers; H error (px) "
                    + ", ".join(f"{k} {v:.3f}" for k, v in errs.items()) + normal)
    return [f"{summary['n_matches']} matches, {summary['n_planes']} planes"] + rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--variant", action="append", required=True,
                    help="LABEL=TREE[:KEY=VALUE,…] (repeatable)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--no-accuracy", action="store_true")
    ap.add_argument("--images", nargs=2, metavar=("IMAGE1", "IMAGE2"),
                    help="time these instead of the demo (no accuracy then)")
    args = ap.parse_args(argv)
    variants = [parse_variant(v) for v in args.variant]
    res = {label: [] for label, _, _ in variants}
    images = ([Path(p).resolve() for p in args.images] if args.images
              else [SAMPLES / "corner_1.png", SAMPLES / "corner_2.png"])
    for r in range(args.rounds):
        for label, tree, cfg in variants:
            d = time_once(tree, cfg, images)
            res[label].append(d)
            print(f"round {r + 1} {label}: wall {d['wall']:.2f} s, CPU {d['cpu']:.2f} s, "
                  f"{d['n']} matches, load {os.getloadavg()[0]:.1f}", flush=True)
    base = statistics.median(d["cpu"] for d in res[variants[0][0]])
    print(f"\n| variant | matches | wall min (s) | wall median (s) | CPU min (s) | "
          f"CPU median (s) | CPU / {variants[0][0]} |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for label, _, _ in variants:
        w = [d["wall"] for d in res[label]]
        c = [d["cpu"] for d in res[label]]
        print(f"| {label} | {res[label][0]['n']} | {min(w):.2f} | {statistics.median(w):.2f} "
              f"| {min(c):.2f} | {statistics.median(c):.2f} | {statistics.median(c) / base:.2f} |")
    if args.no_accuracy or args.images:
        return
    work = Path(tempfile.mkdtemp(prefix="hafpipe-match-options-"))
    for label, tree, cfg in variants:
        out = work / label.replace("/", "_")
        sets = [a for k, v in cfg.items() for a in ("--set", f"match.{k}={json.dumps(v)}")]
        p = subprocess.run([sys.executable, "-m", "hafpipe", "-q", "run",
                            str(SAMPLES / "corner_1.png"), str(SAMPLES / "corner_2.png"),
                            "--cameras", str(SAMPLES / "corner_1.P"), str(SAMPLES / "corner_2.P"),
                            "--out", str(out), *sets], cwd=tree, env=env_for(tree),
                           capture_output=True, text=True)
        if p.returncode:
            print(f"\n{label}: hafpipe run failed: {p.stderr.strip()[-300:]}")
            continue
        print(f"\n{label}: " + "\n    ".join(score_run(out)))


if __name__ == "__main__":
    main()
