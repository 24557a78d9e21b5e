"""The ``hafpipe`` command line: click commands that parse options and call the library.

:mod:`~hafpipe.cli.app`      the group, logging flags and the one-line error handler
:mod:`~hafpipe.cli.params`   shared parameter types and the lazy group
:mod:`~hafpipe.cli.stages`   one command per pipeline stage, and ``run``
:mod:`~hafpipe.cli.batch`    ``batch-makefile``
:mod:`~hafpipe.cli.bench`    ``bench …``
:mod:`~hafpipe.cli.eval`     ``eval …``
"""
from .app import cli, main

__all__ = ["cli", "main"]
