"""``hafpipe bench affine`` — accuracy of each AC source, and its effect on H.

Three questions on real and rendered image pairs with a known plane
homography:

1. **How accurate is each source of affine correspondences (ACs)?** The
   relative error ``‖A − J‖_F / ‖J‖_F`` against the true Jacobian
   ``J = affine_from_homography(H, x1)`` of the match's true plane
   (:func:`relative_affine_error`), median and 90th percentile over the
   *correct* matches: those whose transfer error under the true H is below
   :data:`CORRECT_PX`. Sources (:data:`SOURCES`):

   * ``asift`` — ASIFT's local affine frames (:mod:`hafpipe.features.asift`);
   * ``delaunay/3pt`` — the paper's (section 4.2): Delaunay triangles of the
     true plane's correct matches, the 3PT homography of each triangle with
     the true F, its affine at each vertex, averaged per point
     (:func:`hafpipe.features.delaunay.delaunay_affines`,
     :func:`~hafpipe.features.delaunay.mean_per_point`). Where F is not
     defined (graf and homogr are single-plane pairs: every
     ``[e2]× H`` is a valid F and picking one would feed the answer in)
     ``delaunay/affine`` replaces it: each triangle's own affine map, fitted
     exactly to its 3 vertices (:func:`triangle_affines`), averaged per point.
     Dense ASIFT matches make tiny triangles, whose affines magnify the
     point noise; the accuracy table therefore also shows the same source on
     the correct matches thinned to one per :data:`DELAUNAY_GRID_PX` cell
     (``… px grid``; accuracy only, it has ACs at few points);
   * ``refined`` — photometric refinement of the ASIFT AC
     (:func:`hafpipe.features.refine_affine.refine_affines`, the ``affine``
     section's patch radius and NCC threshold); only accepted ACs count, and
     the share accepted is reported;
   * ``refined+epi`` — the refined ACs made consistent with the true F
     (:func:`hafpipe.features.epipolar.correct_affines`), where F is known.
     The correction moves the points too: J is evaluated at the corrected x1.

2. **What does that do to the homographies?** Per true plane, every method
   runs on the same points: the plane's correct matches that have an AC
   from every source (so that no source gets a different point set).
   Methods: OpenCV ``RANSAC`` and ``USAC_MAGSAC``, 3PT-RANSAC (where F is
   known), and HA-RSC / HAF-RSC with each AC source
   (:func:`hafpipe.methods.estimate_plane`, the ``estimate``
   section; ``derived=True`` for Delaunay ACs; refined ACs bring their
   refined x2, epipolar-corrected ones their corrected x1 and x2; HAF only
   where F is known). Two settings: ``all`` correct matches, and ``sparse``
   — :data:`SPARSE_POINTS` of them drawn at random, :data:`SPARSE_DRAWS`
   seeded draws, median error over draws (a failed estimate counts as
   infinite; the CSV also has the mean of the successful ones) — where few
   points must be helped by the affines. Errors (px), per data set:

   * homogr: mean transfer error ‖H(x_A) − x_B‖ on the annotated
     validation points (label 1 rows of ``_pts.txt``, A = image 1);
   * data_samples, graf: mean ‖H(x1) − H_true(x1)‖ over the plane's points
     used for the fit;
   * Model House: RMS ‖H(c1) − c2‖ over the plane's ground-truth corner
     matches (``nview-corners``), whose own noise (0.3–0.5 px) is a floor:
     the true H's RMS on them is reported as method ``true H``.

3. **How fast is the refinement?** ms per AC (wall and CPU) of the batched
   LK refinement of each pair's correct matches and of per-patch ECC on a
   subset, timed with :mod:`hafpipe.bench.affine_speed`'s helper.

Ground truth per data set (:data:`DATASETS`):

* ``data_samples`` — the rendered building corner (``truth.json``): each
  plane's H; the plane of a match is ``labels_1.png`` at its x1; true F.
* ``graf`` — Oxford graf 1→2 and 1→3, ``H1to2p``/``H1to3p``
  (Mikolajczyk et al., IJCV 2005).
* ``homogr`` — the Lebeda–Matas pairs (BMVC 2012): image 1 = A, image 2 =
  B, true H = ``_model.txt⁻¹`` (the file maps B to A).
* ``model_house`` — Oxford VGG Model House (Werner & Zisserman, ECCV 2002),
  consecutive views, with the ground truth of ``hafpipe eval vgg``: planes
  fitted to the 3D points, each plane's H and ground-truth corner matches
  (:func:`hafpipe.eval.vgg.fit_world_planes`,
  :func:`hafpipe.eval.vgg.pair_truth`), F from the cameras; a match belongs
  to the plane whose ground-truth corners' convex hull in image 1 contains
  x1 (the one with the lowest transfer error if several).

Matches are cached per image pair (ASIFT costs seconds per image) as
versioned ``.npz`` files keyed by the match configuration and the images'
content (:func:`cached_matches`).
"""
from __future__ import annotations

