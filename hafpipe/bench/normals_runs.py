"""Pipeline runs of ``hafpipe bench normals`` and the measurements on them.

:func:`ensure_run` runs (or reuses) ``hafpipe run`` on a calibrated pair,
:func:`load_run` reads the run folder, :func:`measure_samples` and
:func:`measure_house` measure the normals of every method and AC source on
the rendered sample and on a Model House pair, :func:`rhe_speed_on_run`
times RHE on a run's real patches.
"""
from __future__ import annotations

import logging
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import HafpipeError, InputError
from ..geometry.normals import (angle_between, normal_from_homography, normals_from_affines,
                                robust_mean_normal)
from ..metrics import mean_transfer_vs_truth
from ..progress import steps_only
from .common import DATA_ROOT, PROJECT_ROOT
from .normals_geometry import (angle_deg, axis_angle_deg, classify_planes, deg, labels_at,
                               long_horizontal_from_lines, match_planes, PlaneMatch,
                               rms_transfer, vertical_from_lines)

log = logging.getLogger(__name__)

#: Homography methods every run estimates (``estimate.methods``).
METHODS = ("opencv", "magsac", "3pt", "ha@delaunay", "ha@asift", "ha@refined",
           "haf@delaunay", "haf@asift", "haf@refined", "rhe", "rhe-min")
#: AC sources every run computes (``affine.sources``).
SOURCES = ("delaunay", "asift", "refined")
#: Configuration every benchmark run gets on top of the preset.
BENCH_OVERRIDES = (
    'affine.sources=["' + '","'.join(SOURCES) + '"]',
    'estimate.methods=["' + '","'.join(METHODS) + '"]',
    "render.export_3d=false",
    "render.render_3d=false",
)
#: The documented setting tried on every Model House pair when a side wall is
#: missing with the preset: smaller planes are accepted (docs/config.md).
SIDE_WALL_VARIANT = ("segment.min_support_fraction=0.01",)
#: Model House pairs measured by default.
MODEL_HOUSE_PAIRS = (("000", "001"), ("001", "002"), ("002", "003"), ("003", "004"))

DEFAULT_DATA = DATA_ROOT
SAMPLES = PROJECT_ROOT / "data_samples"


# ---------------------------------------------------------------------------
# Pipeline runs
# ---------------------------------------------------------------------------

@dataclass
class RunData:
    """What the benchmark reads from one pipeline run folder.

    Attributes
    ----------
    root : the run folder.
    K1, K2, R, t : calibration (``X2 = R X1 + t``).
    x1, x2 : (N, 2) matches; labels : (N,) plane id or −1.
    planes : the ``planes`` list of ``estimates.json``.
    normals : the ``planes`` list of ``normals.json``.
    aff : the arrays of ``affines.npz``.
    cfg : the resolved configuration.
    """

    root: Path
    K1: np.ndarray
    K2: np.ndarray
    R: np.ndarray
    t: np.ndarray
    x1: np.ndarray
    x2: np.ndarray
    labels: np.ndarray
    planes: list
    normals: list
    aff: dict
    cfg: dict

    def plane(self, k: int) -> dict:
        """The estimates.json record of found plane ``k``."""
        for p in self.planes:
            if p["id"] == k:
                return p
        raise InputError(f"{self.root}: no plane {k}")

def bench_config(preset: str | None, overrides=()) -> dict:
    """Resolved configuration of a benchmark run.

    Preset ← :data:`BENCH_OVERRIDES` ← ``overrides``.
    """
    from ..config import load_config

    return load_config(preset, [*BENCH_OVERRIDES, *overrides])


