"""The staged pipeline: the stage list, the run folder and the runner.

A run folder ``DIR`` holds one file (or a small set) per stage, named for how
far the data has come::

    inputs.json        what the run is about (images, cameras, matches file)
    config.resolved.json
    matches.npz        match         putative correspondences (+ ASIFT affines)
    fundamental.npz    fundamental   F and its inlier mask (+ calibration)
    planes.npz         segment       plane label of every match
    affines.npz        affine        affine correspondences per source
    estimates.json     estimate      H of every plane by every method
    normals.json       normals       plane normals (calibrated runs)
    point_normals.npz  normals       per-point normals from the ACs
    render/            render        overlays, 3D export and rendering
    summary.json       summary       everything a user looks at first

* :mod:`~hafpipe.pipeline.chain` — :data:`STAGES`, the one list of stages
  (name, output files, what each reads, when it applies); everything else
  derives the order from it;
* :mod:`~hafpipe.pipeline.workspace` — :class:`Workspace` (the folder, the
  stage files' paths, checksum-verified reads, left-over temporary files);
* :mod:`~hafpipe.pipeline.manifest` — ``.hafpipe-manifest.json``: what each
  stage ran with and the sha256 of every file it wrote;
* :mod:`~hafpipe.pipeline.state` — fingerprints, and whether a stage's files
  are usable (intact, one chain, made with a given configuration);
* :mod:`~hafpipe.pipeline.checks` — what a stage checks before it runs
  (its input files usable, else a one-line error naming the command to run);
* :mod:`~hafpipe.pipeline.lock` — one writer per run folder
  (``.hafpipe.lock``);
* :mod:`~hafpipe.pipeline.inputs` — the run's inputs, validated before any
  write (``inputs.json``);
* :mod:`~hafpipe.pipeline.runner` — :func:`run_stage` (checks, fingerprint,
  skip, timing, atomic writing around a stage's ``run(job)``),
  :func:`run_pipeline`, :func:`run_command`;
* :mod:`~hafpipe.pipeline.makefile` — the batch makefile of a sequence;
* :mod:`~hafpipe.pipeline.batch` — ``hafpipe batch``: the pairs of a
  sequence or pair list, each :func:`run_pipeline` into its own run folder,
  serial or on dask (:mod:`~hafpipe.pipeline.batch_dask`, which alone imports
  dask), and the batch's record ``batch.json``.

A stage is skipped when its recorded *fingerprint* — a hash of the stage's
config sections, the format version, the content of the inputs it reads and
the fingerprints of the files it read — is unchanged and every file it wrote
is there with its checksum. The stages' code is in :mod:`hafpipe.stages`,
their files' containers in :mod:`hafpipe.io.runfiles` and
:mod:`hafpipe.io.results`; formats are in
``docs/formats.md``.
"""
from .chain import NAMES, STAGES, Stage, stage
from .inputs import collect_inputs, record_inputs
from .runner import StageJob, fingerprint, run_command, run_pipeline, run_stage, save_config
from .workspace import Workspace, file_digest, stable_hash

__all__ = ["STAGES", "NAMES", "Stage", "stage", "StageJob", "Workspace", "fingerprint",
           "run_stage", "run_pipeline", "run_command", "record_inputs", "collect_inputs",
           "save_config", "file_digest", "stable_hash"]
