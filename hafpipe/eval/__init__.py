"""Evaluations on real data sets with ground truth (``hafpipe eval …``).

* :mod:`hafpipe.eval.vgg` — Barath & Hajder, section 4.2, on calibrated
  Oxford VGG multi-view sequences (ground-truth planes from the 3D points);
* :mod:`hafpipe.report` — the shared writer of the markdown, CSV and
  JSON outputs of every evaluation.
"""
