"""``hafpipe run``: every stage in order, then ``summary.json``."""
from __future__ import annotations

import logging
import time
from pathlib import Path

from ..io import schema
from ..pipeline import STAGES, Workspace

log = logging.getLogger(__name__)


def stage_module(name: str):
    import importlib

    return importlib.import_module(f"hafpipe.stages.{name}")


def run_pipeline(image1, image2, out_dir, cfg: dict, cameras=None, matches_file=None,
                 overwrite=False, stages=STAGES, progress=None) -> Path:
    """Run ``stages`` (all by default) on an image pair into ``out_dir``.

    Stages whose outputs are up to date are skipped unless ``overwrite``.
    Returns the path of ``summary.json``.
    """
    from . import fundamental, match, summary

    ws = Workspace(Path(out_dir))
    ws.ensure()
    match.record_inputs(ws, image1, image2, cameras, matches_file)
    save_config(ws, cfg)
    wall = {}
    for name in stages:
        # The fundamental stage decides (and stores) whether the run is calibrated.
        if name == "normals" and not bool(fundamental.load(ws)["calibrated"]):
            log.info("normals: skipped (uncalibrated: give --cameras or [cameras] K1)")
            continue
        if progress:
            progress(name)
        t0 = time.perf_counter()
        mod = stage_module(name)
        kwargs = {"progress": progress} if name in ("match", "segment") else {}
        mod.run(cfg, ws, overwrite=overwrite, **kwargs)
        wall[name] = time.perf_counter() - t0
    return summary.write(ws, cfg, wall)


def save_config(ws: Workspace, cfg: dict):
    """The resolved configuration, beside the outputs."""
    schema.save_json(ws.root / "config.resolved.json", "hafpipe.config", 1, {"config": cfg})