import csv
import dataclasses
import datetime as _dt
import io
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ..config import load_config
from ..errors import HafpipeError, InputError
from ..report import code_state, load_summary, markdown_table
from ..features import asift
from ..features.delaunay import delaunay_affines, delaunay_triangles, mean_per_point
from ..features.epipolar import correct_affines
from ..features.refine_affine import refine_affines
from ..geometry import affine_from_homography, apply_homography, normalize_homography
from ..io import schema
from ..io.atomic import write_text_atomic
from ..io.images import read_image
from ..io.matrices import read_homography
from ..methods import estimate_plane
from ..metrics import mean_transfer_error, rms_transfer_error
from .affine_speed import relative_affine_error
from .common import DATA_ROOT, PROJECT_ROOT, mean_transfer_vs_truth, timed

log = logging.getLogger(__name__)

__all__ = [
    "DATASETS", "SOURCES", "CORRECT_PX", "TruePlane", "Pair", "PairResult",
    "relative_affine_error", "triangle_affines", "load_pairs", "cached_matches", "evaluate_pair",
    "run_bench",
]

#: Data sets, in report order.
DATASETS = ("data_samples", "graf", "homogr", "model_house")

#: AC sources, in report order (``delaunay`` is ``delaunay/3pt`` with F,
#: ``delaunay/affine`` without).
SOURCES = ("asift", "delaunay", "refined", "refined+epi")

#: Sources of the accuracy table: :data:`SOURCES` and ``delaunay-grid``, the
#: Delaunay source on the correct matches thinned to one per
#: :data:`DELAUNAY_GRID_PX` cell (accuracy only: it has ACs at few points).
ACCURACY_SOURCES = ("asift", "delaunay", "delaunay-grid", "refined", "refined+epi")

#: Cell size (px of image 1) of the thinned Delaunay variant.
DELAUNAY_GRID_PX = 32.0

#: Pixels: a match is correct when its transfer error under the true H is below this.
CORRECT_PX = 3.0

#: ``sparse`` setting: points per draw and seeded draws per plane.
SPARSE_POINTS = 16
SPARSE_DRAWS = 10

#: A plane enters the homography part with at least this many common points.
MIN_PLANE_POINTS = 20

#: ECC is timed on at most this many ACs per pair (it is slow).
ECC_TIMING_ACS = 200

CACHE_KIND = "hafpipe.bench.affine_matches"
CACHE_VERSION = 1


# --------------------------------------------------------------------------- ground truth

@dataclass(frozen=True)
class TruePlane:
    """One plane with a known homography.

    Attributes
    ----------
    name : str
    H : (3, 3), x2 ≃ H x1, ``H[2, 2] = 1``.
    check : (M, 2), (M, 2) or None
        Validation point pairs (x1, x2) for the homography error (homogr:
        the annotated points; Model House: the ground-truth corner matches).
        None: the error is measured against H on the fitted points.
    check_stat : {"mean", "rms"}
        How the check points' transfer errors are summarised.
    """

    name: str
    H: np.ndarray
    check: tuple[np.ndarray, np.ndarray] | None = None
    check_stat: str = "mean"


@dataclass(frozen=True)
class Pair:
    """An image pair of one data set with its ground truth.

    Attributes
    ----------
    dataset, name : str
    image1, image2 : Path
    planes : tuple of TruePlane
    F : (3, 3) or None — ``x2ᵀ F x1 = 0`` where defined (not on a
        single-plane pair).
    assign : callable ``(x1, x2) -> (N,) int``
        Index into ``planes`` of the plane a match lies on, −1 for none.
    """

    dataset: str
    name: str
    image1: Path
    image2: Path
    planes: tuple[TruePlane, ...]
    F: np.ndarray | None
    assign: Callable[[np.ndarray, np.ndarray], np.ndarray] = field(repr=False)

    @property
    def label(self) -> str:
        return f"{self.dataset}/{self.name}"


def _single_plane(x1, x2):
    return np.zeros(len(x1), np.int64)


def default_data_root() -> Path:
    """``../shared/data`` beside the project root."""
    return DATA_ROOT.resolve()


def _data_samples_pairs(folder: Path) -> list[Pair]:
    from ..io.truth import load_truth

    truth = load_truth(folder / "truth.json")
    labels, _ = read_image(folder / truth.files["labels_1"])
    ids = {p.id: k for k, p in enumerate(truth.planes)}
    lut = np.full(256, -1, np.int64)
    for pid, k in ids.items():
        lut[pid] = k
    h, w = labels.shape

    def assign(x1, x2):
        c = np.clip(np.rint(x1[:, 0]).astype(np.int64), 0, w - 1)
        r = np.clip(np.rint(x1[:, 1]).astype(np.int64), 0, h - 1)
        return lut[labels[r, c]]

    planes = tuple(TruePlane(p.name, normalize_homography(p.H)) for p in truth.planes)
    name = str(truth.extra.get("name", folder.name))
    return [Pair("data_samples", name, folder / truth.files["image_1"],
                 folder / truth.files["image_2"], planes, np.asarray(truth.F, float), assign)]


def _graf_pairs(folder: Path) -> list[Pair]:
    pairs = []
    for k in (2, 3):
        img2, Hf = folder / f"img{k}.ppm", folder / f"H1to{k}p"
        if not (folder / "img1.ppm").is_file() or not img2.is_file() or not Hf.is_file():
            continue
        H = normalize_homography(read_homography(Hf))
        pairs.append(Pair("graf", f"1-{k}", folder / "img1.ppm", img2,
                          (TruePlane("graf", H),), None, _single_plane))
    return pairs


