"""``hafpipe bench normals`` — measured surface normals and RHE on real pipeline runs.

Barath & Hajder, section 4.2 (Figs. 4–6, Tables 1–3) show the plane normals
of the real pairs and the reprojection errors of HA, HAF, RHE AVG/MIN
against OpenCV. This benchmark measures the same quantities with the
pipeline (``hafpipe run``), on two kinds of data:

1. **data_samples** (the rendered building corner, exact ground truth):
   the found planes are matched to the true planes by the label image
   (:func:`match_planes`), then per true plane
   * the angular error of the normal from every method's H
     (:func:`hafpipe.geometry.normals.normal_from_homography`), target < 1°;
   * the median angular error of the per-point normals of each AC source
     (:func:`hafpipe.geometry.normals.normals_from_affines`) and of their robust mean;
   * the mean transfer error of every method's H against the true H on the
     plane's points (``mean ‖H x1 − H_true x1‖``, 0 for the truth; target
     for RHE MIN < 1 px), with the ratio to OpenCV (the paper's Table 3), and
     the RMS error against the matched points (the paper's metric; the true
     H gives the noise floor).
2. **VGG Model House** pairs (calibrated, no plane truth): the planes found,
   which is which (:func:`classify_planes`: by the angle of the normal to
   the vertical of the reconstruction, taken from its 3D line segments,
   :func:`vertical_from_lines`), and the angles between the wall and ground
   normals (truth 90°) for the normals from every method's H and from each
   AC source's per-point normals. Also the angle of each normal to the
   reference direction given by the 3D lines (vertical for the ground, the
   horizontal perpendicular to the house's long edges for the front wall).
   Every pair runs with the given preset and, when a side wall is missing
   there, once more with the documented :data:`SIDE_WALL_VARIANT` — on
   every pair alike.
3. **RHE speed** on real patches: the batched RHE against the paper's
   brute-force loop (reusing :mod:`hafpipe.bench.rhe_speed`) on Delaunay
   edges of the Model House front wall (else of the sample's left wall),
   against the paper's "about half a second".

The pipeline runs are cached as ordinary run folders under ``--work``
(fingerprinted stages are skipped on reruns); ``normals.md`` and
``normals.csv`` go to ``--out``.
"""
from __future__ import annotations

import logging
import shutil
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from ..errors import HafpipeError, InputError
from ..report import host_summary, markdown_table
from ..metrics import rms_transfer_error
from ..geometry.normals import (angle_between, normal_from_homography, normals_from_affines,
                       robust_mean_normal)
from .common import DATA_ROOT, PROJECT_ROOT, mean_transfer_vs_truth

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
#: The paper's time per RHE estimate (section 4.2), seconds.
PAPER_RHE_SECONDS = 0.5
#: Targets reported as pass/fail.
TARGET_NORMAL_DEG = 1.0
TARGET_RHE_MIN_PX = 1.0
#: Angular tolerance of the plane classification (degrees).
CLASS_TOL_DEG = 25.0

CSV_HEADER = ("dataset", "run", "plane", "quantity", "method", "value")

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

    def normal_record(self, k: int) -> dict:
        for p in self.normals:
            if p["id"] == k:
                return p
        raise InputError(f"{self.root}: no normals for plane {k}")


def bench_config(preset: str | None, overrides=()) -> dict:
    """Resolved configuration of a benchmark run.

    Preset ← :data:`BENCH_OVERRIDES` ← ``overrides``.
    """
    from ..config import load_config

    return load_config(preset, [*BENCH_OVERRIDES, *overrides])


def ensure_run(image1, image2, cameras, out_dir, cfg: dict, seed_from=None,
               force: bool = False) -> Path:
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
                 overwrite=force)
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
# Geometry helpers (pure, tested on synthetic inputs)
# ---------------------------------------------------------------------------

def deg(rad) -> float:
    return float(np.degrees(rad))


def angle_deg(a, b) -> float:
    """Angle in degrees between two directions (signs matter); NaN if either is missing."""
    if a is None or b is None:
        return float("nan")
    a, b = np.asarray(a, float), np.asarray(b, float)
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        return float("nan")
    return deg(angle_between(a, b))


def axis_angle_deg(a, b) -> float:
    """Angle in degrees between two lines (0–90°: the sign of either is ignored)."""
    x = angle_deg(a, b)
    return min(x, 180.0 - x) if np.isfinite(x) else x


