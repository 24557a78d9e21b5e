"""Configuration: stage defaults ← preset (TOML) ← command-line overrides.

Configuration flows one way: :data:`DEFAULTS` holds every threshold and
option of every stage; a preset file from ``configs/`` (or any TOML path) is
merged over them; explicit overrides (``section.key=value``) are merged last;
the result is validated (unknown sections/keys and wrong types are errors)
and saved beside the outputs as ``config.resolved.json``. Nothing is read
from the environment; seeds have fixed defaults.
"""
from __future__ import annotations

import copy
import tomllib
from pathlib import Path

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
        "render_3d": True,
        "image_size": [1024, 768],
    },
}


def _check_type(section, key, value, default):
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, (int, float)):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    elif isinstance(default, list):
        ok = isinstance(value, list)
    else:
        ok = isinstance(value, type(default))
    if not ok:
        raise InputError(
            f"config {section}.{key}: expected {type(default).__name__}, got {value!r}")


def merge(base: dict, override: dict, origin: str) -> dict:
    """Merge ``override`` over ``base`` (both section → key → value), validating."""
    out = copy.deepcopy(base)
    for section, values in override.items():
        if section not in DEFAULTS:
            raise InputError(f"{origin}: unknown config section [{section}] "
                             f"(known: {', '.join(DEFAULTS)})")
        if not isinstance(values, dict):
            raise InputError(f"{origin}: [{section}] must be a table")
        for key, value in values.items():
            if key not in DEFAULTS[section]:
                raise InputError(f"{origin}: unknown option {section}.{key}")
            _check_type(section, key, value, DEFAULTS[section][key])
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
            raise InputError(f"override {item!r} must look like section.key=value")
        lhs, rhs = item.split("=", 1)
        section, key = lhs.strip().split(".", 1)
        try:
            value = tomllib.loads(f"v = {rhs}")["v"]
        except tomllib.TOMLDecodeError:
            value = rhs
        cfg = merge(cfg, {section: {key: value}}, f"override {item!r}")
    return cfg
