"""Configuration: stage defaults ← preset (TOML) ← command-line overrides.

Configuration flows one way: :data:`DEFAULTS` holds every threshold and
option of every stage; a preset file from ``configs/`` (or any TOML path) is
merged over them; explicit overrides (``section.key=value``) are merged last.
Every value is checked as it is merged, and the whole as it is loaded —
before any stage runs or writes: unknown sections and options, wrong types
(a string or a bool where a number is meant, a float where an integer is),
NaN/inf, and values out of the range :data:`OPTIONS` declares beside
:data:`DEFAULTS` are :class:`~hafpipe.errors.InputError` s whose one-line
message names the key (``estimate.confidence = 1.0: must be in (0, 1)``).
The result is saved beside the outputs as ``config.resolved.json``. Nothing
is read from the environment; seeds have fixed defaults.
"""
from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path

import numpy as np

from .config_checks import (INT32_MAX, Choice, Flag, Integer, Matrix, MethodList, Names,
                            Number, Size, Text, show)
from .errors import InputError


def _match_defaults() -> dict:
    from dataclasses import asdict

    from .features.asift import MatchConfig

    return asdict(MatchConfig())


#: Every option of every stage, with its default. Documented in docs/config.md.
DEFAULTS: dict[str, dict] = {
    "cameras": {
        # Calibration when no .P files are given: intrinsics, and optionally the
        # pose of camera 2 relative to camera 1 (X2 = R X1 + t). With K only,
        # R and t come from the essential matrix (t up to scale).
        "K1": [],                 # 3×3 nested list, or [] (uncalibrated)
        "K2": [],                 # [] = same as K1
        "R": [],
        "t": [],
    },
    # every field of hafpipe.features.asift.MatchConfig (see docs/config.md)
    "match": _match_defaults(),
    "fundamental": {
        "method": "magsac",       # magsac | ransac8 (paper's RANSAC 8-point); cameras if given
        "threshold": 1.0,         # px, Sampson distance
        "confidence": 0.999,
        "max_iterations": 10000,
        "model": "auto",          # scene model: auto (decided from the matches) | planar | general
        "planar_threshold": 3.0,  # px: transfer error of the dominant homography's inliers
        "planar_share": 0.85,     # planar when one H explains this share of F's inliers
    },
    "segment": {
        "method": "ha",           # solver for plane hypotheses: ha | dlt | haf | 3pt
        "threshold": 3.0,         # px, transfer error of a plane inlier
        "min_support": 20,        # smallest plane (points)
        "min_support_fraction": 0.03,  # …and at least this share of the matches
        "max_planes": 8,
        "max_iterations": 5000,
        "confidence": 0.999,
        "use_fundamental_inliers": True,  # segment only F-consistent matches
        "merge": True,            # reassign to the nearest plane, merge planes split in two
        "assign_threshold": 0.0,  # px for the reassignment (0 = threshold)
        "merge_min_mixing": 0.5,  # merge two planes one H explains if this interleaved
        "merge_label_cost": 1.0,  # …or if one H costs < this × min_support outliers more (0: off)
        "spatial_weight": 0.06,   # Potts weight of disagreeing neighbours (0: nearest plane)
        "spatial_neighbours": 16,  # k of the joint (x1, x2) k-NN graph of both spatial rules
        "min_coherence": 0.5,     # share of a plane's inliers its largest connected part holds
        "seed": 0,
    },
    "affine": {
        "sources": ["delaunay", "asift"],  # delaunay | asift | refined
        "max_edge_factor": 4.0,   # Delaunay: drop triangles with an edge > factor × median
        "delaunay_grid_px": 0.0,  # > 0: Delaunay on points thinned to this grid (0 = paper's)
        "refine_patch_radius": 15.0,  # px, refinement patch half-size when the scale is unknown
        "refine_radius_scale": 4.0,   # patch half-size = this × keypoint diameter (0: fixed)
        "refine_radius_min": 10.0,    # px, clip of the scaled half-size
        "refine_radius_max": 25.0,
        "refine_min_ncc": 0.8,    # reject refined ACs below this NCC
        "epipolar": True,         # make refined ACs consistent with F
    },
    "estimate": {
        "methods": ["opencv", "magsac", "3pt", "ha", "haf"],
        "affine_source": "auto",  # delaunay | asift | refined | auto (best available)
        "threshold": 2.0,         # px, RANSAC inlier threshold
        "scoring": "magsac",      # hafpipe's RANSAC loss: msac | magsac (MAGSAC++)
        "magsac_cutoff": 5.0,     # MAGSAC++ residual cut-off, × threshold (authors' 10 px)
        "lo_fit": "joint",        # LO fits: joint (points + affines) | points (alone)
        "confidence": 0.999,
        "max_iterations": 5000,
        "normalize": True,
        "refine": True,
        "quality_weights": False,  # weight each AC's rows by its quality (NCC of refined ACs)
        "rhe_patch_size": 61,     # px, RHE photo-consistency patch (paper: 60–120)
        "rhe_max_edges": 200,     # RHE: Delaunay edges tried per plane (seeded subsample)
        "rhe_min_edge_px": 20.0,  # RHE: shortest edge used (short ones fix the plane poorly)
        "seed": 0,
    },
    "normals": {
        "from_method": "auto",    # estimate method whose H gives the plane normal (auto: best)
        "affine_source": "auto",  # ACs for the per-point normals (auto: best available)
    },
    "render": {
        "overlays": True,
        "export_3d": True,
        # Off by default: the off-screen VTK picture (scene.png) costs 3–5 s a run
        # (pyvista's import, the EGL context, the first render; docs/bench/speed.md),
        # the report has an interactive 3D view; --set render.render_3d=true asks for it.
        "render_3d": False,
        "image_size": [1024, 768],
        "overlay_max_side": 2000,  # px: overlays drawn with each image's longer side ≤ this (0: full)
    },
    "memory": {
        # Refuse a stage whose estimated memory exceeds this (MiB); 0 = the memory
        # available when the stage starts (MemAvailable). In no fingerprint.
        "max_mb": 0,
    },
}


