"""``hafpipe eval oxford`` — single-homography accuracy on the Oxford affine sequences.

Data: K. Mikolajczyk et al., "A comparison of affine region detectors",
IJCV 2005 (read by :mod:`hafpipe.datasets.oxford`): image 1 of a sequence
(e.g. ``graf``, a planar graffiti wall seen from 0° to 60°) against images
2–6, with the exact homographies ``H1to<k>p``. Every pair is one plane, so
this is the homogr protocol (:mod:`hafpipe.eval.homogr`: the same ASIFT
matches and refined ACs, cached, the same methods, thresholds, seeds and
report) with one difference in the ground truth: there are no annotated
points, and the error of an estimate is its mean transfer error against
the true H over a dense grid of the overlap
(:func:`hafpipe.datasets.oxford.read_truth`: the centres of a
:data:`~hafpipe.datasets.oxford.GRID` grid over image 1 that the true H
maps inside image k). An H that is right where the matches are and wrong
elsewhere on the plane is caught.

As on homogr, the scene is planar, so F is not determined by the matches
and the F-constrained methods (``3pt``, ``haf@…``) are reported flagged †.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .. import report
from . import homogr, homogr_report
from .homogr import HomogrConfig, HomogrResult

__all__ = ["OxfordItem", "items", "evaluate", "command_line", "run"]


@dataclass(frozen=True)
class OxfordItem:
    """A pair 1 → k as the homogr evaluation reads it.

    Attributes
    ----------
    name : ``"<sequence> 1-<k>"`` (:attr:`hafpipe.datasets.oxford.OxfordPair.label`).
    image_a, image_b : images 1 and k.
    pair : the :class:`~hafpipe.datasets.oxford.OxfordPair`.
    """

    name: str
    image_a: Path
    image_b: Path
    pair: object


def items(directory, names=None) -> list[OxfordItem]:
    """The pairs of a sequence folder, or of a folder of sequences
    (:func:`hafpipe.datasets.oxford.find_sequences`)."""
    from ..datasets.oxford import find_sequences

    return [OxfordItem(p.label, p.image1, p.image2, p) for p in find_sequences(directory, names)]


def _truth(item: OxfordItem):
    from ..datasets.oxford import read_truth

    return read_truth(item.pair)


def evaluate(data, methods=None, config: HomogrConfig = HomogrConfig(), *, cache_dir=None,
             command: str = "", progress=None, correspondences=None) -> HomogrResult:
    """Estimate every pair's H by every method and score it on the overlap grid.

    Parameters
    ----------
    data : a sequence folder, a folder of sequences, or a list of
        :class:`OxfordItem`.
    methods, config, cache_dir, command, progress, correspondences : as in
        :func:`hafpipe.eval.homogr.evaluate`.

    Returns
    -------
    HomogrResult
        with ``dataset = "oxford"``.
    """
    found = items(data) if isinstance(data, (str, Path)) else list(data)
    return homogr.evaluate(found, methods, config, cache_dir=cache_dir, command=command,
                           progress=progress, correspondences=correspondences,
                           truth=_truth, dataset="oxford")


def command_line(directory, out_dir, config: HomogrConfig, methods, pairs, json_path) -> str:
    """The ``hafpipe eval oxford`` command equivalent to the parameters."""
    text = homogr.command_line(directory, out_dir, config, methods, None, json_path)
    text = text.replace("hafpipe eval homogr", "hafpipe eval oxford", 1)
    if pairs:
        text += " --pairs " + ",".join(f"'{p}'" if " " in p else p for p in pairs)
    return text


def run(directory, out_dir="docs/results", methods=None, config: HomogrConfig = HomogrConfig(),
        pairs=None, json_path=None, cache_dir=None, progress=None,
        correspondences=None) -> dict:
    """Evaluate and write ``oxford.md``, ``oxford.csv`` and the JSON.

    Parameters
    ----------
    directory : a sequence folder (e.g. ``../shared/data/oxford_affine/graf``)
        or a folder of sequences.
    out_dir : output folder; the caches go to ``<out_dir>/cache/oxford``
        unless ``cache_dir`` is given.
    methods, config, progress, correspondences : see :func:`evaluate`.
    pairs : optional subset of pair labels (``"graf 1-2"``).
    json_path : where the JSON goes (default ``<out_dir>/oxford.json``).

    Returns
    -------
    dict of the paths written (``md``, ``csv``, ``json``).
    """
    out = Path(out_dir)
    cache = Path(cache_dir) if cache_dir is not None else out / "cache" / "oxford"
    cmd = command_line(directory, out_dir, config, methods, pairs, json_path)
    result = evaluate(items(directory, pairs), methods, config, cache_dir=cache, command=cmd,
                      progress=progress, correspondences=correspondences)
    return report.write_report(out, "oxford", homogr_report.markdown(result),
                               homogr_report.csv_rows(result),
                               homogr_report.json_summary(result), json_path)
