"""Benchmarks: synthetic accuracy (paper 4.1), robustness, AC sources, normals and speed.

Unlike the evaluations (:mod:`hafpipe.eval`), the benchmarks have no common
signature: each has a library function that measures and returns a result
dataclass, and a function that also writes its CSV and markdown through
:mod:`hafpipe.report`; the ``hafpipe bench …`` commands in
:mod:`hafpipe.cli.bench` only parse options. Methods come from the method
registry (:mod:`hafpipe.methods`), data sets from :mod:`hafpipe.datasets`.

=============  ===============================================  ==========================
benchmark      measures                                          writes
=============  ===============================================  ==========================
synthetic      ``run_benchmark(planes, sigmas, …, methods)``     ``run(out_dir, …) -> Path``
               ``-> SyntheticResult``
robustness     ``run_benchmark(seeds, ratios, …, methods)``      ``run(out_dir, …) -> Path``
               ``-> RobustnessResult``
affine         ``evaluate(pairs, cfg, cache_dir, …, methods)``   ``run_bench(datasets,
               ``-> AffineResult`` (pairs from                   out_dir, …) -> (pairs, md,
               :func:`.affine_pairs.load_pairs`)                 csv)``
normals        ``evaluate(cfg, variant_cfg, work, data_root,     ``run(out_dir, preset, …)
               pairs, …) -> NormalsResult`` (runs the            -> Path``
               pipeline into ``work``)
rhe_speed      —                                                 ``run(out_dir, **options)
                                                                 -> (RHESpeed, md)``
affine_speed   —                                                 ``run(out_dir, …) -> md``
scale          ``measure(work_dir, sizes, modes, …)``            ``run(out_dir, work_dir,
               ``-> list[ScaleRow]`` (child ``hafpipe run``)     …) -> Path``
working_size   ``measure_one(kind, path, side) -> dict``         ``run(out_dir, work_dir,
               (in a child process)                              …) -> Path``
uncertainty    ``run_synthetic(scenes, draws, sigmas, …)``       ``run(out_dir, …) -> Path``
               ``-> UncertaintyResult``; ``run_real(…)``
               (Model House planes)
sample_noise   ``evaluate(levels, runs_dir, …)``                 ``run(out_dir, levels, …)
               ``-> NoiseResult`` (runs the pipeline)            -> dict``
speed_         ``measure(old_ref, runs, match_rounds)``          ``run(out_dir, old_ref, …)
pipeline       ``-> SpeedResult`` (child ``hafpipe run``)        -> dict``
stage_         ``measure(work_dir, sizes) -> list[ScalingRow]``  ``run(out_dir, work_dir,
scaling        (runs the pipeline on synthetic matches)          …) -> dict``
=============  ===============================================  ==========================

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
* :mod:`.scale` — peak memory and time of ``hafpipe run`` against image
  size (the sample resized by :mod:`.scale_inputs`), agreement with the 1 MP
  run; :mod:`.working_size` — ASIFT's cost and accuracy against
  ``match.max_image_side``.
* :mod:`.uncertainty` — the predicted covariance of H and of the normal
  against the spread of repeated synthetic draws (coverage of 1σ / 2σ), and
  against the error over the ground truth's floor on real planes
  (:mod:`.uncertainty_real`).
* :mod:`.sample_noise` — the main job on the rendered sample with image
  noise added: planes found, normal and H errors against the exact truth.
* :mod:`.speed_pipeline` — ``hafpipe run`` on the demo, an older commit
  against this tree, interleaved (min, median), and the match stage against
  OpenCV's own ASIFT + FLANN (``hafpipe bench speed``).
* :mod:`.stage_scaling` — the segment, affine, estimate and normals stages'
  time against the number of matches, 1 000–100 000, on synthetic sets
  (``hafpipe bench stage-scaling``, a log–log plot).
"""
