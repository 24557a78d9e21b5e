"""Matching on demand (MODS: Mishkin, Matas, Perdoch, "MODS: Fast and robust
method for two-view matching", CVIU 141, 2015): the cheap matcher first,
its geometry verified, and a costlier matcher only when no reliable model
was found.

Here: ASIFT with the run's options (``match.max_tilt``, 4 by default), then
the dominant homography of the matches (``cv2.findHomography``,
USAC_MAGSAC at :data:`VERIFY_PX`, seeded); when it has fewer than
``match.escalate_min_inliers`` inliers, ASIFT again with
``max_tilt = match.escalate_max_tilt`` (8: the extreme views of EVD), whose
matches are kept. Measured on the EVD pairs (matches within 5 px of the H of
the verified correspondences, max_tilt 4 → 8): girl 26 → 120, cafe
20 → 60, fox 2 → 85, cat 0 → 13; a finer roll step (36° instead of 72°)
gave less (girl 63, cafe 54, fox 23) for more time.
"""
from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from .match_config import _as_config

__all__ = ["VERIFY_PX", "dominant_inliers", "match_on_demand"]

#: The transfer error (px) of the verification homography's inliers.
VERIFY_PX = 3.0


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
        level's.
    record : dict — ``escalated`` (bool) and ``levels``: one ``{max_tilt,
        matches, inliers}`` per matching done (``inliers``: of the dominant
        homography, :func:`dominant_inliers`), ``min_inliers``. No times:
        the record is part of the result (the stage's ``seconds`` time it).
        Without escalation (``escalate`` false, plain SIFT, or
        ``escalate_max_tilt ≤ max_tilt``) one level, its inliers not
        computed (None).
    """
    from . import asift

    cfg = _as_config(config)
    m = asift.match(image1, image2, cfg, progress=progress)
    level = dict(max_tilt=cfg.max_tilt, matches=len(m), inliers=None)
    record = dict(escalated=False, min_inliers=cfg.escalate_min_inliers, levels=[level])
    if not cfg.escalate or cfg.method != "asift" or cfg.escalate_max_tilt <= cfg.max_tilt:
        return m, record
    level["inliers"] = dominant_inliers(m.x1, m.x2, seed=cfg.seed)
    if level["inliers"] >= cfg.escalate_min_inliers:
        return m, record
    if progress is not None:
        progress(f"match: {level['inliers']} inliers of the dominant homography "
                 f"(< {cfg.escalate_min_inliers}): matching again with max_tilt "
                 f"{cfg.escalate_max_tilt:g}")
    m = asift.match(image1, image2, dataclasses.replace(cfg, max_tilt=cfg.escalate_max_tilt),
                    progress=progress)
    record["escalated"] = True
    record["levels"].append(dict(max_tilt=cfg.escalate_max_tilt, matches=len(m),
                                 inliers=dominant_inliers(m.x1, m.x2, seed=cfg.seed)))
    return m, record
