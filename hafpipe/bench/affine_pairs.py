"""The image pairs of ``hafpipe bench affine`` and their ground truth.

Per data set (:data:`DATASETS`), read through :mod:`hafpipe.datasets`:

* ``data_samples`` — the rendered building corner (``truth.json``,
  :mod:`hafpipe.datasets.sample`): each plane's H; the plane of a match is
  ``labels_1.png`` at its x1; true F.
* ``graf`` — Oxford graf 1→2 and 1→3, ``H1to2p``/``H1to3p``
  (Mikolajczyk et al., IJCV 2005; :mod:`hafpipe.datasets.oxford`).
* ``homogr`` — the Lebeda–Matas pairs (BMVC 2012): image 1 = A, image 2 =
  B, true H = ``_model.txt⁻¹`` (the file maps B to A;
  :mod:`hafpipe.datasets.homogr`).
* ``model_house`` — Oxford VGG Model House (Werner & Zisserman, ECCV 2002),
  consecutive views, with the ground truth of ``hafpipe eval vgg``: planes
  fitted to the 3D points, each plane's H and ground-truth corner matches
  (:func:`hafpipe.datasets.vgg_truth.read_truth`), F from the cameras; a match belongs
  to the plane whose ground-truth corners' convex hull in image 1 contains
  x1 (the one with the lowest transfer error if several).

Matches are cached per image pair (ASIFT costs seconds per image) as
versioned ``.npz`` files keyed by the match configuration and the images'
content (:func:`cached_matches`).
"""
from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ..datasets import homogr, oxford
from ..datasets.sample import read_sample
from ..errors import InputError
from ..features import asift
from ..geometry import apply_homography, normalize_homography
from ..io import schema
from ..io.images import read_image
from .common import DATA_ROOT, PROJECT_ROOT

log = logging.getLogger(__name__)

__all__ = ["DATASETS", "TruePlane", "Pair", "default_data_root", "load_pairs",
           "cached_matches"]

#: Data sets, in report order.
DATASETS = ("data_samples", "graf", "homogr", "model_house")

CACHE_KIND = "hafpipe.bench.affine_matches"
CACHE_VERSION = 1


@dataclass(frozen=True)
class TruePlane:
    """One plane with a known homography.

    Attributes
    ----------
    name : str
    H : (3, 3), x2 ≃ H x1, ``H[2, 2] = 1``.
    check : (M, 2), (M, 2) or None
        Validation point pairs (x1, x2) for the homography error (homogr:
        the annotated points; Model House: the ground-truth corner matches).
        None: the error is measured against H on the fitted points.
    check_stat : {"mean", "rms"}
        How the check points' transfer errors are summarised.
    """

    name: str
    H: np.ndarray
    check: tuple[np.ndarray, np.ndarray] | None = None
    check_stat: str = "mean"


@dataclass(frozen=True)
class Pair:
    """An image pair of one data set with its ground truth.

    Attributes
    ----------
    dataset, name : str
    image1, image2 : Path
    planes : tuple of TruePlane
    F : (3, 3) or None — ``x2ᵀ F x1 = 0`` where defined (not on a
        single-plane pair).
    assign : callable ``(x1, x2) -> (N,) int``
        Index into ``planes`` of the plane a match lies on, −1 for none.
    """

    dataset: str
    name: str
    image1: Path
    image2: Path
    planes: tuple[TruePlane, ...]
    F: np.ndarray | None
    assign: Callable[[np.ndarray, np.ndarray], np.ndarray] = field(repr=False)

    @property
    def label(self) -> str:
        """``<dataset>/<name>``."""
        return f"{self.dataset}/{self.name}"


def _single_plane(x1, x2):
    return np.zeros(len(x1), np.int64)


def default_data_root() -> Path:
    """``../shared/data`` beside the project root."""
    return DATA_ROOT.resolve()


