"""Pipeline stages: one module per stage (and CLI command).

Each module ``hafpipe/stages/<name>.py`` has

* ``run(job) -> container`` — the stage's work: it reads the earlier
  stages' files through ``job.ws`` (their modules' ``load(ws)``), its
  options from ``job.cfg[name]``, and returns the typed container(s) of its
  output file(s) (:mod:`hafpipe.io.runfiles`, :mod:`hafpipe.io.results`);
* ``load(ws) -> container`` — its file in a run folder.

Fingerprints, skipping, timing and writing are the runner's
(:mod:`hafpipe.pipeline.runner`); the order, outputs and inputs of the
stages are declared once, in :data:`hafpipe.pipeline.chain.STAGES`.
"""
