#!/usr/bin/env python
"""Regenerate the bundled synthetic sample data in ``data_samples/``.

Renders the building-corner stereo pair of :func:`hafpipe.synthetic.corner.corner_scene`
(two textured walls at 90° and the textured ground, two calibrated 640×480
views) and writes::

    corner_1.png corner_2.png   colour images
    corner_1.P   corner_2.P     3×4 cameras (camera-1 coordinates)
    labels_1.png labels_2.png   plane id per pixel (255 = sky)
    truth.json                  K1, K2, R, t, planes (n, d, H), …

The output is deterministic: running the script twice gives byte-identical
files (with the pinned ``requirements.lock``). See ``docs/data_samples.md``.

Usage::

    .venv/bin/python scripts/make_data_samples.py            # write data_samples/
    .venv/bin/python scripts/make_data_samples.py --out DIR  # somewhere else
    .venv/bin/python scripts/make_data_samples.py --check    # compare, write nothing

``--check`` renders into a temporary folder and exits with status 1 if any
file differs from the one in ``--out`` (e.g. after a change of the renderer
or of a dependency).
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "data_samples",
                        help="output folder (default: data_samples/ of the repository)")
    parser.add_argument("--check", action="store_true",
                        help="render into a temporary folder and compare with --out")
    args = parser.parse_args(argv)

    from hafpipe.errors import HafpipeError
    from hafpipe.synthetic.rendered import write_scene

    start = time.perf_counter()
    try:
        if args.check:
            with tempfile.TemporaryDirectory() as tmp:
                written = write_scene(tmp)
                differ = [p.name for p in written
                          if not (args.out / p.name).is_file()
                          or (args.out / p.name).read_bytes() != p.read_bytes()]
            if differ:
                print(f"differ from {args.out}: {', '.join(differ)}", file=sys.stderr)
                return 1
            print(f"{len(written)} files identical to {args.out} "
                  f"({time.perf_counter() - start:.1f} s)")
            return 0
        args.out.mkdir(parents=True, exist_ok=True)
        written = write_scene(args.out)
    except HafpipeError as exc:
        print(f"make_data_samples: error: {exc}", file=sys.stderr)
        return 2
    total = 0
    for p in written:
        size = p.stat().st_size
        total += size
        print(f"{p.relative_to(args.out.parent) if p.is_relative_to(args.out.parent) else p}"
              f"  {size / 1024:8.1f} KiB")
    print(f"total {total / 1024:.1f} KiB in {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
