"""``hafpipe bench sample-noise``: the noisy copies of the sample (seeded,
the requested σ, clipped to 8 bits), and a tiny run at two levels whose
σ = 0 row must reproduce the sample's exact truth (every plane found, no
spurious plane, sub-degree normals, sub-pixel H by every method)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from hafpipe.bench import sample_noise
from hafpipe.cli import main as hafpipe_main
from hafpipe.datasets.sample import read_sample
from hafpipe.errors import InputError
from hafpipe.io.images import read_image

FAST = ("match.max_tilt=2.0",)


def test_noisy_images_are_seeded_and_have_the_sigma(tmp_path):
    sp = read_sample()
    assert sample_noise.noisy_images(sp, 0.0, tmp_path / "a") == (sp.image1, sp.image2)
    a1, a2 = sample_noise.noisy_images(sp, 5.0, tmp_path / "a")
    b1, _ = sample_noise.noisy_images(sp, 5.0, tmp_path / "b")
    c1, _ = sample_noise.noisy_images(sp, 5.0, tmp_path / "c", seed=1)
    orig = read_image(sp.image1)[1].astype(float)
    na, nb, nc = (read_image(p)[1].astype(float) for p in (a1, b1, c1))
    assert np.array_equal(na, nb) and not np.array_equal(na, nc)
    d = (na - orig)[(orig > 20) & (orig < 235)]           # away from the clipping
    assert abs(d.std() - 5.0) < 0.2 and abs(d.mean()) < 0.1
    assert not np.array_equal(read_image(a2)[1], read_image(sp.image2)[1])
    with pytest.raises(InputError, match="noise levels"):
        sample_noise.evaluate([-1.0], runs_dir=tmp_path)


@pytest.mark.slow
def test_run_at_two_levels(tmp_path):
    out = tmp_path / "bench"
    hafpipe_main(["bench", "sample-noise", "--levels", "0,8", "--out", str(out)]
                 + [a for o in FAST for a in ("--set", o)])
    doc = json.loads((out / "sample_noise.json").read_text())
    s0, s8 = doc["summary"]["0"], doc["summary"]["8"]
    assert s0["found"] == 3 and s0["spurious"] == 0
    assert s0["mean_normal_error_deg"] < 1.0
    for m, e in s0["mean_h_error_px"].items():
        assert e is not None and e < 1.0, m
    assert s8["found"] >= 2 and s8["error"] is None         # noise costs accuracy, not the run
    md = (out / "sample_noise.md").read_text()
    assert "image-noise levels" in md and "--levels 0,8" in md