# --------------------------------------------------------------------------- #
# What each option accepts
# --------------------------------------------------------------------------- #
_POSITIVE = Number(0.0, low_open=True)
_NON_NEGATIVE = Number(0.0)
_UNIT = Number(0.0, 1.0)
_AUTO_SOURCE = Choice(("delaunay", "asift", "refined", "auto"))

#: What every option accepts (the same keys as :data:`DEFAULTS`); checked
#: when the configuration is loaded, before anything is written. The
#: ``[match]`` entries mirror :class:`hafpipe.features.asift.MatchConfig`'s
#: own checks (which also run, as a backstop). docs/config.md states them.
OPTIONS: dict[str, dict] = {
    "cameras": {"K1": Matrix((3, 3)), "K2": Matrix((3, 3)), "R": Matrix((3, 3)),
                "t": Matrix((3,))},
    "match": {
        "method": Choice(("asift", "sift")),
        "max_tilt": Number(1.0, 16.0),
        "tilt_step": Number(1.0, low_open=True),
        "roll_step": _POSITIVE,
        "n_features": Integer(0),
        "contrast_threshold": _NON_NEGATIVE,
        "tilted_scale": Number(0.0, 1.0, low_open=True),
        "ratio": Number(0.0, 1.0, low_open=True),
        "ratio_neighbours": Integer(2),
        "same_point_radius": _NON_NEGATIVE,
        "mutual": Flag(),
        "dedup_radius": _NON_NEGATIVE,
        "flann_trees": Integer(1),
        "flann_checks": Integer(1),
        "seed": Integer(0, INT32_MAX),
        "max_image_side": Integer(16, or_zero=True),
        "escalate": Flag(),
        "escalate_min_inliers": Integer(0),
        "escalate_max_tilt": Number(1.0, 16.0),
        "escalate_rootsift": Flag(),
        "escalate_fginn_radius": _NON_NEGATIVE,
        "escalate_keep": Choice(("inliers", "all")),
        "escalate_keep_px": _POSITIVE,
    },
    "fundamental": {
        "method": Choice(("magsac", "ransac8")),
        "threshold": _POSITIVE,
        "confidence": Number(0.0, 1.0, low_open=True, high_open=True),
        "max_iterations": Integer(1, INT32_MAX),
        "model": Choice(("auto", "planar", "general")),
        "planar_threshold": _POSITIVE,
        "planar_share": _UNIT,
    },
    "segment": {
        "method": Choice(("ha", "dlt", "haf", "3pt")),
        "threshold": _POSITIVE,
        "min_support": Integer(1),
        "min_support_fraction": _UNIT,
        "max_planes": Integer(1),
        "max_iterations": Integer(1),
        "confidence": Number(0.0, 1.0, low_open=True),
        "use_fundamental_inliers": Flag(),
        "merge": Flag(),
        "assign_threshold": _NON_NEGATIVE,
        "merge_min_mixing": _UNIT,
        "merge_label_cost": _NON_NEGATIVE,
        "spatial_weight": _NON_NEGATIVE,
        "spatial_neighbours": Integer(1),
        "min_coherence": _UNIT,
        "seed": Integer(0),
    },
    "affine": {
        "sources": Names(("delaunay", "asift", "refined")),
        "max_edge_factor": _POSITIVE,
        "delaunay_grid_px": _NON_NEGATIVE,
        "refine_patch_radius": Number(2.0),
        "refine_radius_scale": _NON_NEGATIVE,
        "refine_radius_min": Number(2.0),
        "refine_radius_max": Number(2.0),
        "refine_min_ncc": Number(-1.0, 1.0),
        "epipolar": Flag(),
    },
    "estimate": {
        "methods": MethodList(),
        "affine_source": _AUTO_SOURCE,
        "threshold": _POSITIVE,
        "scoring": Choice(("magsac", "msac")),
        "magsac_cutoff": Number(1.0),
        "lo_fit": Choice(("joint", "points")),
        "confidence": Number(0.0, 1.0, low_open=True, high_open=True),
        "max_iterations": Integer(1, INT32_MAX),
        "normalize": Flag(),
        "refine": Flag(),
        "quality_weights": Flag(),
        "rhe_patch_size": Integer(3),
        "rhe_max_edges": Integer(1),
        "rhe_min_edge_px": _NON_NEGATIVE,
        "seed": Integer(0),
    },
    "normals": {
        "from_method": Text(),   # auto or an entry of estimate.methods: _cross_check
        "affine_source": _AUTO_SOURCE,
    },
    "render": {"overlays": Flag(), "export_3d": Flag(), "render_3d": Flag(),
               "image_size": Size(), "overlay_max_side": Integer(16, or_zero=True)},
    "memory": {"max_mb": Integer(1, or_zero=True)},
}

