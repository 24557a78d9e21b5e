"""``OUT/batch.json``: the record of a ``hafpipe batch``, one row per finished pair.

::

    {"kind": "hafpipe-batch", "format_version": 1,
     "source": "/data/pairs.txt", "scheduler": "local", "config": "fast",
     "n_pairs": 3, "complete": false,
     "started": "2026-12-18T13:40:02Z", "updated": "2026-12-18T13:41:17Z",
     "pairs": [{"name": "000-001", "folder": "000-001",
                "image1": "/data/house.000.pgm", "image2": "/data/house.001.pgm",
                "cameras": ["/data/house.000.P", "/data/house.001.P"],
                "status": "done", "error": null, "seconds": 12.1, "n_planes": 4},
               …]}

``pairs`` holds the pairs finished so far, in the order of the batch's input
(sequence or list file); ``n_pairs`` counts all of them and ``complete``
turns true once every pair has finished. ``status`` is ``done`` (the run
folder ``folder``, relative to OUT, holds a ``summary.json``), ``no_plane``
(the pair has no common plane: exit code 3 of ``hafpipe run``) or
``failed`` (any other error); ``error`` is the one-line message (null when
done), ``seconds`` the pair's wall time in this batch (stages skipped as up
to date take almost none), ``n_planes`` the summary's plane count (null
unless done). The file is rewritten atomically as pairs finish
(:func:`save_batch`).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from ..errors import InputError
from .schema import Document, load_json, save_json

__all__ = ["BATCH_FILE", "BATCH_KIND", "FORMAT_VERSION", "STATUSES", "ROW_KEYS",
           "save_batch", "load_batch"]

#: The record's file name in the batch's output folder.
BATCH_FILE = "batch.json"
BATCH_KIND = "hafpipe-batch"
FORMAT_VERSION = 1
#: The values of a row's ``status``.
STATUSES = ("done", "failed", "no_plane")
#: The keys of every row (in this order; ``cameras`` is optional).
ROW_KEYS = ("name", "folder", "image1", "image2", "status", "error", "seconds", "n_planes")


def _check_row(path, i: int, row: Mapping) -> None:
    missing = [k for k in ROW_KEYS if k not in row]
    if missing:
        raise InputError(f"{path}: pair {i} has no {', '.join(missing)}")
    if row["status"] not in STATUSES:
        raise InputError(f"{path}: pair {i} ({row['name']}): status must be one of "
                         f"{', '.join(STATUSES)}, got {row['status']!r}")


def save_batch(path, pairs: Sequence[Mapping], **meta) -> Path:
    """Write a batch record atomically.

    Parameters
    ----------
    path : path-like
        ``OUT/batch.json``.
    pairs : sequence of mapping
        The finished pairs' rows (keys :data:`ROW_KEYS`, optionally ``cameras``).
    **meta
        Top-level fields written before ``pairs`` (``source``, ``scheduler``,
        ``config``, ``n_pairs``, ``complete``, ``started``, ``updated``).

    Returns
    -------
    Path

    Raises
    ------
    InputError
        A row without a key of :data:`ROW_KEYS` or with an unknown status;
        an unwritable folder.
    """
    for i, row in enumerate(pairs):
        _check_row(path, i, row)
    return save_json(path, BATCH_KIND, FORMAT_VERSION,
                     {**meta, "pairs": [dict(r) for r in pairs]})


def load_batch(path) -> Document:
    """Read a batch record (:func:`save_batch`); ``doc["pairs"]`` are its rows.

    Raises
    ------
    InputError
        Missing, not JSON, another kind or a newer version, or a bad row.
    """
    doc = load_json(path, BATCH_KIND, FORMAT_VERSION)
    pairs = doc.get("pairs")
    if not isinstance(pairs, list) or not all(isinstance(r, dict) for r in pairs):
        raise InputError(f"{path}: 'pairs' must be a list of objects")
    for i, row in enumerate(pairs):
        _check_row(path, i, row)
    return doc
