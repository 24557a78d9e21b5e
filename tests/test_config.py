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


# --------------------------------------------------------------------------- #
# every option's type and range, checked at load time (issue 11)
# --------------------------------------------------------------------------- #
from hafpipe.config import OPTIONS, option_range, validate_config  # noqa: E402

SAMPLES = CONFIGS.parent / "data_samples"
DOCS = CONFIGS.parent / "docs" / "config.md"

#: (override, the key the message must name, a fragment of the reason)
REJECTED = [
    ("estimate.confidence=1.0", "estimate.confidence = 1.0", "must be in (0, 1)"),
    ("estimate.confidence=0", "estimate.confidence = 0", "must be in (0, 1)"),
    ("estimate.confidence=1.5", "estimate.confidence = 1.5", "must be in (0, 1)"),
    ("fundamental.threshold=-1", "fundamental.threshold = -1", "must be > 0"),
    ("estimate.max_iterations=0", "estimate.max_iterations = 0", "integer in [1,"),
    ("estimate.threshold=nan", "estimate.threshold = nan", "finite"),
    ("fundamental.threshold=nan", "fundamental.threshold = nan", "finite"),
    ("segment.threshold=inf", "segment.threshold = inf", "finite"),
    ("segment.threshold=-1", "segment.threshold = -1", "must be > 0"),
    ("segment.thresold=3", "segment.thresold", "unknown option"),
    ("segmnt.threshold=3", "[segmnt]", "unknown config section"),
    ("estimate.threshold=abc", 'estimate.threshold = "abc"', "must be a number"),
    ("estimate.threshold='2'", 'estimate.threshold = "2"', "must be a number"),
    ("estimate.threshold=true", "estimate.threshold = true", "must be a number"),
    ("estimate.max_iterations=true", "estimate.max_iterations = true", "must be an integer"),
    ("segment.max_planes=2.5", "segment.max_planes = 2.5", "must be an integer"),
    ("segment.use_fundamental_inliers=1", "segment.use_fundamental_inliers = 1", "true or false"),
    ("estimate.methods=[]", "estimate.methods = []", "non-empty"),
    ('estimate.methods=["ha","nope"]', "estimate.methods", "unknown method 'nope'"),
    ("estimate.threshold=1e308", "estimate.threshold = 1e+308", "finite"),
    ("match.max_tilt=0.5", "match.max_tilt = 0.5", "in [1, 16]"),
    ("match.seed=-1", "match.seed = -1", "integer in [0,"),
    ("segment.seed=-1", "segment.seed = -1", "integer ≥ 0"),
    ("segment.method=nope", 'segment.method = "nope"', "one of ha, dlt, haf, 3pt"),
    ("affine.sources=[]", "affine.sources = []", "non-empty"),
    ('affine.sources=["asift","sift"]', "affine.sources", '"sift" is none of'),
    ("affine.refine_radius_max=5", "affine.refine_radius_max = 5", "≥ affine.refine_radius_min"),
    ("normals.from_method=dlt", 'normals.from_method = "dlt"', "one of estimate.methods"),
    ("render.image_size=[0,768]", "render.image_size = [0, 768]", "in [16, 8192]"),
    ("cameras.K1=[[1,0,0],[0,1,0],[0,0,0]]", "cameras.K1", "invertible"),
    ("cameras.K1=[1,2,3]", "cameras.K1 = [1, 2, 3]", "3×3"),
    ("cameras.t=[1,0,0]", "cameras.t = [1, 0, 0]", "needs cameras.K1"),
]


def snapshot(folder: Path) -> dict:
    """Every file under ``folder``: its bytes and modification time."""
    return {p.relative_to(folder): (p.read_bytes(), p.stat().st_mtime_ns)
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture
def run_folder(tmp_path):
    """A run folder holding (stand-ins for) an earlier run's files."""
    out = tmp_path / "run"
    (out / "render").mkdir(parents=True)
    for name in ("fundamental.npz", "estimates.json", "config.resolved.json", "inputs.json",
                 "render/render.json"):
        (out / name).write_bytes(b"earlier run: must stay as it is")
    return out


def cli(capsys, *argv):
    """``hafpipe.cli.main(argv)``: (exit code, stdout, stderr)."""
    from hafpipe.cli import main

    try:
        main(list(argv))
        code = 0
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code, err, key, reason):
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("hafpipe: error: ") and "Traceback" not in err
    assert key in lines[0] and reason in lines[0], lines[0]


