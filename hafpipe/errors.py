"""Exceptions. Every error a user can cause is a :class:`HafpipeError`.

The CLI prints ``hafpipe: error: <message>`` for these (one line, exit code 2)
and never a traceback. They also derive from :class:`ValueError` so library
callers can catch the usual type.
"""


class HafpipeError(ValueError):
    """Base class of all user-facing errors."""


class InputError(HafpipeError):
    """Wrong shapes, non-finite values, too few correspondences, bad files."""


class DegenerateConfigurationError(HafpipeError):
    """The data do not determine the model (collinear points, singular system)."""


class EstimationError(HafpipeError):
    """A robust estimation found no model with enough support."""
