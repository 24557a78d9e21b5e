"""Matching on demand: the first matching is kept when its geometry
verifies (a dominant homography with enough inliers), else the pair is
matched again with more simulated tilts; what was tried is recorded
(``matches.npz`` ``on_demand``). ``asift.match`` is replaced by a stub
returning planted match sets, so the rule is tested without ASIFT's cost."""
from __future__ import annotations

import numpy as np
import pytest

from hafpipe.features import asift
from hafpipe.features.matching import MatchTable
from hafpipe.features.on_demand import dominant_inliers, match_on_demand
from hafpipe.geometry import apply_homography

H = np.array([[0.9, 0.1, 15.0], [-0.05, 1.05, 8.0], [2e-4, 1e-4, 1.0]])


def table(rng, n_plane, n_out):
    x1 = rng.uniform(0, 600, (n_plane + n_out, 2))
    x2 = rng.uniform(0, 600, (n_plane + n_out, 2))
    x2[:n_plane] = apply_homography(H, x1[:n_plane]) + rng.normal(0, 0.3, (n_plane, 2))
    n = len(x1)
    z = np.zeros(n)
    return MatchTable(x1, x2, np.tile(np.eye(2), (n, 1, 1)), z, z, z, z, z, z, z, z, z)


@pytest.fixture
def stub(monkeypatch):
    calls = []

    def install(by_tilt):
        def fake(image1, image2, config=None, progress=None):
            calls.append(config.max_tilt)
            return by_tilt[config.max_tilt]
        monkeypatch.setattr(asift, "match", fake)
        return calls
    return install


def test_reliable_first_matching_is_kept(stub):
    rng = np.random.default_rng(0)
    first = table(rng, 300, 100)
    calls = stub({4.0: first, 8.0: table(rng, 10, 10)})
    img = np.zeros((64, 64), np.uint8)
    m, rec = match_on_demand(img, img, {"escalate_min_inliers": 100})
    assert m is first and calls == [4.0]
    assert not rec["escalated"] and rec["levels"][0]["inliers"] >= 290


def test_unverified_matching_escalates_to_more_tilts(stub):
    rng = np.random.default_rng(1)
    first, second = table(rng, 15, 400), table(rng, 250, 400)
    calls = stub({4.0: first, 8.0: second})
    img = np.zeros((64, 64), np.uint8)
    m, rec = match_on_demand(img, img, {"escalate_min_inliers": 100})
    assert m is second and calls == [4.0, 8.0]
    assert rec["escalated"] and [lv["max_tilt"] for lv in rec["levels"]] == [4.0, 8.0]
    assert rec["levels"][0]["inliers"] < 100 <= rec["levels"][1]["inliers"]


def test_escalation_off_matches_once(stub):
    rng = np.random.default_rng(2)
    first = table(rng, 5, 400)
    calls = stub({4.0: first})
    img = np.zeros((64, 64), np.uint8)
    m, rec = match_on_demand(img, img, {"escalate": False})
    assert m is first and calls == [4.0] and rec["levels"][0]["inliers"] is None


def test_dominant_inliers_counts_the_plane():
    rng = np.random.default_rng(3)
    t = table(rng, 120, 200)
    assert 110 <= dominant_inliers(t.x1, t.x2) <= 140
    assert dominant_inliers(t.x1[:3], t.x2[:3]) == 0


def test_matchset_keeps_the_record(tmp_path):
    from hafpipe.io.runfiles import MatchSet

    rec = {"escalated": True, "min_inliers": 100,
           "levels": [{"max_tilt": 4.0, "matches": 9, "inliers": 3}]}
    n = 5
    ms = MatchSet(x1=np.zeros((n, 2)), x2=np.ones((n, 2)), A=np.full((n, 2, 2), np.nan),
                  ratio=np.zeros(n), size1=np.full(n, np.nan), labels=np.full(n, -1),
                  source="asift", on_demand=rec, fingerprint="x")
    assert MatchSet.load(ms.save(tmp_path / "m.npz")).on_demand == rec
    plain = MatchSet(x1=np.zeros((n, 2)), x2=np.ones((n, 2)), A=np.full((n, 2, 2), np.nan),
                     ratio=np.zeros(n), size1=np.full(n, np.nan), labels=np.full(n, -1),
                     source="file", fingerprint="x")
    assert MatchSet.load(plain.save(tmp_path / "p.npz")).on_demand is None