def labels_at(label_image: np.ndarray, x: np.ndarray, outside: int = -1) -> np.ndarray:
    """Value of a label image at the pixel nearest each point (``outside`` off the image)."""
    x = np.asarray(x, float)
    h, w = label_image.shape[:2]
    col = np.rint(x[:, 0]).astype(np.int64)
    row = np.rint(x[:, 1]).astype(np.int64)
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    out = np.full(len(x), outside, np.int64)
    out[inside] = label_image[row[inside], col[inside]]
    return out


@dataclass(frozen=True)
class PlaneMatch:
    """A found plane matched to a true plane.

    Attributes
    ----------
    true_id, found_id : plane ids (label image / segmentation).
    n_points : points of the found plane.
    n_on_true : of them, points whose true label is ``true_id``.
    purity : ``n_on_true / n_points``.
    """

    true_id: int
    found_id: int
    n_points: int
    n_on_true: int

    @property
    def purity(self) -> float:
        return self.n_on_true / self.n_points if self.n_points else float("nan")


def match_planes(found: np.ndarray, true: np.ndarray, ignore=(255, -1)):
    """Match found planes to true planes by the true label under their points.

    Each found plane is assigned the true label held by most of its points
    (labels in ``ignore`` — sky, off-image — never count); each true plane
    gets the found plane assigned to it with the most points of that label.

    Parameters
    ----------
    found : (N,) found plane id per match (−1: no plane).
    true : (N,) true label per match.
    ignore : true labels that are no plane.

    Returns
    -------
    matches : dict true id → :class:`PlaneMatch`.
    unmatched : list of (found id, majority true id or None, n points) of the
        found planes that are not the match of any true plane (duplicates of
        a true plane, or planes on the background).
    """
    found = np.asarray(found, np.int64)
    true = np.asarray(true, np.int64)
    if found.shape != true.shape:
        raise InputError(f"found and true labels differ in shape: {found.shape} vs {true.shape}")
    best: dict[int, PlaneMatch] = {}
    majority = {}
    for k in np.unique(found[found >= 0]):
        sel = found == k
        lab = true[sel]
        lab = lab[~np.isin(lab, ignore)]
        if len(lab) == 0:
            majority[int(k)] = (None, int(sel.sum()))
            continue
        ids, counts = np.unique(lab, return_counts=True)
        tid = int(ids[np.argmax(counts)])
        pm = PlaneMatch(tid, int(k), int(sel.sum()), int(counts.max()))
        majority[int(k)] = (tid, int(sel.sum()))
        if tid not in best or pm.n_on_true > best[tid].n_on_true:
            best[tid] = pm
    chosen = {pm.found_id for pm in best.values()}
    unmatched = [(k, tid, n) for k, (tid, n) in majority.items() if k not in chosen]
    return best, unmatched


def rms_transfer(H, x1, x2) -> float:
    """RMS transfer error (px) of H on measured correspondences."""
    if H is None or len(x1) == 0:
        return float("nan")
    return rms_transfer_error(H, x1, x2)


def _segment_directions(lines):
    """Unit directions (M, 3) and lengths (M,) of the non-degenerate 3D segments (N, 6)."""
    L = np.asarray(lines, float).reshape(-1, 6)
    d = L[:, 3:] - L[:, :3]
    length = np.linalg.norm(d, axis=1)
    ok = length > 0
    return d[ok] / length[ok, None], length[ok]


def vertical_from_lines(lines: np.ndarray, up_hint, max_angle_deg: float = 30.0) -> np.ndarray:
    """The vertical of a reconstruction from its 3D line segments.

    The segments within ``max_angle_deg`` of ``up_hint`` (e.g. the image-up
    direction of a camera without roll) are the vertical edges; their
    length-weighted mean direction (each oriented along ``up_hint``) is the
    vertical.

    Parameters
    ----------
    lines : (L, 6) segments ``x0 y0 z0 x1 y1 z1``.
    up_hint : (3,) rough up direction, same frame.
    max_angle_deg : largest angle of a vertical segment to ``up_hint``.

    Returns
    -------
    (3,) unit vector pointing up (``· up_hint > 0``).

    Raises
    ------
    InputError
        No segment within ``max_angle_deg`` of the hint.
    """
    u, length = _segment_directions(lines)
    hint = np.asarray(up_hint, float) / np.linalg.norm(up_hint)
    c = u @ hint
    sel = np.abs(c) >= np.cos(np.radians(max_angle_deg))
    if not sel.any():
        raise InputError(f"no 3D line within {max_angle_deg}° of the up direction")
    v = ((u[sel] * np.sign(c[sel])[:, None]) * length[sel, None]).sum(axis=0)
    return v / np.linalg.norm(v)


