"""The one thread setting (hafpipe.threads, ``hafpipe -j``): applied everywhere, and
results that do not depend on it (parallel matching / correction = serial)."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from hafpipe import threads as threads_mod
from hafpipe.errors import InputError
from hafpipe.features import asift, matching
from hafpipe.features.match_config import MatchConfig

from test_asift import CFG, similarity_perspective, warp_pair


@pytest.fixture
def restore_threads():
    before = threads_mod._threads, cv2.getNumThreads()
    yield
    threads_mod.set_threads(before[0])
    cv2.setNumThreads(before[1])


def test_set_threads_reaches_opencv_the_blas_and_hafpipe(restore_threads):
    from threadpoolctl import threadpool_info

    assert threads_mod.set_threads(1) == 1
    assert cv2.getNumThreads() == 1 and threads_mod.threads() == 1
    assert all(p["num_threads"] == 1 for p in threadpool_info())
    n = threads_mod.set_threads(None)
    assert n == threads_mod.available_cores() == threads_mod.threads() >= 1


@pytest.mark.parametrize("bad", [0, -2, 1.5, True, "2"])
def test_bad_thread_count_is_an_input_error(bad):
    with pytest.raises(InputError, match="threads must be an integer"):
        threads_mod.set_threads(bad)


def test_cli_option_sets_the_threads(monkeypatch):
    from hafpipe.cli.app import cli

    seen = []
    monkeypatch.setattr(threads_mod, "set_threads", lambda n=None: seen.append(n) or 1)
    # A group option before any command; `bench --help` is cheap.
    res = CliRunner().invoke(cli, ["-j", "3", "bench", "--help"])
    assert res.exit_code == 0, res.output
    assert seen == [3]
    res = CliRunner().invoke(cli, ["-j", "0", "bench", "--help"])
    assert res.exit_code == 2 and "-j" in res.output


@pytest.fixture(scope="module")
def pair():
    img1, img2, _ = warp_pair(similarity_perspective)
    return img1, img2


def _match_with(n, img1, img2):
    threads_mod.set_threads(n)
    return asift.match(img1, img2, CFG)


def test_matching_on_one_thread_equals_two_and_four(pair, restore_threads):
    ref = _match_with(1, *pair)
    assert len(ref) > 100
    for n in (2, 4):
        m = _match_with(n, *pair)
        for name in ("x1", "x2", "A", "ratio", "distance", "view1", "view2", "idx1", "idx2",
                     "repeats"):
            assert np.array_equal(getattr(m, name), getattr(ref, name)), (n, name)


def test_flann_search_in_blocks_equals_one_call(restore_threads, monkeypatch):
    rng = np.random.default_rng(3)
    train = rng.integers(0, 120, (3000, 128)).astype(np.float32)
    query = rng.integers(0, 120, (2500, 128)).astype(np.float32)
    cfg = MatchConfig()
    threads_mod.set_threads(1)
    ref = matching._flann_knn(train, query, 4, cfg)
    monkeypatch.setattr(matching, "_QUERIES_PER_TASK", 100)
    threads_mod.set_threads(3)
    got = matching._flann_knn(train, query, 4, cfg)
    assert np.array_equal(got[0], ref[0]) and np.array_equal(got[1], ref[1])


def test_tilted_scale_matching_on_one_thread_equals_two(pair, restore_threads):
    cfg = MatchConfig(max_tilt=2.0, tilted_scale=0.5)
    threads_mod.set_threads(1)
    ref = asift.match(*pair, cfg)
    assert len(ref) > 100
    threads_mod.set_threads(2)
    m = asift.match(*pair, cfg)
    for name in ("x1", "x2", "A", "ratio", "distance", "view1", "view2", "idx1", "idx2",
                 "repeats"):
        assert np.array_equal(getattr(m, name), getattr(ref, name)), name
