"""Matching on demand (MODS: Mishkin, Matas, Perdoch, "MODS: Fast and robust
method for two-view matching", CVIU 141, 2015): the cheap matcher first,
its geometry verified, and a costlier matcher only when no reliable model
was found.

Level 1: ASIFT with the run's options (``match.max_tilt``, 4 by default),
verified by the dominant homography of its matches (``cv2.findHomography``,
USAC_MAGSAC at :data:`VERIFY_PX`, seeded): with at least
``match.escalate_min_inliers`` inliers the pair is easy and its matches are
kept — an easy pair costs one USAC_MAGSAC call more than plain ASIFT.

Level 2 (escalated): ``max_tilt = match.escalate_max_tilt`` (16: the
extreme views of EVD; see below). Only the new simulated views are detected — the views of
level 1 are the first ones of level 2's list (:func:`~.views.view_params`),
and their keypoints are reused. The tentative correspondences take RootSIFT
descriptors and the MODS first-geometrically-inconsistent-neighbour rival
(:mod:`.tentative`; ``match.escalate_rootsift``, ``match.escalate_fginn_radius``),
and are verified by :func:`.verify.verify_homography` (subsets of the
best-ranked matches, support counted in distinct points). With
``match.escalate_keep = "inliers"`` (the default) and a verified H of at
least :data:`MIN_DISTINCT` distinct inliers, only the matches within
``match.escalate_keep_px`` of it are kept — what MODS returns: at 2–5 %
inliers, the later stages' searches would otherwise find other "planes"
(EVD's cafe: a 50-match wrong plane beat the right one). A second plane of
a wide-baseline pair is then lost; ``"all"`` keeps every match.

Measured on the EVD pairs (matches within 5 px of the H of the verified
correspondences, plain SIFT rule, max_tilt 4 → 8): girl 26 → 120, cafe
20 → 60, fox 2 → 85, cat 0 → 13; a finer roll step (36° instead of 72°) gave
less (girl 63, cafe 54, fox 23) for more time. With RootSIFT + FGINN, max_tilt
8 → 16 (same count; error of the verified H on the verified
correspondences): cat 18 → 53 (10.6 → 5.0 px), fox 101 → 245 (5.7 → 1.7
px), cafe 76 → 91 (2.9 → 3.3 px), girl 148 → 252 (1.9 → 2.7 px): at 8, cat
and fox stayed unsolved, and no count of distinct inliers at 8 told them
from the solved pairs (fox 50, girl 49), so the one escalation goes to 16.
"""
from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from .match_config import _as_config
from .verify import VERIFY_PX, transfer_errors, verify_homography

__all__ = ["VERIFY_PX", "MIN_DISTINCT", "dominant_inliers", "match_on_demand",
           "concat_features"]

#: Distinct inliers (:func:`.verify.distinct_count`) a verified H needs for
#: ``escalate_keep = "inliers"`` to filter by it.
MIN_DISTINCT = 8


def dominant_inliers(x1, x2, threshold: float = VERIFY_PX, seed: int = 0) -> int:
    """Inliers of the dominant homography of a match set (0 with < 4 matches).

    Parameters
    ----------
    x1, x2 : (N, 2) float64 matches.
    threshold : px, forward transfer error.
    seed : ``cv2.setRNGSeed`` before the estimation (repeatable).

    Returns
    -------
    int
    """
    if len(x1) < 4:
        return 0
    cv2.setRNGSeed(int(seed))
    H, mask = cv2.findHomography(np.asarray(x1, np.float64), np.asarray(x2, np.float64),
                                 cv2.USAC_MAGSAC, threshold, confidence=0.999, maxIters=10000)
    return 0 if H is None or mask is None else int(mask.sum())


def concat_features(a, b):
    """Features ``a`` then ``b`` of one image (``b``: further views, its
    ``view`` indexing its own — longer — ``tilts``/``rolls``, which are kept)."""
    cat = {name: np.concatenate([getattr(a, name), getattr(b, name)])
           for name in ("xy", "frames", "descriptors", "view", "size", "angle", "response")}
    if not len(b):
        cat["descriptors"] = a.descriptors
    return dataclasses.replace(b, **cat)