def _homogr_pairs(folder: Path) -> list[Pair]:
    pairs = []
    for d in sorted(p for p in folder.iterdir() if p.is_dir()):
        name = d.name
        imgs = {s: sorted(d.glob(f"{name}{s}.*")) for s in "AB"}
        model, pts = d / f"{name}_model.txt", d / f"{name}_pts.txt"
        if not (imgs["A"] and imgs["B"] and model.is_file() and pts.is_file()):
            continue
        # _model.txt maps B to A (x_A ≃ H x_B); image 1 = A, so x2 ≃ H⁻¹ x1.
        H = normalize_homography(np.linalg.inv(read_homography(model)))
        rows = np.loadtxt(pts, ndmin=2)
        v = rows[rows[:, 6] == 1]
        check = (v[:, 0:2] / v[:, 2:3], v[:, 3:5] / v[:, 5:6])
        pairs.append(Pair("homogr", name, imgs["A"][0], imgs["B"][0],
                          (TruePlane(name, H, check, "mean"),), None, _single_plane))
    return pairs


def _house_pairs(folder: Path) -> list[Pair]:
    """Model House pairs with the ground truth of ``hafpipe eval vgg``.

    Planes, their H and their ground-truth corner matches come from
    :func:`hafpipe.eval.vgg.fit_world_planes` and
    :func:`hafpipe.eval.vgg.pair_truth` (default
    :class:`~hafpipe.eval.vgg.VGGOptions`), so that both benchmarks score
    against the same planes. A match lies on the plane whose corner
    matches' convex hull in image 1 contains x1 — the one with the lowest
    transfer error where hulls overlap (occlusion): the image region, not
    only a small transfer error, decides which Jacobian is the true one.
    """
    from scipy.spatial import Delaunay

    from ..datasets.vgg import read_sequence
    from ..eval.vgg import fit_world_planes, pair_truth

    seq = read_sequence(folder)
    X, table = seq.points3d(), seq.track_table()
    world = fit_world_planes(X)
    pairs = []
    for v1, v2 in seq.pairs():
        if v1.P is None or v2.P is None or v1.corners is None or v2.corners is None:
            continue
        truth = pair_truth(seq, v1, v2, world, X, table)
        planes, hulls = [], []
        for pt in truth.planes:
            try:
                hull = Delaunay(pt.x1)
            except Exception:  # qhull: collinear corners
                continue
            planes.append(TruePlane(pt.name, normalize_homography(pt.H), (pt.x1, pt.x2), "rms"))
            hulls.append(hull)
        if not planes:
            continue
        Hs = np.stack([p.H for p in planes])

        def assign(x1, x2, hulls=hulls, Hs=Hs):
            inside = np.stack([h.find_simplex(x1) >= 0 for h in hulls])          # (K, N)
            err = np.linalg.norm(apply_homography(Hs, x1) - x2, axis=-1)        # (K, N)
            err = np.where(inside, err, np.inf)
            best = np.argmin(err, axis=0)
            return np.where(inside.any(axis=0), best, -1).astype(np.int64)

        pairs.append(Pair("model_house", truth.name, v1.image, v2.image, tuple(planes),
                          truth.F, assign))
    return pairs


def load_pairs(datasets, data_root=None, data_samples=None, notes=None) -> list[Pair]:
    """The image pairs of the requested data sets that are present.

    Parameters
    ----------
    datasets : iterable of names from :data:`DATASETS`.
    data_root : folder holding ``oxford_affine/``, ``homogr/``, ``vgg/``
        (default :func:`default_data_root`).
    data_samples : the rendered sample's folder (default the project's
        ``data_samples/``).
    notes : list, optional — a line is appended for each skipped data set.
    """
    root = Path(data_root) if data_root is not None else default_data_root()
    notes = [] if notes is None else notes
    where = {
        "data_samples": (Path(data_samples) if data_samples is not None
                         else PROJECT_ROOT / "data_samples"),
        "graf": root / "oxford_affine" / "graf",
        "homogr": root / "homogr",
        "model_house": root / "vgg" / "model_house",
    }
    readers = {"data_samples": _data_samples_pairs, "graf": _graf_pairs,
               "homogr": _homogr_pairs, "model_house": _house_pairs}
    pairs = []
    for name in datasets:
        folder = where[name]
        if not folder.is_dir():
            notes.append(f"{name}: skipped, {folder} not found")
            continue
        got = readers[name](folder)
        if not got:
            notes.append(f"{name}: skipped, no usable pair in {folder}")
        pairs.extend(got)
    return pairs


# --------------------------------------------------------------------------- ACs