def long_horizontal_from_lines(lines: np.ndarray, vertical, min_angle_deg: float = 70.0,
                               cluster_deg: float = 15.0) -> np.ndarray | None:
    """The dominant horizontal direction of 3D segments (e.g. a house's long edges).

    Starting from the longest segment at least ``min_angle_deg`` from the
    vertical, the length-weighted mean of the horizontal segments within
    ``cluster_deg`` of it, made orthogonal to the vertical. None if there is
    no horizontal segment.
    """
    u, length = _segment_directions(lines)
    v = np.asarray(vertical, float) / np.linalg.norm(vertical)
    horiz = np.abs(u @ v) <= np.cos(np.radians(min_angle_deg))
    if not horiz.any():
        return None
    u, length = u[horiz], length[horiz]
    seed = u[np.argmax(length)]
    c = u @ seed
    sel = np.abs(c) >= np.cos(np.radians(cluster_deg))
    D = ((u[sel] * np.sign(c[sel])[:, None]) * length[sel, None]).sum(axis=0)
    D = D - (D @ v) * v
    return D / np.linalg.norm(D)


def classify_planes(normals: dict, sizes: dict, vertical, long_dir=None,
                    tol_deg: float = CLASS_TOL_DEG) -> dict:
    """Name found planes by the direction of their normal relative to the vertical.

    * normal within ``tol_deg`` of the vertical (as a line): horizontal —
      the largest is ``"ground"``, the others ``"horizontal"``;
    * normal within ``tol_deg`` of horizontal: a wall — with ``long_dir``
      (the horizontal direction of the building's long edges)
      ``"front wall"`` when the normal is within ``tol_deg`` of
      ``vertical × long_dir`` and ``"side wall"`` when within ``tol_deg`` of
      ``long_dir``; without it the largest wall is ``"front wall"`` and a
      wall within ``tol_deg`` of perpendicular to it ``"side wall"``; only the
      largest of each kind keeps the name, the others are ``"wall"``;
    * otherwise slanted: the largest is ``"roof"``, the others ``"slanted"``.

    Parameters
    ----------
    normals : dict plane id → (3,) normal (or None: ``"unknown"``).
    sizes : dict plane id → number of points.
    vertical : (3,) the vertical, same frame as the normals.
    long_dir : (3,) optional, horizontal, same frame.
    tol_deg : angular tolerance.

    Returns
    -------
    dict plane id → class name.
    """
    v = np.asarray(vertical, float) / np.linalg.norm(vertical)
    out = {k: "unknown" for k in normals}
    groups = {"horizontal": [], "wall": [], "slanted": []}
    for k, n in normals.items():
        if n is None:
            continue
        a = axis_angle_deg(n, v)
        if not np.isfinite(a):
            continue
        kind = "horizontal" if a <= tol_deg else "wall" if a >= 90.0 - tol_deg else "slanted"
        groups[kind].append(k)
    by_size = {kind: sorted(ks, key=lambda k: -sizes.get(k, 0)) for kind, ks in groups.items()}
    for i, k in enumerate(by_size["horizontal"]):
        out[k] = "ground" if i == 0 else "horizontal"
    for i, k in enumerate(by_size["slanted"]):
        out[k] = "roof" if i == 0 else "slanted"
    walls = by_size["wall"]
    for k in walls:
        out[k] = "wall"
    if walls:
        if long_dir is not None:
            front_ref = np.cross(v, np.asarray(long_dir, float))
            side_ref = np.asarray(long_dir, float)
        else:
            front_ref = np.asarray(normals[walls[0]], float)
            side_ref = np.cross(v, front_ref)
        for name, ref in (("front wall", front_ref), ("side wall", side_ref)):
            for k in walls:
                if out[k] == "wall" and axis_angle_deg(normals[k], ref) <= tol_deg:
                    out[k] = name
                    break
    return out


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


def label(spec: str) -> str:
    """Display name of a method spec (the paper's names for RHE)."""
    return {"rhe": "RHE (NCC)", "rhe-min": "RHE MIN", "opencv": "OpenCV", "magsac": "MAGSAC",
            "3pt": "3PT"}.get(spec, spec.replace("ha@", "HA@").replace("haf@", "HAF@"))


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
            if spec.startswith("rhe") and H is not None:
                e = rec["methods"][spec]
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
        for k, c in self.classes.items():
            if c == cls:
                return k
        return None