#: Range texts that say more than the validator's own ``text``.
_TEXTS = {
    ("normals", "from_method"): "auto, or an entry of estimate.methods",
    ("affine", "refine_radius_max"): "≥ refine_radius_min",
    ("estimate", "magsac_cutoff"): "≥ 1 (× threshold, finite)",
    ("cameras", "K1"): "[] or invertible 3×3 nested list",
    ("cameras", "K2"): "[] or invertible 3×3 nested list (needs K1)",
    ("cameras", "R"): "[] or rotation 3×3 nested list (with t, needs K1)",
    ("cameras", "t"): "[] or 3 numbers, not all 0 (with R)",
}


def option_range(section: str, key: str) -> str:
    """What ``section.key`` accepts, in words (as docs/config.md states it)."""
    return _TEXTS.get((section, key), OPTIONS[section][key].text)


def _fail(section, key, value, reason, origin=None):
    where = f"{origin}: " if origin else ""
    raise InputError(f"{where}{section}.{key} = {show(value)}: {reason}")


def check_option(section: str, key: str, value, origin: str | None = None) -> None:
    """Check one option's value on its own (:data:`OPTIONS`).

    Raises
    ------
    InputError
        An unknown section or option, or a value of the wrong type or out of
        range; the one-line message names the key (``estimate.confidence =
        1.0: must be in (0, 1)``), after ``origin`` (a file) when given.
    """
    where = f"{origin}: " if origin else ""
    if section not in DEFAULTS:
        raise InputError(f"{where}unknown config section [{section}] "
                         f"(known: {', '.join(DEFAULTS)})")
    if key not in DEFAULTS[section]:
        raise InputError(f"{where}unknown option {section}.{key} "
                         f"(known: {', '.join(DEFAULTS[section])})")
    reason = OPTIONS[section][key].check(value)
    if reason:
        _fail(section, key, value, reason, origin)


def _cross_check(cfg: dict) -> None:
    """The checks that read several options (or the method registry)."""
    cam = cfg["cameras"]
    for key in ("K1", "K2"):
        if cam[key] and abs(np.linalg.det(np.asarray(cam[key], dtype=np.float64))) < 1e-12:
            _fail("cameras", key, cam[key], "must be invertible")
    for key in ("K2", "R", "t"):
        if cam[key] and not cam["K1"]:
            _fail("cameras", key, cam[key], "needs cameras.K1")
    if bool(cam["R"]) != bool(cam["t"]):
        key = "R" if cam["R"] else "t"
        _fail("cameras", key, cam[key], f"needs cameras.{'t' if key == 'R' else 'R'} too")
    if cam["R"]:
        R = np.asarray(cam["R"], dtype=np.float64)
        if np.abs(R @ R.T - np.eye(3)).max() > 1e-3 or np.linalg.det(R) < 0:
            _fail("cameras", "R", cam["R"], "must be a rotation (R Rᵀ = I, det R = +1)")
        if not np.any(np.asarray(cam["t"], dtype=np.float64)):
            _fail("cameras", "t", cam["t"], "must not be 0 (the cameras' centres coincide)")
    aff = cfg["affine"]
    if aff["refine_radius_max"] < aff["refine_radius_min"]:
        _fail("affine", "refine_radius_max", aff["refine_radius_max"],
              f"must be ≥ affine.refine_radius_min ({show(aff['refine_radius_min'])})")
    est = cfg["estimate"]
    if not math.isfinite(est["magsac_cutoff"] * est["threshold"]):
        _fail("estimate", "threshold", est["threshold"],
              f"× estimate.magsac_cutoff ({show(est['magsac_cutoff'])}) must be finite")
    from .features.asift import MatchConfig
    from .stages.estimate import parse_methods

    specs = [str(s) for s in parse_methods(est)]   # InputError names estimate.methods
    want = cfg["normals"]["from_method"]
    if want != "auto":
        from .methods import parse_method

        try:
            ok = isinstance(want, str) and str(parse_method(want)) in specs
        except InputError:
            ok = False
        if not ok:
            _fail("normals", "from_method", want,
                  f"must be auto or one of estimate.methods ({', '.join(specs)})")
    MatchConfig.from_dict(cfg["match"])     # backstop: the matcher's own checks


