"""Configuration: presets, overrides, validation."""
import tomllib
from pathlib import Path

import pytest

from hafpipe.config import DEFAULTS, load_config
from hafpipe.errors import InputError

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def test_default_preset_lists_every_option_with_its_default():
    data = tomllib.loads((CONFIGS / "default.toml").read_text())
    assert data == DEFAULTS


@pytest.mark.parametrize("preset", sorted(p.stem for p in CONFIGS.glob("*.toml")))
def test_every_preset_loads(preset):
    cfg = load_config(preset)
    assert set(cfg) == set(DEFAULTS)


def test_overrides_are_typed_and_validated():
    cfg = load_config("fast", ["segment.threshold=2.5", 'estimate.methods=["ha"]'])
    assert cfg["segment"]["threshold"] == 2.5 and cfg["estimate"]["methods"] == ["ha"]
    assert cfg["match"]["max_tilt"] == 2.0
    for bad in ("segment.nope=1", "nosuch.key=1", "segment.threshold='x'", "threshold=1"):
        with pytest.raises(InputError):
            load_config(None, [bad])


def test_bad_preset_files(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_config("does-not-exist")
    bad = tmp_path / "bad.toml"
    bad.write_text("[segment\nthreshold = 1")
    with pytest.raises(InputError, match="TOML"):
        load_config(bad)
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("[segment]\nthreshhold = 1\n")
    with pytest.raises(InputError, match="threshhold"):
        load_config(unknown)