def triangle_affines(x1: np.ndarray, x2: np.ndarray, max_edge_factor: float = 4.0):
    """Each Delaunay triangle's own affine map, fitted exactly to its 3 vertices.

    The F-free counterpart of :func:`~hafpipe.features.delaunay.delaunay_affines`
    for single-plane pairs: with edge matrices ``D_i = [x_i,b − x_i,a,
    x_i,c − x_i,a]`` (2×2, columns) the map is ``A = D2 D1⁻¹``, the same at
    the three vertices.

    Parameters
    ----------
    x1, x2 : (N, 2).
    max_edge_factor : see :func:`~hafpipe.features.delaunay.delaunay_triangles`.

    Returns
    -------
    point : (M,) vertex index of each AC; A : (M, 2, 2); triangle : (M,).
    """
    tri = delaunay_triangles(x1, max_edge_factor)
    if len(tri) == 0:
        return np.empty(0, np.int64), np.empty((0, 2, 2)), np.empty(0, np.int64)
    D1 = np.swapaxes(x1[tri[:, 1:]] - x1[tri[:, :1]], 1, 2)
    D2 = np.swapaxes(x2[tri[:, 1:]] - x2[tri[:, :1]], 1, 2)
    det = np.linalg.det(D1)
    ok = np.abs(det) > 1e-9 * np.einsum("nij,nij->n", D1, D1)
    ids = np.nonzero(ok)[0]
    A = D2[ids] @ np.linalg.inv(D1[ids])
    return tri[ids].ravel(), np.repeat(A, 3, axis=0), np.repeat(ids, 3)


def _grid_thin(x: np.ndarray, plane: np.ndarray, cell: float) -> np.ndarray:
    """Indices keeping the first point (best ratio: matches are sorted) per grid cell and plane."""
    if len(x) == 0:
        return np.zeros(0, np.int64)
    key = np.column_stack([plane, np.floor(x / cell).astype(np.int64)])
    _, first = np.unique(key, axis=0, return_index=True)
    return np.sort(first)


def _delaunay_source(x1, x2, plane, n_planes, F, max_edge_factor) -> np.ndarray:
    """Per-point Delaunay ACs of each plane's points (N, 2, 2), NaN where none.

    With F: the paper's 3PT-per-triangle affines
    (:func:`~hafpipe.features.delaunay.delaunay_affines`); without:
    :func:`triangle_affines`. Several ACs of a point are averaged.
    """
    out = np.full((len(x1), 2, 2), np.nan)
    for k in range(n_planes):
        idx = np.nonzero(plane == k)[0]
        if len(idx) < 3:
            continue
        if F is not None:
            p, A, _ = delaunay_affines(x1[idx], x2[idx], F, max_edge_factor=max_edge_factor)
        else:
            p, A, _ = triangle_affines(x1[idx], x2[idx], max_edge_factor)
        if len(p):
            out[idx] = mean_per_point(len(idx), p, A)[0]
    return out


@dataclass
class SourceACs:
    """One source's ACs of a pair's matches (NaN rows where it has none)."""

    name: str
    x1: np.ndarray
    x2: np.ndarray
    A: np.ndarray
    derived: bool = False

    @property
    def valid(self) -> np.ndarray:
        return np.all(np.isfinite(self.A), axis=(1, 2))


@dataclass
class PairResult:
    """Everything measured on one pair (see :func:`evaluate_pair`)."""

    pair: Pair
    accuracy: list[dict]
    homography: list[dict]
    speed: dict
    notes: list[str]


# --------------------------------------------------------------------------- matches cache

def cached_matches(pair: Pair, match_cfg: dict, cache_dir: Path | None, grey=None):
    """ASIFT matches of a pair, from the cache when it is up to date.

    The cache file ``<cache_dir>/<dataset>_<pair>.npz`` (kind
    :data:`CACHE_KIND`) stores every :class:`~hafpipe.features.asift.Matches`
    field, the seconds matching took and a fingerprint of the match
    configuration and of both images' bytes; a different fingerprint means
    it is recomputed and rewritten.

    Returns
    -------
    matches : Matches; seconds : float (of the original matching); cached : bool.
    """
    from ..pipeline import file_digest, stable_hash

    fp = stable_hash({"match": match_cfg, "image1": file_digest(pair.image1),
                      "image2": file_digest(pair.image2)})
    path = None
    if cache_dir is not None:
        path = Path(cache_dir) / f"{pair.dataset}_{pair.name}.npz"
        if path.is_file():
            try:
                doc = schema.load_npz(path, CACHE_KIND, CACHE_VERSION)
                if str(doc["fingerprint"]) == fp:
                    names = [f.name for f in dataclasses.fields(asift.Matches)]
                    return (asift.Matches(**{k: doc[k] for k in names}),
                            float(doc["seconds"]), True)
            except InputError as exc:
                log.warning("affine bench: ignoring cache %s: %s", path, exc)
    g1, g2 = grey if grey is not None else (read_image(pair.image1)[0], read_image(pair.image2)[0])
    t0 = time.perf_counter()
    m = asift.match(g1, g2, match_cfg)
    seconds = time.perf_counter() - t0
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        schema.save_npz(path, CACHE_KIND, CACHE_VERSION, fingerprint=np.array(fp),
                        seconds=np.float64(seconds), **dataclasses.asdict(m))
    return m, seconds, False


# --------------------------------------------------------------------------- evaluation

def _quantile(v, q):
    return float(np.percentile(v, q)) if len(v) else math.nan


def _plane_error(plane: TruePlane, H: np.ndarray, x1_fit: np.ndarray) -> float:
    """The homography error of the module docstring, in pixels."""
    if plane.check is None:
        return mean_transfer_vs_truth(H, plane.H, x1_fit)
    error = rms_transfer_error if plane.check_stat == "rms" else mean_transfer_error
    return error(H, *plane.check)