def ensure_run(image1, image2, cameras, out_dir, cfg: dict, seed_from=None,
               force: bool = False, progress=None) -> Path:
    """Run (or reuse) the pipeline into ``out_dir``; returns the folder.

    Parameters
    ----------
    image1, image2 : image paths. cameras : (P1 path, P2 path).
    out_dir : run folder; stages whose fingerprint is current are skipped.
    cfg : resolved configuration (:func:`bench_config`).
    seed_from : optional run folder of the same pair whose ``inputs.json``,
        ``matches.npz`` and ``fundamental.npz`` are copied first when
        ``out_dir`` has none (the fingerprints decide whether they are
        reused: a different match configuration recomputes them).
    force : redo every stage.
    progress : :class:`hafpipe.progress.Progress`, optional
        Hears the pipeline's steps (not its lines).
    """
    from ..pipeline import run_pipeline

    out = Path(out_dir)
    if seed_from is not None and not (out / "matches.npz").exists():
        out.mkdir(parents=True, exist_ok=True)
        for name in ("inputs.json", "matches.npz", "fundamental.npz"):
            src = Path(seed_from) / name
            if src.exists():
                shutil.copy2(src, out / name)
    t0 = time.perf_counter()
    run_pipeline(image1, image2, out, cfg, cameras=tuple(str(c) for c in cameras),
                 overwrite=force, progress=steps_only(progress))
    log.info("bench normals: %s ready in %.1f s", out, time.perf_counter() - t0)
    return out


def load_run(root) -> RunData:
    """Read a finished calibrated run folder (:class:`RunData`)."""
    from ..io import schema
    from ..pipeline import Workspace
    from ..stages import affine, estimate, fundamental, match, normals, segment

    ws = Workspace(Path(root))
    f = fundamental.load(ws)
    if not bool(f["calibrated"]):
        raise InputError(f"{root}: the run is not calibrated")
    m = match.load(ws)
    cfg = schema.load_json(ws.root / "config.resolved.json", "hafpipe.config", 1)["config"]
    return RunData(root=ws.root, K1=f["K1"], K2=f["K2"], R=f["R"], t=f["t"],
                   x1=m["x1"], x2=m["x2"], labels=segment.load(ws)["labels"],
                   planes=list(estimate.load(ws)["planes"]),
                   normals=list(normals.load(ws)["planes"]),
                   aff=dict(affine.load(ws)), cfg=cfg)


# ---------------------------------------------------------------------------
# Per-plane measurements
# ---------------------------------------------------------------------------

def method_normals(run: RunData, rec: dict) -> dict:
    """Normal from each method's H of one plane (None where H or the normal is missing)."""
    out = {}
    for spec, e in rec["methods"].items():
        n = None
        if e.get("H") is not None:
            try:
                n = normal_from_homography(np.array(e["H"]), run.K1, run.K2, run.R, run.t)[0]
            except HafpipeError:
                n = None
        out[spec] = n
    return out


def source_point_normals(run: RunData, idx: np.ndarray) -> dict:
    """Per-point normals of each AC source at the matches ``idx``.

    The normals are computed as in the ``normals`` stage
    (:func:`~hafpipe.geometry.normals.normals_from_affines`, optimal method), at the
    source's own image-2 point (the refined point for refined ACs).

    Returns
    -------
    dict source → (M, 3) normals of the points that have an AC of that
    source (NaN rows where the equations fail), for the sources present.
    """
    from ..stages.affine import SOURCES as ALL_SOURCES, select

    present = {ALL_SOURCES[i] for i in np.unique(run.aff["source"])}
    n = len(run.x1)
    out = {}
    for src in SOURCES:
        if src not in present:
            continue
        A, _, x2s = select(run.aff, src, n)
        A, x2s = A[idx], x2s[idx]
        ok = np.all(np.isfinite(A), axis=(1, 2))
        if not ok.any():
            continue
        x2 = np.where(np.isfinite(x2s), x2s, run.x2[idx])
        try:
            out[src] = normals_from_affines(run.K1, run.K2, run.R, run.t, run.x1[idx][ok],
                                            x2[ok], A[ok])
        except HafpipeError as exc:
            log.warning("bench normals: %s ACs: %s", src, exc)
    return out


def robust_normal(pn: np.ndarray):
    """(robust mean normal, number of finite normals) or (None, 0)."""
    good = np.all(np.isfinite(pn), axis=1)
    if not good.any():
        return None, 0
    return robust_mean_normal(pn[good])[0], int(good.sum())


