"""The pipeline's correspondences of an image pair, for the evaluations: ASIFT
matches with their affines and their photometrically refined ACs, cached as
versioned npz files (keyed by the matcher's config and the images' bytes), so
that a rerun costs no matching.

The refinement is :func:`~hafpipe.features.refine_affine.refine_affines` with
its defaults: a fixed 15 px patch half-size, no epipolar correction (the
evaluations give F only to the methods that use it). The pipeline's
``affine`` stage sizes its patches from the keypoint scale instead (about
25 px on Model House), which measured worse on the dense Model House
protocol (HA@refined 0.853 against 0.832 px, 2026-12-12)."""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..progress import steps_only

log = logging.getLogger(__name__)

FORMAT_VERSION = 1
MATCHES_KIND = "hafpipe.eval.matches"
REFINED_KIND = "hafpipe.eval.refined"


@dataclass(frozen=True, eq=False)
class PairMatches:
    """Correspondences of a pair (image 1 → image 2).

    Attributes
    ----------
    x1, x2 : (N, 2) ASIFT matches; A : (N, 2, 2) their ASIFT affines.
    A_refined, x2_refined : (N, 2, 2), (N, 2) refined ACs, NaN where the
        refinement rejected them; None when refinement was not asked for.
    shapes : ((h1, w1), (h2, w2)) image sizes, or None.
    seconds : {"match": s, "refine": s} — 0 when read from the cache.
    """

    x1: np.ndarray
    x2: np.ndarray
    A: np.ndarray
    A_refined: np.ndarray | None = None
    x2_refined: np.ndarray | None = None
    shapes: tuple | None = None
    seconds: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.x1)

    @property
    def refined_ok(self) -> np.ndarray:
        """(N,) bool: the refinement accepted the AC."""
        if self.A_refined is None:
            return np.zeros(len(self), bool)
        return np.all(np.isfinite(self.A_refined), axis=(1, 2)) & np.all(
            np.isfinite(self.x2_refined), axis=1)


def load_cached(path: Path, kind: str, fingerprint: str):
    """The cached document at ``path`` if it is readable and current, else None."""
    from ..io import schema

    if not path.is_file():
        return None
    try:
        doc = schema.load_npz(path, kind, FORMAT_VERSION)
    except InputError as exc:
        log.warning("ignoring cache %s: %s", path, exc)
        return None
    return doc if str(doc.get("fingerprint", "")) == fingerprint else None


def refine_all(grey, x1, x2, A):
    """Refined (A, x2) of every AC with a finite A, NaN where not accepted."""
    from ..features.refine_affine import refine_affines

    n = len(x1)
    A_ref, x2_ref = np.full((n, 2, 2), np.nan), np.full((n, 2), np.nan)
    ok = np.all(np.isfinite(A), axis=(1, 2))
    if not ok.any():
        return A_ref, x2_ref
    r = refine_affines(grey[0], grey[1], x1[ok], x2[ok], A[ok])
    idx = np.flatnonzero(ok)[r.accepted]
    A_ref[idx], x2_ref[idx] = r.A[r.accepted], r.x2[r.accepted]
    return A_ref, x2_ref


def pair_matches(image1, image2, match_config: dict, cache_dir=None, stem: str = "pair",
                 refine: bool = True, images=None, progress=None) -> PairMatches:
    """ASIFT matches of two image files and their refined ACs, cached.

    Parameters
    ----------
    image1, image2 : image paths.
    match_config : the ``[match]`` config section.
    cache_dir : folder of the caches ``STEM.matches.npz`` and
        ``STEM.refined.npz`` (None: no caching).
    stem : name of the pair in the cache.
    refine : also compute/load the refined ACs.
    images : optional (grey1, grey2) already read.
    progress : optional ``progress(message)``; a :class:`hafpipe.progress.Progress`
        also hears the matcher's steps.
    """
    from ..features import asift
    from ..io import images as img_io
    from ..io import schema
    from ..pipeline import file_digest, stable_hash

    fp = stable_hash({"match": dict(match_config), "image1": file_digest(image1),
                      "image2": file_digest(image2), "version": FORMAT_VERSION})
    cache = None if cache_dir is None else Path(cache_dir)
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
    grey = images
    seconds = {"match": 0.0, "refine": 0.0}

    def read():
        return grey or (img_io.read_image(image1)[0], img_io.read_image(image2)[0])

    doc = None if cache is None else load_cached(cache / f"{stem}.matches.npz",
                                                 MATCHES_KIND, fp)
    if doc is None:
        grey = read()
        t0 = time.perf_counter()
        m = asift.match(grey[0], grey[1], match_config, progress=steps_only(progress))
        seconds["match"] = time.perf_counter() - t0
        message = f"{stem}: {len(m)} matches ({seconds['match']:.1f} s)"
        log.info(message)
        if progress is not None:
            progress(message)
        doc = {"x1": m.x1, "x2": m.x2, "A": m.A,
               "shapes": np.array([grey[0].shape[:2], grey[1].shape[:2]], np.int64)}
        if cache is not None:
            schema.save_npz(cache / f"{stem}.matches.npz", MATCHES_KIND, FORMAT_VERSION,
                            fingerprint=fp, seconds=seconds["match"], **doc)
    x1, x2, A = (np.asarray(doc[k], np.float64) for k in ("x1", "x2", "A"))
    shapes = tuple(tuple(int(v) for v in s) for s in np.asarray(doc["shapes"]))
    A_ref = x2_ref = None
    if refine:
        rfp = stable_hash({"matches": fp, "refine": "defaults", "version": FORMAT_VERSION})
        rdoc = None if cache is None else load_cached(cache / f"{stem}.refined.npz",
                                                      REFINED_KIND, rfp)
        if rdoc is None:
            grey = read()
            t0 = time.perf_counter()
            A_ref, x2_ref = refine_all(grey, x1, x2, A)
            seconds["refine"] = time.perf_counter() - t0
            if cache is not None:
                schema.save_npz(cache / f"{stem}.refined.npz", REFINED_KIND, FORMAT_VERSION,
                                fingerprint=rfp, A=A_ref, x2=x2_ref, seconds=seconds["refine"])
        else:
            A_ref, x2_ref = np.asarray(rdoc["A"]), np.asarray(rdoc["x2"])
    return PairMatches(x1, x2, A, A_ref, x2_ref, shapes, seconds)
