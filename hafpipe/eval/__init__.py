"""Evaluations on real data sets with ground truth (``hafpipe eval …``).

Every evaluation has the same shape: ``evaluate(data, methods, config) ->
Result`` (a dataclass of everything measured), ``run(...)`` that evaluates
and writes ``<name>.md``/``.csv``/``.json`` through :mod:`hafpipe.report`,
a ``<name>_methods``/``<name>_segment`` module holding its method table and
the one function that turns a method name into an estimate, and a
``<name>_report`` module that formats the result. Data and ground truth
come from :mod:`hafpipe.datasets`; the click commands are in
:mod:`hafpipe.cli.eval`.

* :mod:`~hafpipe.eval.vgg` — Barath & Hajder, section 4.2, on calibrated
  Oxford VGG sequences (ground truth: :mod:`hafpipe.datasets.vgg_truth`);
* :mod:`~hafpipe.eval.homogr` — single-homography accuracy on the homogr
  pairs (:mod:`hafpipe.datasets.homogr`);
* :mod:`~hafpipe.eval.adelaide` — multi-plane segmentation on AdelaideRMF
  (:mod:`hafpipe.datasets.adelaide`);
* :mod:`~hafpipe.eval.planes` — the main job end to end: ``hafpipe run`` on
  every pair of a calibrated VGG sequence, its planes and normals against
  the planes of the 3D points (rules: :mod:`~hafpipe.eval.planes_match`);
* :mod:`~hafpipe.eval.pairs` — the pipeline's correspondences of an image
  pair (ASIFT matches and refined ACs), cached for reruns.
"""