def _extend(first, more):
    """(working, original) pairs of level 1 and of the further views, joined
    (one object for both when the image is not downscaled)."""
    work = concat_features(first[0], more[0])
    if first[0] is first[1] and more[0] is more[1]:
        return work, work
    return work, concat_features(first[1], more[1])


def match_on_demand(image1, image2, config=None, progress=None):
    """ASIFT matching, escalated to more simulated tilts when the geometry fails.

    Parameters
    ----------
    image1, image2 : grey uint8 images.
    config : :class:`~hafpipe.features.match_config.MatchConfig`, a mapping
        of its options, or None.
    progress : as :func:`hafpipe.features.asift.match`.

    Returns
    -------
    matches : :class:`~hafpipe.features.matching.MatchTable` — the last
        level's (escalated with ``escalate_keep = "inliers"``: the verified
        H's matches within ``escalate_keep_px``).
    record : dict — ``escalated`` (bool) and ``levels``: one ``{max_tilt,
        matches, inliers}`` per matching done (``inliers``: of the dominant
        homography, :func:`dominant_inliers` at level 1; at level 2 those of
        the verified H, with ``distinct_inliers``, ``subset``, ``rootsift``,
        ``fginn_radius``, ``kept``: the matches kept), ``min_inliers``. No
        times: the record is part of the result (the stage's ``seconds``
        time it). Without escalation (``escalate`` false, plain SIFT, or
        ``escalate_max_tilt ≤ max_tilt``) one level, its inliers not
        computed (None).
    """
    from . import asift
    from .tentative import match_fginn

    cfg = _as_config(config)
    if not cfg.escalate or cfg.method != "asift" or cfg.escalate_max_tilt <= cfg.max_tilt:
        m = asift.match(image1, image2, cfg, progress=progress)
        level = dict(max_tilt=cfg.max_tilt, matches=len(m), inliers=None)
        return m, dict(escalated=False, min_inliers=cfg.escalate_min_inliers, levels=[level])
    images = [asift._as_grey(image1, "image1"), asift._as_grey(image2, "image2")]
    first = [asift._detect_working(img, cfg, progress, k) for k, img in enumerate(images)]
    m = asift._match_working(first[0], first[1], cfg, progress)
    level = dict(max_tilt=cfg.max_tilt, matches=len(m),
                 inliers=dominant_inliers(m.x1, m.x2, seed=cfg.seed))
    record = dict(escalated=False, min_inliers=cfg.escalate_min_inliers, levels=[level])
    if level["inliers"] >= cfg.escalate_min_inliers:
        return m, record
    if progress is not None:
        progress(f"match: {level['inliers']} inliers of the dominant homography "
                 f"(< {cfg.escalate_min_inliers}): matching again with max_tilt "
                 f"{cfg.escalate_max_tilt:g}")
    cfg2 = dataclasses.replace(cfg, max_tilt=cfg.escalate_max_tilt)
    feats = []
    for k, img in enumerate(images):
        more = asift._detect_working(img, cfg2, progress, k,
                                     skip_views=len(first[k][0].tilts))
        feats.append(_extend(first[k], more))
    del first

    def matcher(f1, f2, c):
        return match_fginn(f1, f2, c, root=cfg.escalate_rootsift,
                           radius=cfg.escalate_fginn_radius)

    m = asift._match_working(feats[0], feats[1], cfg2, progress, matcher=matcher)
    v = verify_homography(m.x1, m.x2, seed=cfg.seed)
    level2 = dict(max_tilt=cfg.escalate_max_tilt, matches=len(m), **v.record(),
                  rootsift=cfg.escalate_rootsift, fginn_radius=cfg.escalate_fginn_radius)
    if cfg.escalate_keep == "inliers" and v.H is not None and v.n_distinct >= MIN_DISTINCT:
        m = m.subset(transfer_errors(v.H, m.x1, m.x2) < cfg.escalate_keep_px)
    level2["kept"] = len(m)
    record["escalated"] = True
    record["levels"].append(level2)
    if progress is not None:
        progress(f"match: verified H {v.n_inliers} inliers ({v.n_distinct} distinct); "
                 f"{len(m)} matches kept")
    return m, record