#: Display names of registry methods in the report (the paper's names for RHE).
DISPLAY = {"rhe": "RHE (NCC)", "rhe-min": "RHE MIN", "opencv": "OpenCV", "magsac": "MAGSAC",
           "3pt": "3PT"}
#: … and of the AC methods' ``NAME@SOURCE`` specs.
DISPLAY_AT = {"ha": "HA", "haf": "HAF"}


def label(spec: str) -> str:
    """Display name of a method spec (:data:`DISPLAY`; others as written)."""
    from ..methods import parse_method

    s = parse_method(spec, check=False)
    if s.source is None:
        return DISPLAY.get(s.name, spec)
    return f"{DISPLAY_AT.get(s.name, s.name)}@{s.source}"


# ---------------------------------------------------------------------------
# 1. data_samples
# ---------------------------------------------------------------------------

@dataclass
class SamplePlane:
    """Measurements on one true plane of data_samples."""

    name: str
    true_id: int
    match: PlaneMatch | None
    normal_err: dict = field(default_factory=dict)     # method → deg
    vs_truth_px: dict = field(default_factory=dict)    # method → mean ‖H x − H_true x‖
    rms_px: dict = field(default_factory=dict)         # method → RMS vs matched x2
    points_median_err: dict = field(default_factory=dict)   # source → deg
    points_robust_err: dict = field(default_factory=dict)   # source → deg
    points_count: dict = field(default_factory=dict)
    rhe: dict = field(default_factory=dict)             # rhe extras (edges, AVG)


def measure_samples(run: RunData, truth, label_image: np.ndarray):
    """Per true plane measurements (:class:`SamplePlane`) and the unmatched found planes."""
    true_lab = labels_at(label_image, run.x1)
    found = run.labels
    matches, unmatched = match_planes(found, true_lab,
                                      ignore=(truth.background_label, -1))
    out = []
    for tp in truth.planes:
        sp = SamplePlane(tp.name, tp.id, matches.get(tp.id))
        out.append(sp)
        if sp.match is None:
            continue
        rec = run.plane(sp.match.found_id)
        idx = np.nonzero(found == sp.match.found_id)[0]
        on = idx[true_lab[idx] == tp.id]
        x1, x2 = run.x1[on], run.x2[on]
        sp.vs_truth_px["truth"] = 0.0
        sp.rms_px["truth"] = rms_transfer(tp.H, x1, x2)
        sp.normal_err["truth"] = angle_deg(
            normal_from_homography(tp.H, run.K1, run.K2, run.R, run.t)[0], tp.normal)
        for spec, n in method_normals(run, rec).items():
            H = rec["methods"][spec].get("H")
            sp.normal_err[spec] = angle_deg(n, tp.normal)
            sp.vs_truth_px[spec] = mean_transfer_vs_truth(H, tp.H, x1)
            sp.rms_px[spec] = rms_transfer(H, x1, x2)
            e = rec["methods"][spec]
            if H is not None and "n_edges" in e:        # RHE reports its edges
                sp.rhe[spec] = {k: e.get(k) for k in ("n_edges", "n_edges_ok",
                                                       "rhe_avg_rms_px", "edge_ncc")}
        for src, pn in source_point_normals(run, on).items():
            good = np.all(np.isfinite(pn), axis=1)
            sp.points_count[src] = int(good.sum())
            if good.any():
                sp.points_median_err[src] = deg(np.median(angle_between(pn[good], tp.normal)))
                sp.points_robust_err[src] = angle_deg(robust_normal(pn)[0], tp.normal)
    return out, unmatched


# ---------------------------------------------------------------------------
# 2. Model House
# ---------------------------------------------------------------------------

