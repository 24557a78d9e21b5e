"""Matching on demand: the first matching is kept when its geometry
verifies (a dominant homography with enough inliers), else the pair is
matched again with more simulated tilts; what was tried is recorded
(``matches.npz`` ``on_demand``). Detection and matching are replaced by
stubs returning planted match sets, so the rule is tested without ASIFT's
cost; one test checks on a small image that the escalation's reuse of the
first views gives the full detection."""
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


def features(n_views):
    """A 1-keypoint Features with ``n_views`` simulated views."""
    return asift.Features(np.zeros((1, 2)), np.tile(np.eye(2), (1, 1, 1)),
                          np.ones((1, 128), np.float32), np.zeros(1, np.int32), np.ones(1),
                          np.zeros(1), np.zeros(1), np.ones(n_views), np.zeros(n_views),
                          (64, 64))


@pytest.fixture
def stub(monkeypatch):
    """Detection and matching replaced: detection records (max_tilt,
    skip_views), matching returns the planted table of the config's max_tilt."""
    calls = []

    def install(by_tilt):
        def detect(img, cfg, progress, k, skip_views=0):
            calls.append((cfg.max_tilt, skip_views))
            f = features(cfg.n_tilts + 1)
            return f, f

        def match(p1, p2, cfg, progress, matcher=None):
            return by_tilt[cfg.max_tilt]

        def plain(image1, image2, config=None, progress=None):
            calls.append((config.max_tilt, "match"))
            return by_tilt[config.max_tilt]
        monkeypatch.setattr(asift, "_detect_working", detect)
        monkeypatch.setattr(asift, "_match_working", match)
        monkeypatch.setattr(asift, "match", plain)
        return calls
    return install


def test_reliable_first_matching_is_kept(stub):
    rng = np.random.default_rng(0)
    first = table(rng, 300, 100)
    calls = stub({4.0: first, 8.0: table(rng, 10, 10)})
    img = np.zeros((64, 64), np.uint8)
    m, rec = match_on_demand(img, img, {"escalate_min_inliers": 100, "escalate_max_tilt": 8.0})
    assert m is first and calls == [(4.0, 0), (4.0, 0)]
    assert not rec["escalated"] and rec["levels"][0]["inliers"] >= 290


def test_unverified_matching_escalates_reusing_the_first_views(stub):
    rng = np.random.default_rng(1)
    first, second = table(rng, 15, 400), table(rng, 250, 400)
    calls = stub({4.0: first, 8.0: second})
    img = np.zeros((64, 64), np.uint8)
    m, rec = match_on_demand(img, img, {"escalate_min_inliers": 100, "escalate_max_tilt": 8.0,
                                           "escalate_keep": "all"})
    assert m is second
    # Level 2 detects only the views after level 1's 5 (tilts 1, √2, 2, 2√2, 4).
    assert calls == [(4.0, 0), (4.0, 0), (8.0, 5), (8.0, 5)]
    assert rec["escalated"] and [lv["max_tilt"] for lv in rec["levels"]] == [4.0, 8.0]
    assert rec["levels"][0]["inliers"] < 100 <= rec["levels"][1]["inliers"]
    assert rec["levels"][1]["kept"] == len(second)


def test_escalation_keeps_the_verified_homography_matches(stub):
    rng = np.random.default_rng(4)
    first, second = table(rng, 15, 400), table(rng, 120, 400)
    stub({4.0: first, 8.0: second})
    img = np.zeros((64, 64), np.uint8)
    m, rec = match_on_demand(img, img, {"escalate_min_inliers": 100, "escalate_max_tilt": 8.0})
    on_plane = np.linalg.norm(apply_homography(H, m.x1) - m.x2, axis=1) < 2.0
    # The 120 plane matches, and only the outliers that fall near H by chance.
    assert on_plane.sum() == 120 and len(m) - 120 <= 3
    assert rec["levels"][1]["kept"] == len(m)


def test_escalation_off_matches_once(stub):
    rng = np.random.default_rng(2)
    first = table(rng, 5, 400)
    calls = stub({4.0: first})
    img = np.zeros((64, 64), np.uint8)
    m, rec = match_on_demand(img, img, {"escalate": False})
    assert m is first and calls == [(4.0, "match")] and rec["levels"][0]["inliers"] is None


def test_the_escalated_views_are_the_full_detection():
    """Level 1's keypoints plus level 2's further views are exactly the
    detection at level 2's max_tilt (the same views, the same order)."""
    from hafpipe.features.match_config import MatchConfig
    from hafpipe.features.on_demand import _extend

    rng = np.random.default_rng(5)
    img = (rng.uniform(0, 255, (24, 24)).repeat(6, 0).repeat(6, 1)).astype(np.uint8)
    c1, c2 = MatchConfig(max_tilt=2.0), MatchConfig(max_tilt=4.0)
    first = asift._detect_working(img, c1, None, 0)
    more = asift._detect_working(img, c2, None, 0, skip_views=len(first[0].tilts))
    got = _extend(first, more)[0]
    full = asift._detect_working(img, c2, None, 0)[0]
    assert len(got) == len(full) > 0
    order = np.lexsort((got.xy[:, 1], got.xy[:, 0], got.view))
    ref = np.lexsort((full.xy[:, 1], full.xy[:, 0], full.view))
    np.testing.assert_array_equal(got.view[order], full.view[ref])
    np.testing.assert_allclose(got.xy[order], full.xy[ref], atol=1e-9)
    np.testing.assert_allclose(got.frames[order], full.frames[ref], atol=1e-9)
    np.testing.assert_array_equal(got.tilts, full.tilts)


@pytest.mark.parametrize("threads", [1, 2])
def test_an_escalation_that_adds_no_tilt_level(threads):
    """max_tilt 4 → 5 gives the same tilt levels (step √2): level 2 detects no
    further view, and the features are level 1's."""
    from hafpipe.features.match_config import MatchConfig
    from hafpipe.features.on_demand import _extend
    from hafpipe.threads import set_threads

    rng = np.random.default_rng(6)
    img = (rng.uniform(0, 255, (24, 24)).repeat(6, 0).repeat(6, 1)).astype(np.uint8)
    c1, c2 = MatchConfig(max_tilt=4.0), MatchConfig(max_tilt=5.0)
    assert c1.n_tilts == c2.n_tilts
    set_threads(threads)
    first = asift._detect_working(img, c1, None, 0)
    more = asift._detect_working(img, c2, None, 0, skip_views=len(first[0].tilts))
    assert len(more[0]) == 0
    got = _extend(first, more)[0]
    assert len(got) == len(first[0].xy) > 0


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