def _methods(has_F: bool, sources: list[str]) -> list[tuple[str, str | None]]:
    """(estimator, AC source) pairs of the homography part."""
    out = [("opencv", None), ("magsac", None)] + ([("3pt", None)] if has_F else [])
    out += [("ha", s) for s in sources]
    if has_F:
        out += [("haf", s) for s in sources]
    return out


def method_label(method: str, source: str | None) -> str:
    return method if source is None else f"{method}@{source}"


def _estimate(method, source, acs: dict, idx, F, section):
    """Run one method on the common points ``idx``; returns H or raises HafpipeError."""
    if source is None:
        a = acs["asift"]
        return estimate_plane(method, a.x1[idx], a.x2[idx], None, F, section)[0]
    s = acs[source]
    return estimate_plane(method, s.x1[idx], s.x2[idx], s.A[idx], F, section,
                          derived=s.derived)[0]


def evaluate_pair(pair: Pair, cfg: dict, cache_dir=None, sparse_points=SPARSE_POINTS,
                  sparse_draws=SPARSE_DRAWS, seed=0, ecc_n=ECC_TIMING_ACS,
                  log_fn=None) -> PairResult:
    """All measurements on one pair: AC accuracy, homographies, speed.

    Parameters
    ----------
    pair : Pair.
    cfg : resolved configuration (:func:`hafpipe.config.load_config`): its
        ``match``, ``affine`` (patch radius, NCC threshold, Delaunay edge
        factor) and ``estimate`` sections are used.
    cache_dir : folder of the match cache, or None (no cache).
    sparse_points, sparse_draws : the ``sparse`` setting (0 draws = skip).
    seed : seed of the sparse draws.
    ecc_n : ACs refined with ECC for its timing (0 = skip).

    Returns
    -------
    PairResult with rows (dicts) for the accuracy and homography tables and
    one speed row.
    """
    say = log_fn or (lambda msg: None)
    notes: list[str] = []
    g1, g2 = read_image(pair.image1)[0], read_image(pair.image2)[0]
    m, match_s, cached = cached_matches(pair, cfg["match"], cache_dir, (g1, g2))
    say(f"{pair.label}: {len(m)} matches ({'cached' if cached else f'{match_s:.1f} s'})")
    n = len(m)
    x1, x2 = m.x1, m.x2
    plane = pair.assign(x1, x2) if n else np.zeros(0, np.int64)
    Hs = np.stack([p.H for p in pair.planes])
    err = np.full(n, np.inf)
    on = plane >= 0
    err[on] = np.linalg.norm(apply_homography(Hs[plane[on]], x1[on][:, None, :])[:, 0]
                             - x2[on], axis=1)
    correct = err < CORRECT_PX
    ci = np.nonzero(correct)[0]
    has_F = pair.F is not None
    aff = cfg["affine"]

    # --- sources, on the correct matches (rows = ci)
    xc1, xc2, pc = x1[ci], x2[ci], plane[ci]
    acs = {"asift": SourceACs("asift", xc1, xc2, m.A[ci])}
    dl_name = "delaunay/3pt" if has_F else "delaunay/affine"
    acs["delaunay"] = SourceACs(dl_name, xc1, xc2,
                                _delaunay_source(xc1, xc2, pc, len(pair.planes), pair.F,
                                                 aff["max_edge_factor"]), derived=True)
    # Accuracy only: the same on a grid-thinned subset (triangles of a useful size).
    grid = np.zeros(len(ci), bool)
    grid[_grid_thin(xc1, pc, DELAUNAY_GRID_PX)] = True
    A_grid = np.full((len(ci), 2, 2), np.nan)
    A_grid[grid] = _delaunay_source(xc1[grid], xc2[grid], pc[grid], len(pair.planes), pair.F,
                                    aff["max_edge_factor"])
    extra = {"delaunay-grid": SourceACs(f"{dl_name} {DELAUNAY_GRID_PX:g} px grid",
                                        xc1, xc2, A_grid, derived=True)}

    radius = aff["refine_patch_radius"]
    wall = cpu = math.nan
    if len(ci):
        r, wall, cpu = timed(lambda: refine_affines(g1, g2, xc1, xc2, m.A[ci], radius,
                                                    min_ncc=aff["refine_min_ncc"]))
        acc = np.asarray(r.accepted, bool)
        A_ref = np.where(acc[:, None, None], r.A, np.nan)
        x2_ref = np.where(acc[:, None], r.x2, np.nan)
    else:
        acc = np.zeros(0, bool)
        A_ref, x2_ref = np.zeros((0, 2, 2)), np.zeros((0, 2))
    acs["refined"] = SourceACs("refined", xc1, x2_ref, A_ref)
    if has_F:
        x1e, x2e, Ae = (np.full_like(a, np.nan) for a in (xc1, xc2, A_ref))
        if acc.any():
            x1e[acc], x2e[acc], Ae[acc] = correct_affines(pair.F, xc1[acc], x2_ref[acc],
                                                          A_ref[acc])
        acs["refined+epi"] = SourceACs("refined+epi", x1e, x2e, Ae)
    sources = [s for s in SOURCES if s in acs]

    # --- ECC timing on a subset (speed only)
    ecc_ms = ecc_cpu_ms = math.nan
    if ecc_n and len(ci):
        sub = np.random.default_rng(seed).permutation(len(ci))[:ecc_n]
        _, w, c = timed(lambda: refine_affines(g1, g2, xc1[sub], xc2[sub], m.A[ci][sub], radius,
                                               method="ecc", min_ncc=aff["refine_min_ncc"]))
        ecc_ms, ecc_cpu_ms = 1e3 * w / len(sub), 1e3 * c / len(sub)

    # --- 1. accuracy: J at each source's own x1 (epipolar correction moves it)
    accuracy = []
    for s in ACCURACY_SOURCES:
        a = acs.get(s, extra.get(s))
        if a is None:
            continue
        ok = a.valid
        J = affine_from_homography(Hs[pc[ok]], a.x1[ok][:, None, :])[:, 0]
        e = relative_affine_error(a.A[ok], J)
        share = float(acc.mean()) if s.startswith("refined") and len(ci) else math.nan
        accuracy.append({
            "section": "accuracy", "dataset": pair.dataset, "pair": pair.name,
            "source": a.name, "n_matches": n, "n_correct": len(ci), "n_acs": int(ok.sum()),
            "accepted_share": share,
            "err_median": _quantile(e, 50), "err_p90": _quantile(e, 90)})
        say(f"  {a.name:>16}: {ok.sum():6d} ACs, median {accuracy[-1]['err_median']:.4f}, "
            f"p90 {accuracy[-1]['err_p90']:.4f}")

    # --- 2. homographies: per plane, on the points every source has an AC for
    section = cfg["estimate"]
    common = np.logical_and.reduce([acs[s].valid for s in sources])
    methods = _methods(has_F, sources)
    homog = []
    for k, tp in enumerate(pair.planes):
        idx_all = np.nonzero(common & (pc == k))[0]
        if len(idx_all) < MIN_PLANE_POINTS:
            notes.append(f"{pair.label} {tp.name}: {len(idx_all)} common points "
                         f"(< {MIN_PLANE_POINTS}), left out of the homography tables")
            continue
        rng = np.random.default_rng([seed, k])
        draws = [("all", idx_all)]
        if sparse_draws and sparse_points and len(idx_all) > sparse_points:
            draws += [("sparse", np.sort(rng.choice(idx_all, sparse_points, replace=False)))
                      for _ in range(sparse_draws)]
        errs: dict[tuple[str, str], list[float]] = {}
        fails: dict[tuple[str, str], int] = {}
        for setting, idx in draws:
            for method, source in methods:
                key = (setting, method_label(method, source))
                try:
                    H = _estimate(method, source, acs, idx, pair.F, section)
                    errs.setdefault(key, []).append(_plane_error(tp, H, xc1[idx]))
                except HafpipeError:
                    fails[key] = fails.get(key, 0) + 1
                    errs.setdefault(key, [])
            if tp.check is not None and tp.check_stat == "rms":
                errs.setdefault((setting, "true H"), []).append(_plane_error(tp, tp.H, xc1[idx]))
        for (setting, label), v in errs.items():
            homog.append({
                "section": "homography", "dataset": pair.dataset, "pair": pair.name,
                "plane": tp.name, "setting": setting, "method": label,
                "n_points": len(idx_all) if setting == "all" else sparse_points,
                "n_draws": len(v) + fails.get((setting, label), 0),
                "n_failed": fails.get((setting, label), 0),
                # A failed estimate counts as an infinite error in the median.
                "error_px": float(np.median(v + [math.inf] * fails.get((setting, label), 0)))
                if v or fails.get((setting, label), 0) else math.nan,
                "error_mean_px": float(np.mean(v)) if v else math.nan,
                "error_kind": ("rms corners" if tp.check_stat == "rms" else "mean validation")
                if tp.check is not None else "mean vs true H"})

    speed = {"section": "speed", "dataset": pair.dataset, "pair": pair.name,
             "n_acs": len(ci), "accepted_share": float(acc.mean()) if len(ci) else math.nan,
             "lk_ms_per_ac_wall": 1e3 * wall / max(len(ci), 1),
             "lk_ms_per_ac_cpu": 1e3 * cpu / max(len(ci), 1),
             "ecc_ms_per_ac_wall": ecc_ms, "ecc_ms_per_ac_cpu": ecc_cpu_ms,
             "match_seconds": match_s}
    return PairResult(pair, accuracy, homog, speed, notes)