def _data_samples_pairs(folder: Path, notes: list) -> list[Pair]:
    """The rendered sample (:func:`hafpipe.datasets.sample.read_sample`): its
    planes' H, the true F, a match's plane from ``labels_1.png`` at x1."""
    sp = read_sample(folder)
    labels = sp.labels(1)
    lut = np.full(256, -1, np.int64)
    for k, p in enumerate(sp.truth.planes):
        lut[p.id] = k
    h, w = labels.shape

    def assign(x1, x2):
        c = np.clip(np.rint(x1[:, 0]).astype(np.int64), 0, w - 1)
        r = np.clip(np.rint(x1[:, 1]).astype(np.int64), 0, h - 1)
        return lut[labels[r, c]]

    planes = tuple(TruePlane(p.name, normalize_homography(p.H)) for p in sp.truth.planes)
    return [Pair("data_samples", sp.name, sp.image1, sp.image2, planes,
                 np.asarray(sp.truth.F, float), assign)]


def _graf_pairs(folder: Path, notes: list) -> list[Pair]:
    """Oxford graf 1→2 and 1→3 (:func:`hafpipe.datasets.oxford.find_pairs`)."""
    return [Pair("graf", p.name, p.image1, p.image2,
                 (TruePlane("graf", normalize_homography(p.H)),), None, _single_plane)
            for p in oxford.find_pairs(folder, (2, 3))]


def _homogr_pairs(folder: Path, notes: list) -> list[Pair]:
    """The homogr pairs (:mod:`hafpipe.datasets.homogr`), image 1 = A, in name order.

    The check points are the annotated validation points; the true H maps A
    to B. An incomplete or unreadable pair is left out with a line in ``notes``.
    """
    pairs = []
    found = homogr.find_pairs(folder, on_incomplete=lambda msg: notes.append(
        f"homogr: a pair skipped, {msg}"))
    for hp in sorted(found, key=lambda p: p.name):
        try:
            t = homogr.read_truth(hp)
        except InputError as exc:
            notes.append(f"homogr/{hp.name}: skipped, {exc}")
            continue
        pairs.append(Pair("homogr", hp.name, hp.image_a, hp.image_b,
                          (TruePlane(hp.name, t.H_ab, (t.xa, t.xb), "mean"),), None,
                          _single_plane))
    return pairs


def _house_pairs(folder: Path, notes: list) -> list[Pair]:
    """Model House pairs with the ground truth of ``hafpipe eval vgg``.

    Planes, their H and their ground-truth corner matches come from
    :func:`hafpipe.datasets.vgg_truth.read_truth` (default
    :class:`~hafpipe.datasets.vgg_truth.TruthOptions`), so that both
    benchmarks score against the same planes. A match lies on the plane
    whose corner matches' convex hull in image 1 contains x1 — the one with
    the lowest transfer error where hulls overlap (occlusion): the image
    region, not only a small transfer error, decides which Jacobian is the
    true one. A view pair whose ground truth cannot be read (no P, no
    corners, …) is left out with a line in ``notes``.
    """
    from scipy.spatial import Delaunay

    from ..datasets.vgg_truth import read_truth

    seq_truth = read_truth(folder)
    pairs = []
    for v1, v2 in seq_truth.view_pairs:
        if v1.corners is None or v2.corners is None:
            continue
        try:
            truth = seq_truth.pair(v1, v2)
        except InputError as exc:
            notes.append(f"model_house/{v1.id}-{v2.id}: skipped, {exc}")
            continue
        planes, hulls = [], []
        for pt in truth.planes:
            try:
                hull = Delaunay(pt.x1)
            except Exception:  # qhull: collinear corners
                continue
            planes.append(TruePlane(pt.name, normalize_homography(pt.H), (pt.x1, pt.x2), "rms"))
            hulls.append(hull)
        if not planes:
            continue
        Hs = np.stack([p.H for p in planes])

        def assign(x1, x2, hulls=hulls, Hs=Hs):
            inside = np.stack([h.find_simplex(x1) >= 0 for h in hulls])          # (K, N)
            err = np.linalg.norm(apply_homography(Hs, x1) - x2, axis=-1)        # (K, N)
            err = np.where(inside, err, np.inf)
            best = np.argmin(err, axis=0)
            return np.where(inside.any(axis=0), best, -1).astype(np.int64)

        pairs.append(Pair("model_house", truth.name, v1.image, v2.image, tuple(planes),
                          truth.F, assign))
    return pairs


