"""Synthetic scenes with exact ground truth.

:mod:`~hafpipe.synthetic.planes`
    random calibrated two-view plane scenes (the paper's section 4.1):
    points, exact affines as the Jacobian of H, F — for solver tests and
    benchmarks (re-exported here).
:mod:`~hafpipe.synthetic.rendered`
    the ray-cast building-corner stereo pair of ``data_samples/`` (imported
    on demand: ``from hafpipe.synthetic import rendered``).
"""
from .planes import (PlaneScene, default_intrinsics, look_at, perturb_affines, project,
                     random_plane_scene)

__all__ = ["PlaneScene", "default_intrinsics", "look_at", "perturb_affines", "project",
           "random_plane_scene"]