def validate_config(cfg: dict) -> dict:
    """Check a whole configuration: every section and option present and
    known, each value of its type and in its range (:data:`OPTIONS`), and the
    checks across options. :func:`load_config` calls it; a caller that builds
    or edits a configuration dict can call it before running.

    Parameters
    ----------
    cfg : section → option → value, as :func:`load_config` returns.

    Returns
    -------
    ``cfg`` itself.

    Raises
    ------
    InputError
        The first problem, in one line naming the key.
    """
    if not isinstance(cfg, dict):
        raise InputError(f"config must be a mapping of sections, got {type(cfg).__name__}")
    for section, values in cfg.items():
        if section not in DEFAULTS:
            check_option(section, "", None)
        if not isinstance(values, dict):
            raise InputError(f"config [{section}] must be a table")
    for section, options in DEFAULTS.items():
        values = cfg.get(section)
        if values is None:
            raise InputError(f"config section [{section}] is missing")
        missing = [k for k in options if k not in values]
        if missing:
            raise InputError(f"config option {section}.{missing[0]} is missing")
        for key, value in values.items():
            check_option(section, key, value)
    _cross_check(cfg)
    return cfg


def merge(base: dict, override: dict, origin: str | None = None) -> dict:
    """Merge ``override`` over ``base`` (both section → key → value).

    Each value is checked on its own (:func:`check_option`; the message
    starts with ``origin`` when given, e.g. the preset's path); the checks
    across options are :func:`validate_config`'s.
    """
    out = copy.deepcopy(base)
    where = f"{origin}: " if origin else ""
    for section, values in override.items():
        if section not in DEFAULTS:
            check_option(section, "", None, origin)
        if not isinstance(values, dict):
            raise InputError(f"{where}[{section}] must be a table")
        for key, value in values.items():
            check_option(section, key, value, origin)
            out[section][key] = value
    return out


def preset_path(name_or_path: str | Path) -> Path:
    """A TOML path, or the name of a preset in the repository's ``configs/``."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return p
    return Path(__file__).resolve().parent.parent / "configs" / f"{name_or_path}.toml"


def load_config(preset: str | Path | None = None, overrides: list[str] | None = None) -> dict:
    """Resolve the configuration: defaults ← preset ← overrides.

    Parameters
    ----------
    preset : preset name (``configs/<name>.toml``) or a TOML file path.
    overrides : strings ``section.key=value`` (value parsed as TOML, falling
        back to a plain string).

    Returns
    -------
    dict
        Section → option → value, checked by :func:`validate_config`.

    Raises
    ------
    InputError
        A missing or invalid preset file, a malformed override, or an
        invalid option (the message names the key; for a preset, after its
        path).
    """
    cfg = copy.deepcopy(DEFAULTS)
    if preset is not None:
        path = preset_path(preset)
        if not path.is_file():
            raise InputError(f"config not found: {preset}")
        try:
            data = tomllib.loads(path.read_text())
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise InputError(f"{path}: not valid TOML: {exc}") from None
        cfg = merge(cfg, data, str(path))
    for item in overrides or []:
        if "=" not in item or "." not in item.split("=", 1)[0]:
            raise InputError(f"--set {item!r} must look like section.key=value")
        lhs, rhs = item.split("=", 1)
        section, key = lhs.strip().split(".", 1)
        try:
            value = tomllib.loads(f"v = {rhs}")["v"]
        except tomllib.TOMLDecodeError:
            value = rhs
        cfg = merge(cfg, {section: {key: value}})
    return validate_config(cfg)
