"""Exceptions. Every error a user can cause is a :class:`HafpipeError`.

The CLI prints ``hafpipe: error: <message>`` for these (one line) and never
a traceback; the exit code is :data:`EXIT_NO_PLANE` (3) for a
:class:`NoPlaneError` — valid inputs whose images share no plane — and
:data:`EXIT_USER_ERROR` (2) for every other error, but :data:`EXIT_BUSY` (4)
for a :class:`RunFolderBusyError` (another hafpipe is writing the run folder). They also derive from
:class:`ValueError` so library callers can catch the usual type.
"""

#: Exit code of the CLI for a user error (bad option, file, or camera).
EXIT_USER_ERROR = 2
#: Exit code of the CLI for a pair without a common plane (:class:`NoPlaneError`).
EXIT_NO_PLANE = 3
#: Exit code of the CLI when another hafpipe holds the run folder's lock
#: (:class:`RunFolderBusyError`).
EXIT_BUSY = 4


class HafpipeError(ValueError):
    """Base class of all user-facing errors."""


class InputError(HafpipeError):
    """Wrong shapes, non-finite values, too few correspondences, bad files."""


class DegenerateConfigurationError(HafpipeError):
    """The data do not determine the model (collinear points, singular system)."""


class EstimationError(HafpipeError):
    """A robust estimation found no model with enough support."""


class NoPlaneError(EstimationError):
    """The image pair yields no plane: too few matches, no consistent epipolar
    geometry, or no plane with the minimum support (unrelated or flipped
    images, random correspondences). The CLI exits with :data:`EXIT_NO_PLANE`."""


class RunFolderBusyError(HafpipeError):
    """Another hafpipe process is writing the run folder (it holds
    ``DIR/.hafpipe.lock``); the message names it. The CLI exits with
    :data:`EXIT_BUSY`."""