@dataclass
class HouseRun:
    """One Model House pair under one setting."""

    pair: tuple
    setting: str                  # "preset" or the variant's overrides
    root: Path
    classes: dict                 # plane id → class
    sizes: dict                   # plane id → points
    class_normal: dict            # plane id → normal used for the class (normals.json)
    to_vertical: dict             # plane id → axis angle of that normal to the vertical
    normals: dict                 # source label → {plane id → normal or None}
    references: dict              # class → reference normal (camera 1) or absent
    reference_how: str
    class_method: str = ""        # the method whose normal named the planes

    @property
    def name(self) -> str:
        """``000→001``, with a ``*`` for the :data:`SIDE_WALL_VARIANT` setting."""
        tag = f"{self.pair[0]}→{self.pair[1]}"
        return tag if self.setting == "preset" else f"{tag}*"

    def plane_of(self, cls: str):
        """The id of the found plane classed ``cls`` (e.g. ``"front wall"``,
        ``"side wall"``), None if none."""
        for k, c in self.classes.items():
            if c == cls:
                return k
        return None


#: Pairs of plane classes whose normals are perpendicular on the Model House.
PERPENDICULAR = (("front wall", "side wall"), ("front wall", "ground"), ("side wall", "ground"))


def house_references(seq, P1) -> tuple:
    """Vertical (and long-edge direction) of the Model House in camera-1 coordinates.

    From the 3D line segments of the sequence (``3D/house.l3d``, world frame
    of the P matrices; :meth:`hafpipe.datasets.vgg.Sequence.segments3d`):
    :func:`vertical_from_lines` with camera 1's image-up as the hint,
    :func:`long_horizontal_from_lines`. Without the file: camera 1's
    image-up direction (no roll assumed; off by the camera's pitch).

    Parameters
    ----------
    seq : :class:`hafpipe.datasets.vgg.Sequence` (or its folder).
    P1 : (3, 4) camera 1's projection matrix.

    Returns
    -------
    vertical (3,) pointing up, long_dir (3,) or None, how (str).
    """
    from ..geometry.cameras import camera_from_P

    cam = camera_from_P(np.asarray(P1, float))
    up_cam = np.array([0.0, -1.0, 0.0])
    from ..datasets.vgg import Sequence, read_sequence

    seq = seq if isinstance(seq, Sequence) else read_sequence(seq)
    if seq.l3d is None:
        return up_cam, None, "camera 1's image-up direction (no 3D lines found)"
    lines_file = seq.l3d
    L = seq.segments3d()
    up_world = cam.R.T @ up_cam
    v_w = vertical_from_lines(L, up_world)
    d_w = long_horizontal_from_lines(L, v_w)
    v = cam.R @ v_w
    d = None if d_w is None else cam.R @ d_w
    n_vert = int(np.sum(np.abs((L[:, 3:] - L[:, :3]) @ v_w)
                        / np.linalg.norm(L[:, 3:] - L[:, :3], axis=1) >= np.cos(np.radians(30))))
    how = (f"vertical = length-weighted mean of the {n_vert} segments of "
           f"{lines_file.name} within 30° of camera 1's image-up "
           f"({axis_angle_deg(v, up_cam):.1f}° from it); long edges = the longest "
           "horizontal segment's cluster (±15°)")
    return v, d, how


def measure_house(run: RunData, pair, setting: str, vertical, long_dir, how: str) -> HouseRun:
    """Classes, normals from every method and AC source, references, of one pair."""
    sizes = {p["id"]: p["n_inliers"] for p in run.planes}
    cls_normal = {p["id"]: (None if p.get("normal") is None else np.array(p["normal"]))
                  for p in run.normals}
    classes = classify_planes(cls_normal, sizes, vertical, long_dir)
    normals: dict = {}
    for rec in run.planes:
        for spec, n in method_normals(run, rec).items():
            normals.setdefault(label(spec), {})[rec["id"]] = n
        idx = np.nonzero(run.labels == rec["id"])[0]
        for src, pn in source_point_normals(run, idx).items():
            normals.setdefault(f"points: {src}", {})[rec["id"]] = robust_normal(pn)[0]
    refs = {"ground": -np.asarray(vertical, float)}
    if long_dir is not None:
        refs["front wall"] = np.cross(vertical, long_dir)
        refs["side wall"] = np.asarray(long_dir, float)
    # Orient each reference like the estimated normals: away from camera 1, i.e.
    # positive along the viewing rays of the plane's points (n·X = d > 0).
    K1inv = np.linalg.inv(run.K1)
    for c in list(refs):
        k = next((k for k, v in classes.items() if v == c), None)
        if k is None:
            continue
        x = run.x1[run.labels == k]
        ray = (np.hstack([x, np.ones((len(x), 1))]) @ K1inv.T).mean(axis=0)
        refs[c] = refs[c] * (1.0 if refs[c] @ ray >= 0 else -1.0)
    methods = sorted({label(p["method"]) for p in run.normals if p.get("method")})
    return HouseRun(pair=tuple(pair), setting=setting, root=run.root, classes=classes,
                    sizes=sizes, class_normal=cls_normal, class_method=", ".join(methods),
                    to_vertical={k: axis_angle_deg(n, vertical) for k, n in cls_normal.items()},
                    normals=normals, references=refs, reference_how=how)


