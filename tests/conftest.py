"""Shared fixtures: seeded randomness, the paper's synthetic scene, and the
homography error used by every ground-truth assertion."""
from __future__ import annotations

import numpy as np
import pytest

from hafpipe.geometry import normalize_homography
from hafpipe.synthetic import random_plane_scene


def _homography_error(H: np.ndarray, H_true: np.ndarray) -> float:
    """Max-abs relative error of H against H_true, both scaled to H[2, 2] = 1."""
    H = normalize_homography(H)
    H_true = normalize_homography(H_true)
    return float(np.abs(H - H_true).max() / np.abs(H_true).max())


@pytest.fixture
def rng() -> np.random.Generator:
    """A fresh, fixed-seed generator per test (tests never share a stream)."""
    return np.random.default_rng(20160227)


@pytest.fixture
def scene(rng):
    """One exact scene of the paper's section 4.1 (50 points, see
    :func:`hafpipe.synthetic.random_plane_scene`)."""
    return random_plane_scene(rng, n_points=50)


@pytest.fixture
def homography_error():
    """``homography_error(H, H_true) -> float``: max |ΔH| / max |H_true| after
    scaling both to ``H[2, 2] = 1``."""
    return _homography_error