#: Pairs of plane classes whose normals are perpendicular on the Model House.
PERPENDICULAR = (("front wall", "side wall"), ("front wall", "ground"), ("side wall", "ground"))


def house_references(seq_root: Path, P1) -> tuple:
    """Vertical (and long-edge direction) of the Model House in camera-1 coordinates.

    From the 3D line segments ``3D/house.l3d`` (world frame of the P
    matrices): :func:`vertical_from_lines` with camera 1's image-up as the
    hint, :func:`long_horizontal_from_lines`. Without the file: camera 1's
    image-up direction (no roll assumed; off by the camera's pitch).

    Returns
    -------
    vertical (3,) pointing up, long_dir (3,) or None, how (str).
    """
    from ..geometry.cameras import camera_from_P

    cam = camera_from_P(np.asarray(P1, float))
    up_cam = np.array([0.0, -1.0, 0.0])
    lines_file = next(iter(sorted(Path(seq_root).glob("3D/*.l3d"))), None)
    if lines_file is None:
        return up_cam, None, "camera 1's image-up direction (no 3D lines found)"
    L = np.loadtxt(lines_file, ndmin=2)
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
    args = (ctx.g1, ctx.g2, ctx.K1, ctx.K2, ctx.R, ctx.t)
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
    from ..stages import segment

    return segment.load(ws)["labels"]


# ---------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------

def fmt(x, digits: int = 2) -> str:
    if x is None:
        return "—"
    try:
        x = float(x)
    except (TypeError, ValueError):
        return str(x)
    return "—" if not np.isfinite(x) else f"{x:.{digits}f}"


def _csv_value(v) -> str:
    if v is None:
        return ""
    if isinstance(v, (float, np.floating)):
        return "" if not np.isfinite(v) else f"{float(v):.9g}"
    return str(v)


def csv_text(rows) -> str:
    out = [",".join(CSV_HEADER)]
    for r in rows:
        out.append(",".join(_csv_value(c).replace(",", ";") for c in r))
    return "\n".join(out) + "\n"


def _ordered_methods(dicts) -> list:
    seen = []
    for d in dicts:
        for k in d:
            if k not in seen and k != "truth":
                seen.append(k)
    order = {m: i for i, m in enumerate(METHODS)}
    return sorted(seen, key=lambda m: order.get(m, len(order)))


