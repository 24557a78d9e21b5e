"""Pipeline stages, one module per CLI command; see :mod:`hafpipe.pipeline`."""
