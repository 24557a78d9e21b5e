"""The batch report: ``OUT/report.html``, one row per pair of a batch.

:func:`write_batch_report` reads the batch's record ``OUT/batch.json``
(written by ``hafpipe batch``: one row per pair with its status, error,
seconds and planes) when it is there, and otherwise scans the pair folders
of ``OUT`` (``make batch``): a folder with ``failed.txt`` failed (its last
line is the one-line error), one with ``summary.json`` is done (no plane
when it found none), one with neither was not made.

Ground truth, where it exists: a pair whose two images are views of a
calibrated VGG sequence with 3D points (``<seq>/images/…``, found from the
images' paths in ``summary.json``) is scored by the rules of ``hafpipe
eval planes`` (:mod:`hafpipe.eval.planes_match`: each ground-truth plane
found or not, the angle between its normal and the found plane's, the
spurious planes). Anything else shows no error ("—").

The page (:func:`hafpipe.viz.html.batch_page`) links each pair's own
``report.html`` and draws planes, time and normal error per pair as inline
SVG charts.
"""
from __future__ import annotations

import json
import logging
import math
from pathlib import Path

from ..errors import InputError
from ..io.atomic import write_text_atomic
from ..io.batchrecord import BATCH_FILE, BATCH_KIND
from ..pipeline.makefile import FAILED     # a failed pair's one-line error, in its folder

log = logging.getLogger(__name__)

__all__ = ["BATCH_FILE", "REPORT_FILE", "read_pairs", "score_pair", "write_batch_report"]

#: The page, in ``OUT`` (beside the batch's record ``BATCH_FILE``).
REPORT_FILE = "report.html"


def _last_line(path: Path) -> str:
    lines = [ln.strip() for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    return lines[-1] if lines else "failed (no message)"


def _summary(folder: Path) -> dict | None:
    try:
        return json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):
        return None


def _scanned_row(out: Path, folder: Path) -> dict:
    """A pair row of the batch.json schema, from the pair folder's files."""
    s = _summary(folder)
    row = {"name": folder.name, "folder": folder.relative_to(out).as_posix(),
           "image1": None, "image2": None, "status": "not made", "error": None,
           "seconds": None, "n_planes": None}
    if s is not None:
        row.update(image1=s["inputs"]["image1"]["path"], image2=s["inputs"]["image2"]["path"],
                   n_planes=s.get("n_planes"),
                   status="done" if s.get("n_planes") else "no_plane",
                   seconds=sum(v for v in (s.get("stage_seconds") or {}).values() if v) or None)
    if (folder / FAILED).is_file():
        row.update(status="failed", error=_last_line(folder / FAILED))
    return row


def read_pairs(out_dir) -> tuple[list[dict], str]:
    """The pairs of a batch, one dict per pair as ``batch.json`` has them.

    Parameters
    ----------
    out_dir : the batch's output folder.

    Returns
    -------
    (rows, source)
        ``rows``: ``{name, folder, image1, image2, status, error, seconds,
        n_planes}`` per pair; ``source``: ``"batch.json"`` (with how many
        pairs of how many finished, when the record says it is incomplete)
        or ``"pair folders"``.

    Raises
    ------
    InputError
        ``out_dir`` is no folder, ``batch.json`` is not a batch record, or
        there is no pair folder in it.
    """
    out = Path(out_dir)
    if not out.is_dir():
        raise InputError(f"batch folder not found: {out}")
    record = out / BATCH_FILE
    if record.is_file():
        try:
            doc = json.loads(record.read_text())
        except ValueError as exc:
            raise InputError(f"{record}: not JSON ({exc})") from None
        if not isinstance(doc, dict) or doc.get("kind") != BATCH_KIND or \
                not isinstance(doc.get("pairs"), list):
            raise InputError(f"{record}: not a hafpipe batch record (kind {BATCH_KIND!r})")
        rows = []
        for p in doc["pairs"]:
            if not isinstance(p, dict) or "name" not in p:
                raise InputError(f"{record}: each pair needs a name")
            rows.append({"folder": p["name"], "image1": None, "image2": None, "status": None,
                         "error": None, "seconds": None, "n_planes": None, **p})
        if doc.get("complete") is False:   # running, or an interrupted batch
            return rows, (f"{BATCH_FILE}, incomplete: {len(rows)} of "
                          f"{doc.get('n_pairs', '?')} pairs finished")
        return rows, BATCH_FILE
    folders = sorted(d for d in out.iterdir() if d.is_dir() and any(
        (d / f).is_file() for f in ("summary.json", FAILED, "inputs.json")))
    if not folders:
        raise InputError(f"{out}: no {BATCH_FILE} and no pair folder (with summary.json or "
                         f"{FAILED}) in it")
    return [_scanned_row(out, d) for d in folders], "pair folders"


