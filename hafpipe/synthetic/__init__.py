"""Synthetic scenes with exact ground truth.

:mod:`~hafpipe.synthetic.model`
    the camera and plane model both generators share: ``look_at``,
    intrinsics, projection, relative pose, a world plane in camera-1
    coordinates (re-exported here; the projection matrix ``K [R | t]`` is
    :func:`hafpipe.io.cameras.projection_matrix`).
:mod:`~hafpipe.synthetic.planes`
    random calibrated two-view plane scenes (the paper's section 4.1):
    points, exact affines as the Jacobian of H, F — for solver tests and
    benchmarks (re-exported here).
:mod:`~hafpipe.synthetic.rendered`
    the ray-cast building-corner stereo pair of ``data_samples/`` (imported
    on demand: ``from hafpipe.synthetic import rendered``), built from
    :mod:`.corner` (scene geometry), :mod:`.raycast` and :mod:`.textures`.
"""
from .model import default_intrinsics, intrinsics, look_at, plane_in_camera, project, two_view_pose
from .planes import PlaneScene, perturb_affines, random_plane_scene

__all__ = ["PlaneScene", "default_intrinsics", "intrinsics", "look_at", "perturb_affines",
           "plane_in_camera", "project", "random_plane_scene", "two_view_pose"]