# --------------------------------------------------------------------------- report

def _pct(v) -> str:
    return "—" if v is None or not np.isfinite(v) else f"{100 * v:.1f} %"


def _num(v, fmt="{:.3f}") -> str:
    return "—" if v is None or not np.isfinite(v) else fmt.format(v)


def _cell(row: dict) -> str:
    """A homography error cell: the median, and how many draws failed."""
    v = row["error_px"]
    text = "∞" if v == math.inf else _num(v)
    return text + (f" ({row['n_failed']} failed)" if row["n_failed"] else "")


def _source_key(name: str) -> str:
    if name.startswith("delaunay"):
        return "delaunay-grid" if name.endswith("grid") else "delaunay"
    return name


def summary_accuracy(accuracy: list[dict]) -> list[dict]:
    """Per data set and source: the medians over its pairs are not pooled —
    the median over pairs of the per-pair medians (one pair, one vote)."""
    out = []
    for ds in DATASETS:
        rows = [r for r in accuracy if r["dataset"] == ds]
        if not rows:
            continue
        entry = {"dataset": ds, "pairs": len({r["pair"] for r in rows})}
        for s in ACCURACY_SOURCES:
            v = [r["err_median"] for r in rows if _source_key(r["source"]) == s
                 and np.isfinite(r["err_median"])]
            entry[s] = float(np.median(v)) if v else math.nan
        out.append(entry)
    return out