def samples_section(planes, unmatched, run_root, csv_rows) -> str:
    ds = "data_samples"
    out = ["## 1. data_samples: the rendered building corner (exact truth)\n\n",
           f"Run folder: `{run_root}`. Found planes are matched to the true planes by "
           "`labels_1.png` under their points (majority label; purity = share of the "
           "found plane's points on the true plane). The errors below use the points of "
           "the found plane that lie on the true plane.\n\n"]
    rows = []
    for sp in planes:
        m = sp.match
        rows.append([sp.name, "not found" if m is None else m.found_id,
                     "—" if m is None else m.n_points,
                     "—" if m is None else f"{100 * m.purity:.1f} %"])
        if m is not None:
            csv_rows += [(ds, "corner", sp.name, "found_plane", "", m.found_id),
                         (ds, "corner", sp.name, "n_points", "", m.n_points),
                         (ds, "corner", sp.name, "purity", "", m.purity)]
    out.append(markdown_table(["true plane", "found plane", "points", "purity"], rows))
    if unmatched:
        out.append("\nOther found planes (not the match of a true plane): " + ", ".join(
            f"plane {k} ({n} points, mostly {'background' if t is None else f'true plane {t}'})"
            for k, t, n in unmatched) + ".\n")
    found = [sp for sp in planes if sp.match is not None]
    methods = _ordered_methods(sp.normal_err for sp in found)
    names = [sp.name for sp in found]

    out.append(f"\n### Normal from each method's H: angular error (°), target < "
               f"{TARGET_NORMAL_DEG:g}°\n\n")
    rows = [["true H (check)"] + [fmt(sp.normal_err.get("truth"), 3) for sp in found]]
    for spec in methods:
        cells = []
        for sp in found:
            v = sp.normal_err.get(spec)
            cells.append(fmt(v) + ("" if v is None or not np.isfinite(v) or
                                   v < TARGET_NORMAL_DEG else " ✗"))
            csv_rows.append((ds, "corner", sp.name, "normal_error_deg", spec, v))
        rows.append([label(spec)] + cells)
    out.append(markdown_table(["normal from"] + names, rows))
    out.append("\n✗ = misses the 1° target.\n")

    out.append("\n### Per-point normals of each AC source (°)\n\n"
               "Median angle of the per-point normals to the true normal, the angle of "
               "their robust mean (the `normal_from_points` of normals.json) and the "
               "number of points.\n\n")
    rows = []
    for src in SOURCES:
        if not any(src in sp.points_count for sp in found):
            continue
        cells = []
        for sp in found:
            cells.append(f"{fmt(sp.points_median_err.get(src))} / "
                         f"{fmt(sp.points_robust_err.get(src))} ({sp.points_count.get(src, 0)})")
            csv_rows += [(ds, "corner", sp.name, "point_normals_median_error_deg", src,
                          sp.points_median_err.get(src)),
                         (ds, "corner", sp.name, "point_normals_robust_mean_error_deg", src,
                          sp.points_robust_err.get(src)),
                         (ds, "corner", sp.name, "point_normals_count", src,
                          sp.points_count.get(src))]
        rows.append([src] + cells)
    out.append(markdown_table(["AC source"] + [f"{n}: median / robust mean (points)" for n in names],
                        rows))

    out.append(f"\n### Transfer error against the true H (px), target RHE MIN < "
               f"{TARGET_RHE_MIN_PX:g} px\n\n"
               "`vs truth` = mean ‖H x1 − H_true x1‖ over the plane's points (0 for the "
               "true H); `÷ OpenCV` = its ratio to OpenCV's (the paper's Table 3 gives such "
               "ratios, of the RMS against the matched points); `RMS` = RMS transfer error "
               "against the matched points (the paper's metric: the true H's own RMS is the "
               "noise floor of the matches). RHE MIN picks its edge by this RMS over all the "
               "plane's points, as in the paper.\n\n")
    header = ["method"]
    for n in names:
        header += [f"{n} vs truth", f"{n} ÷ OpenCV", f"{n} RMS"]
    rows = [["true H"] + sum(([fmt(0.0, 3), "—", fmt(sp.rms_px.get("truth"), 3)]
                              for sp in found), [])]
    for spec in methods:
        cells = []
        for sp in found:
            v = sp.vs_truth_px.get(spec)
            ref = sp.vs_truth_px.get("opencv")
            ratio = v / ref if v is not None and ref and np.isfinite(ref) and ref > 0 else None
            flag = ""
            if spec == "rhe-min" and v is not None and np.isfinite(v):
                flag = " ✓" if v < TARGET_RHE_MIN_PX else " ✗"
            cells += [fmt(v, 3) + flag, fmt(ratio), fmt(sp.rms_px.get(spec), 3)]
            csv_rows += [(ds, "corner", sp.name, "mean_transfer_vs_truth_px", spec, v),
                         (ds, "corner", sp.name, "ratio_to_opencv", spec, ratio),
                         (ds, "corner", sp.name, "rms_vs_matches_px", spec,
                          sp.rms_px.get(spec))]
        rows.append([label(spec)] + cells)
    out.append(markdown_table(header, rows))
    for sp in found:
        csv_rows.append((ds, "corner", sp.name, "rms_vs_matches_px", "truth",
                         sp.rms_px.get("truth")))
    rhe_rows = []
    for sp in found:
        e = sp.rhe.get("rhe-min") or sp.rhe.get("rhe")
        if e:
            rhe_rows.append([sp.name, e.get("n_edges"), e.get("n_edges_ok"),
                             fmt(e.get("rhe_avg_rms_px"), 3)])
            csv_rows.append((ds, "corner", sp.name, "rhe_avg_rms_px", "rhe",
                             e.get("rhe_avg_rms_px")))
    if rhe_rows:
        out.append("\nRHE edges per plane and RHE AVG (mean over the edges of their RMS on "
                   "the plane's points, the paper's \"RHE AVG\"):\n\n")
        out.append(markdown_table(["true plane", "edges", "edges with a plane", "RHE AVG RMS (px)"],
                            rhe_rows))
    return "".join(out)