@pytest.mark.parametrize("override, key, reason", REJECTED, ids=[r[0] for r in REJECTED])
def test_run_refuses_a_bad_option_before_writing_anything(override, key, reason, run_folder,
                                                          capsys):
    before = snapshot(run_folder)
    code, _, err = cli(capsys, "-q", "run", str(SAMPLES / "corner_1.png"),
                       str(SAMPLES / "corner_2.png"), "--out", str(run_folder),
                       "--set", override)
    assert_one_line_error(code, err, key, reason)
    assert snapshot(run_folder) == before


@pytest.mark.parametrize("command, override, key, reason", [
    ("fundamental", "fundamental.threshold=-1", "fundamental.threshold = -1", "> 0"),
    ("estimate", "estimate.confidence=1.0", "estimate.confidence = 1.0", "(0, 1)"),
    ("estimate", "estimate.max_iterations=0", "estimate.max_iterations = 0", "[1,"),
    ("segment", "segment.threshold=-1", "segment.threshold = -1", "> 0"),
])
def test_stage_commands_refuse_a_bad_option_before_writing_anything(command, override, key,
                                                                     reason, run_folder, capsys):
    before = snapshot(run_folder)
    code, _, err = cli(capsys, "-q", command, "--out", str(run_folder), "--set", override)
    assert_one_line_error(code, err, key, reason)
    assert snapshot(run_folder) == before


def test_a_bad_preset_file_names_itself_and_the_key(tmp_path, run_folder, capsys):
    preset = tmp_path / "mine.toml"
    preset.write_text("[estimate]\nconfidence = 1.0\n")
    before = snapshot(run_folder)
    code, _, err = cli(capsys, "-q", "run", str(SAMPLES / "corner_1.png"),
                       str(SAMPLES / "corner_2.png"), "--out", str(run_folder),
                       "--config", str(preset))
    assert_one_line_error(code, err, "estimate.confidence = 1.0", "must be in (0, 1)")
    assert str(preset) in err
    assert snapshot(run_folder) == before
    preset.write_text("[estimate]\nconfidence = nan\n")
    with pytest.raises(InputError, match=r"mine\.toml: estimate\.confidence = nan: .*finite"):
        load_config(preset)
    preset.write_text("estimate = 3\n")
    with pytest.raises(InputError, match=r"\[estimate\] must be a table"):
        load_config(preset)


def test_options_table_covers_every_option_and_accepts_the_defaults():
    assert {s: set(o) for s, o in OPTIONS.items()} == {s: set(o) for s, o in DEFAULTS.items()}
    for section, options in DEFAULTS.items():
        for key, value in options.items():
            assert OPTIONS[section][key].check(value) is None, (section, key)
    assert validate_config(load_config()) == DEFAULTS


@pytest.mark.parametrize("override", [
    "estimate.confidence=0.5", "segment.confidence=1.0", "segment.threshold=3",
    "fundamental.confidence=0.99", "estimate.max_iterations=1", "match.max_tilt=16",
    "match.max_image_side=0", "match.max_image_side=16", "affine.refine_min_ncc=-1",
    "segment.min_support_fraction=0", "affine.refine_radius_max=10",
    'normals.from_method="ha"', "normals.from_method=haf", 'affine.sources=["refined"]',
    "cameras.K1=[[500,0,320],[0,500,240],[0,0,1]]",
    "render.image_size=[16,8192]", "estimate.affine_source=refined",
])
def test_values_at_the_edges_of_the_ranges_load(override):
    load_config(None, [override])