class _Truths:
    """Ground truth of the VGG sequences the pairs come from, read once each."""

    def __init__(self):
        self.by_root: dict = {}

    def views(self, image1, image2):
        """(SequenceTruth, view1, view2) of two images, or None."""
        if not image1 or not image2:
            return None
        p1, p2 = Path(image1).resolve(), Path(image2).resolve()
        root = p1.parent.parent
        if p1.parent.name != "images" or p2.parent != p1.parent:
            return None
        if root not in self.by_root:
            self.by_root[root] = self._read(root)
        gt = self.by_root[root]
        if gt is None:
            return None
        views = {Path(v.image).resolve(): v for v in gt.sequence.views if v.image is not None}
        v1, v2 = views.get(p1), views.get(p2)
        if v1 is None or v2 is None or v1.P is None or v2.P is None:
            return None
        return gt, v1, v2

    @staticmethod
    def _read(root):
        from ..datasets.vgg_truth import read_truth

        if not (root / "3D").is_dir():
            return None
        try:
            return read_truth(root)
        except InputError as exc:
            log.info("batch report: no ground truth in %s: %s", root, exc)
            return None


def score_pair(run_dir, gt, view1, view2) -> dict:
    """One pair's found planes against the ground truth (``eval planes``' rules).

    Parameters
    ----------
    run_dir : the pair's run folder (``summary.json``, ``matches.npz``, …).
    gt : :class:`hafpipe.datasets.vgg_truth.SequenceTruth`; view1, view2 : its views.

    Returns
    -------
    dict
        ``{sequence, n_truth, n_found, normal_errors: {gt_plane: deg or None},
        mean_normal_error_deg, n_spurious}`` (``n_truth``: the scored
        ground-truth planes in view, ``n_found``: those found).
    """
    from .planes import found_planes, pair_ground_truth
    from .planes_match import match_planes

    planes = pair_ground_truth(gt, view1, view2)
    found, _, _ = found_planes(run_dir)
    m = match_planes(found, planes)
    errors = {r["gt_plane"]: r["normal_error_deg"] for r in m.per_plane if r["found"]}
    finite = [e for e in errors.values() if e is not None and math.isfinite(e)]
    return {"sequence": gt.name, "n_truth": len(m.per_plane),
            "n_found": sum(r["found"] for r in m.per_plane),
            "normal_errors": {k: (v if v is not None and math.isfinite(v) else None)
                              for k, v in errors.items()},
            "mean_normal_error_deg": sum(finite) / len(finite) if finite else None,
            "n_spurious": len(m.spurious)}


def write_batch_report(out_dir) -> Path:
    """Write ``OUT/report.html``: one row per pair of the batch in ``out_dir``.

    Parameters
    ----------
    out_dir : the batch's output folder (``OUT/batch.json``, else the pair
        folders, :func:`read_pairs`).

    Returns
    -------
    Path
        ``OUT/report.html`` (written atomically).

    Raises
    ------
    InputError
        As :func:`read_pairs`.
    """
    from ..viz.html import batch_page

    out = Path(out_dir)
    rows, source = read_pairs(out)
    truths = _Truths()
    for row in rows:
        folder = out / row["folder"]
        row["report"] = (f"{row['folder']}/{REPORT_FILE}"
                         if (folder / REPORT_FILE).is_file() else None)
        s = _summary(folder) if row.get("status") in ("done", "no_plane") else None
        if s is None:
            continue
        if row.get("n_planes") is None:
            row["n_planes"] = s.get("n_planes")
        found = truths.views(row.get("image1") or s["inputs"]["image1"]["path"],
                             row.get("image2") or s["inputs"]["image2"]["path"])
        if found is not None:
            try:
                row["truth"] = score_pair(folder, *found)
            except InputError as exc:   # a damaged run folder: no score, the page says why
                row["truth_error"] = str(exc)
    page = batch_page(out.resolve().name, rows, source)
    return write_text_atomic(out / REPORT_FILE, page)