def house_section(runs: list, notes: list, csv_rows) -> str:
    ds = "model_house"
    out = ["## 2. VGG Model House (Werner & Zisserman, ECCV 2002)\n\n"]
    out += [n + "\n\n" for n in notes]
    if not runs:
        return "".join(out)
    out.append(f"How the planes are named: {runs[0].reference_how}. A plane whose normal "
               f"(normals.json: the pipeline's choice, {runs[0].class_method}) is within "
               f"{CLASS_TOL_DEG:g}° of the vertical is horizontal (the largest: ground), "
               f"within {CLASS_TOL_DEG:g}° of horizontal a wall (front wall: within "
               f"{CLASS_TOL_DEG:g}° of vertical × long edges; side wall: of the long edges), "
               "otherwise slanted (the largest: roof).\n\n")
    out.append("### Planes found\n\n")
    rows = []
    for r in runs:
        for k in sorted(r.classes):
            rows.append([r.name, k, r.sizes.get(k), r.classes[k], fmt(r.to_vertical.get(k), 1),
                         "—" if r.class_normal.get(k) is None else
                         "(" + ", ".join(f"{c:.3f}" for c in r.class_normal[k]) + ")"])
            csv_rows += [(ds, r.name, f"plane {k}", "class", "", r.classes[k]),
                         (ds, r.name, f"plane {k}", "n_points", "", r.sizes.get(k)),
                         (ds, r.name, f"plane {k}", "angle_to_vertical_deg", "normals.json",
                          r.to_vertical.get(k))]
    out.append(markdown_table(["pair", "plane", "points", "class", "normal ∠ vertical (°)",
                         "normal (camera 1)"], rows))

    sources = []
    for r in runs:
        for s in r.normals:
            if s not in sources:
                sources.append(s)
    names = [r.name for r in runs]

    def table(value, deviation):
        """Rows = normal sources, columns = runs (+ mean |deviation| over the runs)."""
        rows = []
        for s in sources:
            vals = [value(r, s) for r in runs]
            dev = [deviation(v) for v in vals if v is not None and np.isfinite(v)]
            rows.append([s] + [fmt(v, 1) for v in vals]
                        + [fmt(np.mean(dev), 1) if dev else "—"])
        return rows

    for a, b in PERPENDICULAR:
        have = [r for r in runs if r.plane_of(a) is not None and r.plane_of(b) is not None]
        if not have:
            continue

        def value(r, s, a=a, b=b):
            if r.plane_of(a) is None or r.plane_of(b) is None:
                return None
            v = angle_deg(r.normals.get(s, {}).get(r.plane_of(a)),
                          r.normals.get(s, {}).get(r.plane_of(b)))
            csv_rows.append((ds, r.name, f"{a} – {b}", "angle_deg", s, v))
            return v

        out.append(f"\n### Angle between the {a} and {b} normals (°), truth 90°\n\n")
        out.append(markdown_table(["normal from"] + names + ["mean abs(angle − 90°)"],
                            table(value, lambda v: abs(v - 90.0))))
    for c in ("ground", "front wall", "side wall"):
        if not any(r.plane_of(c) is not None and c in r.references for r in runs):
            continue

        def value(r, s, c=c):
            if r.plane_of(c) is None or c not in r.references:
                return None
            v = angle_deg(r.normals.get(s, {}).get(r.plane_of(c)), r.references[c])
            csv_rows.append((ds, r.name, c, "angle_to_reference_deg", s, v))
            return v

        ref = {"ground": "the vertical (downwards)",
               "front wall": "vertical × long edges",
               "side wall": "the long edges"}[c]
        out.append(f"\n### {c[0].upper() + c[1:]} normal: angle to the 3D-line reference, "
                   f"{ref} (°)\n\n")
        if c == "ground":
            out.append("The \"ground\" the pipeline finds is mostly the carpet around the "
                       "base plate, which need not be exactly level with the house.\n\n")
        out.append(markdown_table(["normal from"] + names + ["mean"], table(value, lambda v: v)))
    return "".join(out)