def render_markdown(results: list[PairResult], command: str, notes: list[str],
                    started: str, seconds: float, machine: str,
                    sparse_points: int = SPARSE_POINTS) -> str:
    acc = [r for res in results for r in res.accuracy]
    hom = [r for res in results for r in res.homography]
    spd = [res.speed for res in results]
    lines = ["# AC accuracy and its effect on homographies (`hafpipe bench affine`)", "",
             f"Command: `{command}`  ", f"Date: {started}, {seconds:.0f} s in total  ",
             f"Machine: {machine}", ""]
    lines += [
        "Data: the rendered `data_samples/` corner; Oxford graf (Mikolajczyk et al., IJCV 2005); "
        "the Lebeda–Matas homogr pairs (Lebeda, Matas & Chum, BMVC 2012); Oxford VGG Model House "
        "(Werner & Zisserman, ECCV 2002). Protocol: see the docstring of "
        "`hafpipe/bench/affine.py`. In short: a match is *correct* when its transfer error under "
        f"its true plane's H is < {CORRECT_PX:g} px; AC error = ‖A − J‖_F/‖J‖_F against the "
        "true Jacobian J of that H, over the correct matches that have an AC of the source. "
        "`delaunay/3pt` = the paper's Delaunay/3PT affines with the true F, on the true plane's "
        "correct matches (an ideal segmentation), averaged per point; on single-plane pairs "
        "(graf, homogr) F is not defined, so `delaunay/affine` — each triangle's exact affine map "
        "of its 3 vertices, averaged per point — takes its place. `delaunay-grid` = the same on "
        "the correct matches thinned to the best-ratio match per "
        f"{DELAUNAY_GRID_PX:g} px cell of image 1 (larger triangles; accuracy only). "
        "`refined` = photometric LK "
        "refinement of the ASIFT AC (accepted ACs only); `refined+epi` = then made consistent "
        "with the true F (data_samples, Model House).", ""]
    if notes:
        lines += ["Notes:", ""] + [f"- {s}" for s in notes] + [""]

    lines += ["## 1. AC accuracy", "",
              "Median relative error per data set and source (median over the pairs' medians):", ""]
    summ = summary_accuracy(acc)
    header = ["data set", "pairs"] + list(ACCURACY_SOURCES)
    lines.append(markdown_table(header,
                                [[e["dataset"], str(e["pairs"])]
                                 + [_pct(e[s]) for s in ACCURACY_SOURCES] for e in summ],
                                align="ll".ljust(len(header), "r")))
    target = [r for r in acc if r["source"] == "refined"
              and (r["dataset"], r["pair"]) in (("graf", "1-2"), ("data_samples", "corner"))]
    if target:
        lines += ["Target (refined ≤ 3 % median on graf 1→2 and on the rendered scene): "
                  + "; ".join(f"{r['dataset']} {r['pair']}: {_pct(r['err_median'])} "
                              f"({'met' if r['err_median'] <= 0.03 else 'missed'})"
                              for r in target), ""]
    lines += ["Per pair (correct = matches within 3 px of the true H; ACs = correct matches with "
              "an AC of the source; accepted = share of the correct matches whose refinement "
              "was accepted):", ""]
    lines.append(markdown_table(
        ["data set", "pair", "source", "matches", "correct", "ACs", "accepted", "median", "p90"],
        [[r["dataset"], r["pair"], r["source"], str(r["n_matches"]), str(r["n_correct"]),
          str(r["n_acs"]), _pct(r["accepted_share"]), _pct(r["err_median"]), _pct(r["err_p90"])]
         for r in acc], align="lllrrrrrr"))

    lines += ["## 2. Effect on the homographies", "",
              "Each plane's methods run on the same points: its correct matches that have an AC "
              "from every source (HA/HAF with refined ACs use the refined x2, with `refined+epi` "
              "the corrected x1, x2; OpenCV, MAGSAC, 3PT the matches as detected). Error in px: "
              "homogr — mean transfer error on the annotated validation points (A → B); "
              "data_samples, graf — mean ‖H(x1) − H_true(x1)‖ over the plane's points used; "
              "Model House — RMS on the plane's ground-truth corner matches (`true H` = the "
              "floor set by the corners' own noise). RANSAC threshold "
              "and iterations from the `estimate` section. — = not applicable (no F); "
              "\"(k failed)\" = draws where the method returned no H, counted as an infinite "
              "error in the median. Data-set rows: median over its planes.", ""]
    labels = []
    for r in hom:
        if r["method"] not in labels:
            labels.append(r["method"])
    order = (["true H", "opencv", "magsac", "3pt"]
             + [method_label(mth, s) for mth in ("ha", "haf") for s in SOURCES])
    labels = [lb for lb in order if lb in labels] + [lb for lb in labels if lb not in order]
    for setting, title in (("all", "all common points"),
                           ("sparse", f"{sparse_points} random common points, median over draws")):
        rows = [r for r in hom if r["setting"] == setting]
        if not rows:
            continue
        planes = []
        for r in rows:
            key = (r["dataset"], r["pair"], r["plane"])
            if key not in planes:
                planes.append(key)
        table = []
        for key in planes:
            got = {r["method"]: r for r in rows if (r["dataset"], r["pair"], r["plane"]) == key}
            npts = next(iter(got.values()))["n_points"]
            table.append([key[0], key[1], key[2], str(npts)]
                         + [_cell(got[lb]) if lb in got else "—" for lb in labels])
        for ds in DATASETS:
            drows = [r for r in rows if r["dataset"] == ds]
            if not drows:
                continue
            cells = []
            for lb in labels:
                v = [r["error_px"] for r in drows if r["method"] == lb]
                cells.append(_num(float(np.median(v))) if v else "—")
            table.append([f"**{ds} median**", "", "", ""] + cells)
        lines += [f"### Setting `{setting}`: {title}", ""]
        header = ["data set", "pair", "plane", "points"] + labels
        lines.append(markdown_table(header, table, align="lll".ljust(len(header), "r")))

    lines += ["## 3. Refinement speed", "",
              "Batched LK refinement of each pair's correct matches (one timed call; wall and "
              "CPU ms per AC on a shared machine), per-patch ECC on "
              f"≤ {ECC_TIMING_ACS} of them; ASIFT matching time of the pair for scale "
              "(from the cache's first run).", ""]
    lines.append(markdown_table(
        ["data set", "pair", "ACs", "accepted", "LK ms/AC wall", "LK ms/AC CPU",
         "ECC ms/AC wall", "ECC ms/AC CPU", "ASIFT s"],
        [[r["dataset"], r["pair"], str(r["n_acs"]), _pct(r["accepted_share"]),
          _num(r["lk_ms_per_ac_wall"]), _num(r["lk_ms_per_ac_cpu"]),
          _num(r["ecc_ms_per_ac_wall"]), _num(r["ecc_ms_per_ac_cpu"]),
          _num(r["match_seconds"], "{:.1f}")] for r in spd], align="llrrrrrrr"))
    return "\n".join(lines)


