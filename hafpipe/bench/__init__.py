"""Benchmarks: synthetic accuracy (paper 4.1), robustness, AC sources, normals and speed.

Each benchmark is a library function that measures and returns a result
(``run_benchmark`` / ``evaluate``) and a ``run`` that writes its CSV and
markdown through :mod:`hafpipe.report`; the ``hafpipe bench …`` commands in
:mod:`hafpipe.cli.bench` only parse options. Methods come from the method
registry (:mod:`hafpipe.methods`), data sets from :mod:`hafpipe.datasets`.

* :mod:`.synthetic` — planes of random cameras, three affine regimes
  (Figs. 2–3); figures by :mod:`.plots`.
* :mod:`.robustness` — RANSAC of every method against the outlier ratio.
* :mod:`.affine` — AC sources against the true Jacobian and their effect on
  H: data sets in :mod:`.affine_pairs`, one pair's measurements in
  :mod:`.affine_measure`, the report in :mod:`.affine_report`.
* :mod:`.normals` — normals and RHE on real pipeline runs: geometry in
  :mod:`.normals_geometry`, runs and measurements in :mod:`.normals_runs`,
  the report in :mod:`.normals_report`.
* :mod:`.rhe_speed`, :mod:`.affine_speed` — timings (and accuracy) of RHE
  and of AC refinement; :mod:`.common` — timing, a test texture, paths.
"""
