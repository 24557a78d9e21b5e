"""Rendering of synthetic scenes with exact ground truth.

:mod:`hafpipe.render.scene` — the calibrated building-corner stereo pair of
``data_samples/`` (two walls and the ground, ray-cast with anti-aliasing):
``corner_scene()``, ``render_view()``, ``scene_truth()``, ``write_scene()``.
Imported on demand (``from hafpipe.render import scene``) so that importing
the package stays light.
"""