def speed_section(speed, where: str, n_edges: int, worst: dict, csv_rows) -> str:
    paper_ms = PAPER_RHE_SECONDS * 1e3
    out = ["## 3. RHE time per point pair (real image patches)\n\n",
           f"{where}: {speed.n_pairs} of its {n_edges} RHE edges (the estimate stage's "
           "thinned Delaunay edges), the fast batched search and the paper's brute-force "
           "loop (0.25° steps) side by side in one process "
           "(`hafpipe.bench.rhe_speed` harness). Normal errors against the reference "
           "normal of that plane.\n\n", speed.table(), "\n\n",
           f"Against the paper's ~{PAPER_RHE_SECONDS:g} s per RHE estimate: fast "
           f"{speed.fast_ms:.1f} ms ({paper_ms / speed.fast_ms:.0f}× less), brute force "
           f"{speed.brute_ms:.0f} ms ({speed.brute_ms / paper_ms:.2f}× the paper's). "
           "Both CPU and wall-clock figures come from a machine shared with other jobs.\n"]
    if worst:
        out.append(f"\nLargest disagreement of the two searches: {worst['alpha_diff_deg']:.2f}° "
                   f"on a pair whose best NCC is {worst['fast_ncc']:.4f} (fast) vs "
                   f"{worst['brute_ncc']:.4f} (brute force, 0.25° grid).\n")
    for q, v in (("fast_ms", speed.fast_ms), ("fast_cpu_ms", speed.fast_cpu_ms),
                 ("fast_single_ms", speed.fast_single_ms), ("brute_ms", speed.brute_ms),
                 ("brute_cpu_ms", speed.brute_cpu_ms), ("ratio_wall", speed.ratio),
                 ("ratio_cpu", speed.cpu_ratio), ("paper_ms", paper_ms),
                 ("max_alpha_diff_deg", speed.max_alpha_diff_deg),
                 ("fast_normal_error_deg", speed.fast_normal_err_deg),
                 ("brute_normal_error_deg", speed.brute_normal_err_deg)):
        csv_rows.append(("rhe_speed", where, "", q, "", v))
    return "".join(out)


def command_line(params: dict) -> str:
    parts = ["hafpipe bench normals", f"--out {params['out']}"]
    if params.get("preset"):
        parts.append(f"--config {params['preset']}")
    for o in params.get("overrides", ()):
        parts.append(f"--set '{o}'")
    if params.get("pairs") != MODEL_HOUSE_PAIRS:
        parts.append("--pairs " + ",".join(f"{a}-{b}" for a, b in params["pairs"]))
    if params.get("rhe_pairs") != 10:
        parts.append(f"--rhe-pairs {params['rhe_pairs']}")
    if params.get("work") is not None:
        parts.append(f"--work {params['work']}")
    return " ".join(parts)


# ---------------------------------------------------------------------------
# Driver
# ---------------------------------------------------------------------------

