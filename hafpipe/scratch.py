"""Per-thread reusable work buffers for hot loops (RANSAC scoring, LM)."""
from __future__ import annotations

import math
import threading

import numpy as np

#: Largest batch·N of one RANSAC residual evaluation
#: (:data:`hafpipe.robust.ransac.MAX_BATCH_ELEMENTS` is this constant).
MAX_BATCH_ELEMENTS = 1 << 20


class _Scratch(threading.local):
    """Per-thread reusable float64 buffers for the hot loop.

    A fresh large numpy array costs a page fault per 4 KiB page on first
    touch, which on a small VM is as expensive as scoring it; RANSAC calls
    (and sequential RANSAC's many calls) reuse these instead. Buffers are
    plain work space: valid until the next request of the same name in the
    same thread, never returned to callers. Buffers above ``cap`` elements
    are not kept.
    """

    #: The largest request of the hot loop is RANSAC's homogeneous transfer
    #: buffer, (3·batch, N) with batch·N ≤ MAX_BATCH_ELEMENTS: keep it.
    cap = 3 * MAX_BATCH_ELEMENTS

    def __init__(self):
        self.pool = {}

    def get(self, name, shape):
        size = math.prod(shape)
        buf = self.pool.get(name)
        if buf is None or buf.size < size:
            buf = np.empty(size)
            if size <= self.cap:
                self.pool[name] = buf
        return buf[:size].reshape(shape)


scratch = _Scratch()