def load_pairs(datasets, data_root=None, data_samples=None, notes=None) -> list[Pair]:
    """The image pairs of the requested data sets that are present.

    Parameters
    ----------
    datasets : iterable of names from :data:`DATASETS`.
    data_root : folder holding ``oxford_affine/``, ``homogr/``, ``vgg/``
        (default :func:`default_data_root`).
    data_samples : the rendered sample's folder (default the project's
        ``data_samples/``).
    notes : list, optional — a line is appended for each skipped data set
        and for each skipped pair of a data set otherwise read.
    """
    root = Path(data_root) if data_root is not None else default_data_root()
    notes = [] if notes is None else notes
    where = {
        "data_samples": (Path(data_samples) if data_samples is not None
                         else PROJECT_ROOT / "data_samples"),
        "graf": root / "oxford_affine" / "graf",
        "homogr": root / "homogr",
        "model_house": root / "vgg" / "model_house",
    }
    readers = {"data_samples": _data_samples_pairs, "graf": _graf_pairs,
               "homogr": _homogr_pairs, "model_house": _house_pairs}
    pairs = []
    for name in datasets:
        folder = where[name]
        if not folder.is_dir():
            notes.append(f"{name}: skipped, {folder} not found")
            continue
        try:
            got = readers[name](folder, notes)
        except InputError as exc:
            notes.append(f"{name}: skipped, {exc}")
            continue
        if not got:
            notes.append(f"{name}: skipped, no usable pair in {folder}")
        pairs.extend(got)
    return pairs


def cached_matches(pair: Pair, match_cfg: dict, cache_dir: Path | None, grey=None):
    """ASIFT matches of a pair, from the cache when it is up to date.

    The cache file ``<cache_dir>/<dataset>_<pair>.npz`` (kind
    :data:`CACHE_KIND`) stores every :class:`~hafpipe.features.matching.MatchTable`
    field, the seconds matching took and a fingerprint of the match
    configuration and of both images' bytes; a different fingerprint means
    it is recomputed and rewritten.

    Returns
    -------
    matches : MatchTable; seconds : float (of the original matching); cached : bool.
    """
    from ..pipeline import file_digest, stable_hash

    fp = stable_hash({"match": match_cfg, "image1": file_digest(pair.image1),
                      "image2": file_digest(pair.image2)})
    path = None
    if cache_dir is not None:
        path = Path(cache_dir) / f"{pair.dataset}_{pair.name}.npz"
        if path.is_file():
            try:
                doc = schema.load_npz(path, CACHE_KIND, CACHE_VERSION)
                if str(doc["fingerprint"]) == fp:
                    names = [f.name for f in dataclasses.fields(asift.MatchTable)]
                    return (asift.MatchTable(**{k: doc[k] for k in names}),
                            float(doc["seconds"]), True)
            except InputError as exc:
                log.warning("affine bench: ignoring cache %s: %s", path, exc)
    g1, g2 = grey if grey is not None else (read_image(pair.image1)[0], read_image(pair.image2)[0])
    t0 = time.perf_counter()
    m = asift.match(g1, g2, match_cfg)
    seconds = time.perf_counter() - t0
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        schema.save_npz(path, CACHE_KIND, CACHE_VERSION, fingerprint=np.array(fp),
                        seconds=np.float64(seconds), **dataclasses.asdict(m))
    return m, seconds, False