def run(out_dir, preset: str | None = "default", work=None, data_root=None,
        pairs=MODEL_HOUSE_PAIRS, overrides=(), rhe_pairs: int = 10, force: bool = False,
        samples=SAMPLES) -> Path:
    """Run the benchmark; write ``normals.md`` and ``normals.csv`` into ``out_dir``.

    Parameters
    ----------
    out_dir : output folder (created).
    preset : configuration preset of every run (``configs/<preset>.toml``).
    work : folder of the cached run folders (default ``out/bench-normals``).
    data_root : the shared data folder (default ``../shared/data`` of the
        repository); Model House is skipped with a note when it is absent.
    pairs : Model House view pairs, e.g. ``(("000", "001"),)``.
    overrides : extra ``section.key=value`` for every run (reported).
    rhe_pairs : point pairs of the RHE timing (0: skip the timing).
    force : redo every pipeline stage.
    samples : the data_samples folder.

    Returns
    -------
    Path of ``normals.md``.
    """
    from ..io import read_image
    from ..io.atomic import write_text_atomic
    from ..io.truth import load_truth

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    work_arg = work
    work = Path(work) if work is not None else Path("out") / "bench-normals"
    data_root = Path(data_root) if data_root is not None else DEFAULT_DATA
    started = datetime.now(timezone.utc)
    t0 = time.perf_counter()
    csv_rows: list = []
    overrides = tuple(overrides)
    cfg = bench_config(preset, overrides)

    # 1. data_samples
    truth = load_truth(Path(samples) / "truth.json")
    root = ensure_run(truth.path("image_1"), truth.path("image_2"),
                      (truth.path("camera_1"), truth.path("camera_2")),
                      work / "data_samples", cfg, force=force)
    labels_img = read_image(truth.path("labels_1"))[0]
    sample_planes, unmatched = measure_samples(load_run(root), truth, labels_img)
    text_samples = samples_section(sample_planes, unmatched, root, csv_rows)

    # 2. Model House
    house_runs, notes = [], []
    seq = data_root / "vgg" / "model_house"
    speed_src = None
    if not seq.is_dir():
        notes.append(f"Skipped: `{seq}` is absent (the shared data folder is not on this "
                     "machine).")
    else:
        from ..io.cameras import read_camera

        variant_cfg = bench_config(preset, (*overrides, *SIDE_WALL_VARIANT))
        by_pair = {}
        for a, b in pairs:
            img1, img2 = (seq / "images" / f"house.{v}.pgm" for v in (a, b))
            cams = tuple(seq / "3D" / f"house.{v}.P" for v in (a, b))
            if not all(p.exists() for p in (img1, img2, *cams)):
                notes.append(f"Pair {a}→{b}: files missing, skipped.")
                continue
            vertical, long_dir, how = house_references(seq, read_camera(cams[0]))
            base = ensure_run(img1, img2, cams, work / f"model_house_{a}-{b}", cfg, force=force)
            hr = measure_house(load_run(base), (a, b), "preset", vertical, long_dir, how)
            house_runs.append(hr)
            by_pair[a, b] = (img1, img2, cams, base, vertical, long_dir, how)
        if house_runs and any(r.plane_of("side wall") is None for r in house_runs):
            label_v = ", ".join(SIDE_WALL_VARIANT)
            notes.append(f"With the preset a side wall is missing on some pair, so every pair "
                         f"was also run with the documented setting `{label_v}` "
                         "(runs marked *).")
            for (a, b), (img1, img2, cams, base, vertical, long_dir, how) in by_pair.items():
                root_v = ensure_run(img1, img2, cams, work / f"model_house_{a}-{b}_variant",
                                    variant_cfg, seed_from=base, force=force)
                house_runs.append(measure_house(load_run(root_v), (a, b), label_v, vertical,
                                                long_dir, how))
        if house_runs and all(r.plane_of("side wall") is None for r in house_runs):
            notes.append("No run found a side wall (a plane with its normal within "
                         f"{CLASS_TOL_DEG:g}° of the house's long edges), so only the front "
                         "wall – ground angle has a 90° truth here.")
        for r in house_runs:
            if r.plane_of("front wall") is not None:
                speed_src = (r.root, r.plane_of("front wall"), r.references.get("front wall"),
                             f"Model House {r.name}, front wall (plane {r.plane_of('front wall')})")
                break
        if house_runs:
            first = house_runs[0]
            png = first.root / "render" / "normals.png"
            if png.exists():
                name = f"normals_model_house_{first.pair[0]}-{first.pair[1]}.png"
                shutil.copy2(png, out / name)
                notes.append(f"Normals drawn by the pipeline on pair {first.name}: "
                             f"[{name}]({name}) (from `{png}`).")
    text_house = house_section(house_runs, notes, csv_rows)

    # 3. RHE speed
    text_speed = ""
    if rhe_pairs > 0:
        if speed_src is None:
            wl = next((sp for sp in sample_planes if sp.match is not None), None)
            if wl is not None:
                tp = truth.plane(wl.true_id)
                speed_src = (root, wl.match.found_id, tp.normal,
                             f"data_samples, {wl.name} (plane {wl.match.found_id})")
        if speed_src is not None:
            speed, n_edges, worst = rhe_speed_on_run(speed_src[0], speed_src[1],
                                                     speed_src[2], n_pairs=rhe_pairs)
            text_speed = speed_section(speed, speed_src[3], n_edges, worst, csv_rows)

    params = dict(out=out_dir, preset=preset, overrides=overrides, pairs=tuple(pairs),
                  rhe_pairs=rhe_pairs, work=work_arg)
    head = ["# Surface normals and RHE on real pipeline runs (Barath & Hajder, 4.2)\n\n",
            f"Command: `{command_line(params)}`\n\n",
            f"Run: {started:%Y-%m-%d %H:%M} UTC on {host_summary()}; "
            f"{time.perf_counter() - t0:.0f} s (pipeline runs cached in `{work}`: a rerun "
            "skips their stages).\n\n",
            f"Every run: `hafpipe run … --config {preset or 'default'}` with "
            + ", ".join(f"`--set '{o}'`" for o in (*BENCH_OVERRIDES, *overrides))
            + ". Normals are in camera-1 coordinates, pointing away from camera 1. "
            "HA@SOURCE / HAF@SOURCE = HA / HAF on that AC source; RHE (NCC) = the edge "
            "with the best photo-consistency, RHE MIN = the edge with the lowest RMS on the "
            "plane's points (the paper's).\n\n"]
    md = "".join(head) + text_samples + "\n" + text_house + "\n" + text_speed
    write_text_atomic(out / "normals.csv", csv_text(csv_rows))
    return write_text_atomic(out / "normals.md", md)