CSV_FIELDS = ("section", "dataset", "pair", "plane", "source", "setting", "method",
              "n_matches", "n_correct", "n_acs", "accepted_share", "err_median", "err_p90",
              "n_points", "n_draws", "n_failed", "error_px", "error_mean_px", "error_kind",
              "lk_ms_per_ac_wall", "lk_ms_per_ac_cpu", "ecc_ms_per_ac_wall", "ecc_ms_per_ac_cpu",
              "match_seconds")


def render_csv(results: list[PairResult]) -> str:
    """One CSV for all three parts (``section`` column), blank where not applicable."""
    buf = io.StringIO()
    wr = csv.DictWriter(buf, fieldnames=CSV_FIELDS, lineterminator="\n")
    wr.writeheader()
    for res in results:
        for row in res.accuracy + res.homography + [res.speed]:
            wr.writerow({k: ("" if isinstance(v, float) and not np.isfinite(v)
                             else f"{v:.6g}" if isinstance(v, float) else v)
                         for k, v in row.items()})
    return buf.getvalue()


def run_bench(datasets=DATASETS, out_dir: Path | None = Path("docs/bench"), preset=None,
              overrides=(), cache_dir: Path | None = None, data_root=None, data_samples=None,
              sparse_points=SPARSE_POINTS, sparse_draws=SPARSE_DRAWS, seed=0,
              ecc_n=ECC_TIMING_ACS, command="hafpipe bench affine", log_fn=None):
    """Run the benchmark and write ``affine.md`` and ``affine.csv``.

    Parameters
    ----------
    datasets : names from :data:`DATASETS`.
    out_dir : output folder (None = write nothing).
    preset, overrides : configuration (:func:`hafpipe.config.load_config`).
    cache_dir : match cache folder (None = no cache).
    data_root, data_samples : see :func:`load_pairs`.
    sparse_points, sparse_draws, seed, ecc_n : see :func:`evaluate_pair`.
    command : the command line recorded in the report.

    Returns
    -------
    results : list of PairResult; markdown : str; csv : str.
    """
    t0 = time.perf_counter()
    started = _dt.datetime.now().astimezone().isoformat(timespec="seconds")
    machine = f"{load_summary()}  \nCode: {code_state(PROJECT_ROOT)}"
    cfg = load_config(preset, list(overrides))
    notes: list[str] = []
    pairs = load_pairs(datasets, data_root, data_samples, notes)
    results = []
    for p in pairs:
        res = evaluate_pair(p, cfg, cache_dir, sparse_points, sparse_draws, seed, ecc_n, log_fn)
        notes.extend(res.notes)
        results.append(res)
    md = render_markdown(results, command, notes, started, time.perf_counter() - t0, machine,
                         sparse_points)
    text = render_csv(results)
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        write_text_atomic(out_dir / "affine.md", md)
        write_text_atomic(out_dir / "affine.csv", text)
    return results, md, text