# ---------------------------------------------------------------------------
# 3. RHE speed on real patches
# ---------------------------------------------------------------------------

def rhe_speed_on_run(root, plane_id: int, reference_normal=None, n_pairs: int = 10,
                     repeats: int = 3, brute_step_deg: float = 0.25, seed: int = 0):
    """Batched vs brute-force RHE on Delaunay edges of one plane of a run.

    The edges are those the ``estimate`` stage gives RHE (thinned Delaunay
    mesh, at least ``estimate.rhe_min_edge_px`` long), ``n_pairs`` of them
    drawn with ``seed``; the patch size is ``estimate.rhe_patch_size``. The
    timing harness and table are those of :mod:`hafpipe.bench.rhe_speed`
    (:func:`~hafpipe.bench.common.timed`,
    :class:`~hafpipe.bench.rhe_speed.RHESpeed`); the normal errors are
    against ``reference_normal`` (NaN without one).

    Returns
    -------
    speed : RHESpeed.
    n_edges : int — edges available on the plane.
    worst : dict — the pair where fast and brute force disagree most:
        ``alpha_diff_deg``, ``fast_ncc``, ``brute_ncc`` (their best scores).
    """
    from ..io import schema
    from ..pipeline import Workspace
    from ..stages.estimate import rhe_context
    from .rhe_speed import alpha_differences, time_rhe_pairs

    ws = Workspace(Path(root))
    cfg = schema.load_json(ws.root / "config.resolved.json", "hafpipe.config", 1)["config"]
    ctx = rhe_context(ws, cfg)
    labels = load_labels(ws)
    idx = np.nonzero(labels == plane_id)[0]
    edges = ctx.edges(idx)
    if len(edges) == 0:
        raise HafpipeError(f"plane {plane_id} has no RHE edge")
    rng = np.random.default_rng(seed)
    pairs = edges[np.sort(rng.choice(len(edges), min(n_pairs, len(edges)), replace=False))]
    cal = ctx.calibration
    args = (*ctx.images, cal.K1, cal.K2, cal.R, cal.t)
    patch = int(cfg["estimate"]["rhe_patch_size"])
    # Only the points of the timed pairs: rhe_many triangulates every point it
    # is given (≈ 0.2 s for the ~3600 matches of a Model House pair).
    used, pairs = np.unique(pairs, return_inverse=True)
    pairs = pairs.reshape(-1, 2)
    x1, x2 = ctx.x1[used], ctx.x2[used]

    def err(results):
        if reference_normal is None:
            return float("nan")
        e = [angle_deg(r.normal, reference_normal) for r in results if r.ok]
        return float(np.median(e)) if e else float("nan")

    speed, fast, brute = time_rhe_pairs(args, x1, x2, pairs, repeats, brute_step_deg, err,
                                        patch_size=patch)
    worst = {}
    diffs = alpha_differences(fast, brute)
    if diffs:
        d, f, b = max(diffs, key=lambda t: t[0])
        worst = {"alpha_diff_deg": deg(d), "fast_ncc": f.score, "brute_ncc": b.score}
    return speed, len(edges), worst


def load_labels(ws) -> np.ndarray:
    """The plane label of every match of a run (segment stage), −1 for none."""
    from ..stages import segment

    return segment.load(ws)["labels"]