def test_calibration_in_the_config_is_checked_as_a_whole():
    K = "[[500,0,320],[0,500,240],[0,0,1]]"
    R = "[[0.8,-0.6,0],[0.6,0.8,0],[0,0,1]]"
    cfg = load_config(None, [f"cameras.K1={K}", f"cameras.R={R}", "cameras.t=[1,0,0]"])
    assert cfg["cameras"]["t"] == [1, 0, 0]
    for bad, match in (([f"cameras.K1={K}", f"cameras.R={R}"], "cameras.R .*needs cameras.t"),
                       ([f"cameras.K1={K}", "cameras.t=[1,0,0]"], "cameras.t .*needs cameras.R"),
                       ([f"cameras.K1={K}", "cameras.R=[[2,0,0],[0,1,0],[0,0,1]]",
                         "cameras.t=[1,0,0]"], "must be a rotation"),
                       ([f"cameras.K1={K}", f"cameras.R={R}", "cameras.t=[0,0,0]"],
                        "centres coincide"),
                       ([f"cameras.K1={K}", "cameras.K2=[[1,0,0],[0,1,0],[0,0,nan]]"],
                        "cameras.K2 .*finite")):
        with pytest.raises(InputError, match=match):
            load_config(None, bad)


def test_validate_config_checks_a_dict_built_by_hand():
    cfg = load_config()
    cfg["estimate"]["confidence"] = 1.0
    with pytest.raises(InputError, match=r"estimate\.confidence = 1\.0: must be in \(0, 1\)"):
        validate_config(cfg)
    cfg = load_config()
    del cfg["segment"]["seed"]
    with pytest.raises(InputError, match=r"segment\.seed is missing"):
        validate_config(cfg)
    cfg = load_config()
    del cfg["render"]
    with pytest.raises(InputError, match=r"\[render\] is missing"):
        validate_config(cfg)
    with pytest.raises(InputError, match="unknown config section"):
        validate_config({**load_config(), "extra": {}})
    with pytest.raises(InputError, match="mapping"):
        validate_config([])


def test_choices_are_the_ones_the_stages_know():
    from hafpipe.features.match_config import METHODS as MATCH_METHODS
    from hafpipe.methods import AC_SOURCES
    from hafpipe.robust.loss import LOSSES
    from hafpipe.solvers import SOLVERS
    from hafpipe.stages.fundamental import METHODS as F_METHODS

    assert set(OPTIONS["match"]["method"].names) == set(MATCH_METHODS)
    assert set(OPTIONS["fundamental"]["method"].names) == set(F_METHODS)
    assert set(OPTIONS["segment"]["method"].names) == set(SOLVERS)
    assert set(OPTIONS["estimate"]["scoring"].names) == set(LOSSES)
    assert set(OPTIONS["affine"]["sources"].names) == set(AC_SOURCES)
    for section in ("estimate", "normals"):
        assert set(OPTIONS[section]["affine_source"].names) == {*AC_SOURCES, "auto"}


#: Values probing each [match] option's range: the config's table and
#: MatchConfig's own checks must agree on them.
MATCH_PROBES = (-1, 0, 0.5, 1, 1.0, 1.5, 2, 3, 8, 15, 16, 16.5, 17, 2**31, float("nan"),
                float("inf"), True, "x", "sift", "asift", [])


@pytest.mark.parametrize("key", sorted(DEFAULTS["match"]))
def test_match_ranges_agree_with_match_config(key):
    from hafpipe.features.match_config import MatchConfig

    for value in MATCH_PROBES:
        ours = OPTIONS["match"][key].check(value) is None
        try:
            MatchConfig.from_dict({key: value})
            theirs = True
        except InputError:
            theirs = False
        if key == "seed" and value == 2**31:   # cv2.setRNGSeed takes a C int: ours is stricter
            assert not ours
            continue
        assert ours == theirs, (key, value, ours, theirs)


def test_docs_state_every_options_range():
    text = DOCS.read_text()
    for section, options in DEFAULTS.items():
        table = text.split(f"`[{section}]`\n", 1)[1].split("\n\n`[", 1)[0]
        for key in options:
            rows = [r for r in table.splitlines() if r.startswith(f"| `{key}` |")]
            assert len(rows) == 1, (section, key)
            assert rows[0].rstrip().endswith(f"| {option_range(section, key)} |"), rows[0]
