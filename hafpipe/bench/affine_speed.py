"""``hafpipe bench affine-speed`` — speed and accuracy of AC refinement.

Times :func:`hafpipe.features.refine_affine.refine_affines` per AC, batched
LK against per-patch ``cv2.findTransformECC``, and measures the accuracy of
the refined affines against the true Jacobian of a known homography
(median / 90th percentile of ``‖A − A_true‖_F / ‖A_true‖_F``):

* ``synthetic`` — a procedural texture warped by a known H
  (``cv2.warpPerspective``); initial ACs = true A·(I + E), E Gaussian with
  the given relative size, and true x2 + Gaussian point noise;
* ``graf-sift`` — Oxford graf 1→2 (Mikolajczyk et al., IJCV 2005), SIFT
  keypoints matched by Lowe's ratio test, initial A = the similarity
  frames ``(σ2/σ1) R(θ2 − θ1)``; accuracy over the matches that are correct
  under the ground-truth H (initial transfer error < 3 px);
* ``graf-sift-scale`` — the same with a per-AC patch radius of four keypoint
  diameters (clipped to 12–30 px);
* ``graf-trueH`` — the same keypoints of image 1, initial ACs from the true
  H perturbed as in ``synthetic`` (a controlled start on real texture).

It also measures what the epipolar correction
(:func:`hafpipe.features.epipolar.correct_affines`) gains on noisy ACs of
synthetic scenes, with the true F and with F estimated from noisy points,
and on refined ACs of the synthetic warp with image noise.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import cv2
import numpy as np

from .. import report
from ..datasets import oxford
from ..features.epipolar import affine_epipolar_residual, correct_affines
from ..features.refine_affine import RefineOptions, as_grey_float32, refine_affines
from ..geometry import affine_from_homography, apply_homography
from ..io.atomic import write_text_atomic
from ..metrics import relative_affine_error
from ..report import records_table
from ..synthetic import project, random_plane_scene
from .common import DATA_ROOT, best_timed, procedural_texture

GRAF_SUBDIR = Path("oxford_affine") / "graf"


# --------------------------------------------------------------------------- data

def synthetic_warp_pair(rng: np.random.Generator, size=(800, 600), H=None):
    """A texture and its image under a homography: ``img2(H x) = img1(x)``.

    Parameters
    ----------
    size : (width, height).
    H : (3, 3), optional — default a mild perspective with rotation and shear.

    Returns
    -------
    img1, img2 : (height, width) float32; H : (3, 3).
    """
    w, h = size
    if H is None:
        H = np.array([[0.9, 0.15, 30.0], [-0.1, 1.05, 10.0], [2e-4, -1e-4, 1.0]])
    # band-pass noise, equally weighted at σ = 1.5, 4 and 12 px: no dominant orientation
    img1 = procedural_texture(rng, (w, h), sigmas=(1.5, 4.0, 12.0), slope=0.0)
    img2 = cv2.warpPerspective(img1, H, (w, h), flags=cv2.INTER_CUBIC)
    return img1, img2, np.asarray(H, float)


def perturbed_acs(rng, H, x1, affine_noise=0.15, point_noise=1.0):
    """Initial ACs from a known H: ``A_true (I + E)`` and ``H(x1) + ε``.

    E has i.i.d. N(0, affine_noise²/2) entries (so ‖E‖_F ≈ affine_noise);
    ε has i.i.d. N(0, point_noise²/2) coordinates (RMS distance point_noise).

    Returns
    -------
    x2 : (N, 2), A : (N, 2, 2).
    """
    n = len(x1)
    A = affine_from_homography(H, x1)
    E = affine_noise / math.sqrt(2) * rng.standard_normal((n, 2, 2))
    x2 = apply_homography(H, x1) + point_noise / math.sqrt(2) * rng.standard_normal((n, 2))
    return x2, A @ (np.eye(2) + E)


def sift_similarity_acs(img1, img2, ratio=0.8):
    """SIFT matches (ratio test, FLANN) with their similarity frames as ACs.

    OpenCV's keypoint angle θ is such that a rotation of the image by the
    2×2 matrix R(φ) = [[cos φ, −sin φ], [sin φ, cos φ]] (image axes, y down)
    adds φ to θ; hence ``A = (σ2/σ1) R(θ2 − θ1)``.

    Returns
    -------
    x1, x2 : (N, 2); A : (N, 2, 2); size1 : (N,) keypoint diameters in image 1.
    """
    u8 = [np.clip(np.asarray(im) * 255.0, 0, 255).astype(np.uint8)
          if np.asarray(im).dtype != np.uint8 else np.asarray(im) for im in (img1, img2)]
    sift = cv2.SIFT.create()
    k1, d1 = sift.detectAndCompute(u8[0], None)
    k2, d2 = sift.detectAndCompute(u8[1], None)
    if d1 is None or d2 is None or len(k1) < 2 or len(k2) < 2:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros(0)
    flann = cv2.FlannBasedMatcher({"algorithm": 1, "trees": 4}, {"checks": 64})
    good = [m[0] for m in flann.knnMatch(d1, d2, k=2)
            if len(m) == 2 and m[0].distance < ratio * m[1].distance]
    q = [k1[m.queryIdx] for m in good]
    t = [k2[m.trainIdx] for m in good]
    x1 = np.array([k.pt for k in q], float).reshape(-1, 2)
    x2 = np.array([k.pt for k in t], float).reshape(-1, 2)
    s1 = np.array([k.size for k in q], float)
    s2 = np.array([k.size for k in t], float)
    th = np.deg2rad(np.array([k.angle for k in t], float) - np.array([k.angle for k in q], float))
    c, s = np.cos(th), np.sin(th)
    R = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    return x1, x2, (s2 / s1)[:, None, None] * R, s1


def default_graf_dir() -> Path:
    """``../shared/data/oxford_affine/graf`` beside the project root."""
    return (DATA_ROOT / GRAF_SUBDIR).resolve()


def load_graf(folder) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """graf img1, img2 (grey float32) and H1to2p (x2 ≃ H x1), or None if absent.

    The pair comes from :func:`hafpipe.datasets.oxford.find_pairs`.
    """
    folder = Path(folder)
    pairs = oxford.find_pairs(folder, (2,)) if folder.is_dir() else []
    if not pairs:
        return None
    im1, im2 = (cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in (pairs[0].image1,
                                                                    pairs[0].image2))
    if im1 is None or im2 is None:
        return None
    return as_grey_float32(im1), as_grey_float32(im2), pairs[0].H


# --------------------------------------------------------------------------- measurement

def _measure(scenario, img1, img2, H, x1, x2, A, radius, options, method, repeats,
             correct=None):
    """One table row: speed per AC and accuracy before/after (accepted & correct)."""
    n = len(x1)
    correct = np.ones(n, bool) if correct is None else correct
    opts = dataclasses.replace(options or RefineOptions(), method=method)
    res, wall, cpu = best_timed(lambda: refine_affines(img1, img2, x1, x2, A, radius, opts),
                                repeats)
    A_true = affine_from_homography(H, x1)
    keep = res.accepted & correct
    e0 = relative_affine_error(A[correct], A_true[correct])
    e = relative_affine_error(res.A[keep], A_true[keep])
    pe = np.linalg.norm(res.x2[keep] - apply_homography(H, x1[keep]), axis=1)
    pe0 = np.linalg.norm(x2[correct] - apply_homography(H, x1[correct]), axis=1)

    def q(v, p):
        return float(np.percentile(v, p)) if len(v) else math.nan

    return {
        "scenario": scenario, "method": method, "n_acs": n, "n_correct": int(correct.sum()),
        "n_accepted": int(res.accepted.sum()), "n_accepted_correct": int(keep.sum()),
        "ms_per_ac_wall": 1e3 * wall / max(n, 1), "ms_per_ac_cpu": 1e3 * cpu / max(n, 1),
        "err_init_median": q(e0, 50), "err_init_p90": q(e0, 90),
        "err_median": q(e, 50), "err_p90": q(e, 90),
        "point_err_init_median": q(pe0, 50), "point_err_median": q(pe, 50),
    }


def affine_speed(n=2000, radius=15.0, ecc_n=200, repeats=3, seed=0, graf_dir=None,
                 affine_noise=0.15, point_noise=1.0, options: RefineOptions | None = None,
                 log=None) -> list[dict]:
    """Speed per AC (LK vs ECC) and accuracy on the synthetic warp and graf 1→2.

    Parameters
    ----------
    n : ACs of the synthetic scenario.
    radius : patch half-width (image-1 pixels).
    ecc_n : ACs timed with ECC per scenario (a random subset; it is slow).
    repeats : timing repeats (best wall time kept; the first call also warms up).
    graf_dir : folder with graf img1.ppm, img2.ppm, H1to2p; None = default
        location, ``False`` = skip graf.
    affine_noise, point_noise : perturbation of the initial ACs where they
        come from the true H (see :func:`perturbed_acs`).
    options : refinement settings (the method is set per row).

    Returns
    -------
    list of dict rows (see ``_measure``), one per scenario × method.
    """
    log = log or (lambda msg: None)
    rng = np.random.default_rng(seed)
    rows = []

    def run(scenario, img1, img2, H, x1, x2, A, correct=None, rad=radius):
        rad = np.broadcast_to(np.asarray(rad, float), (len(x1),))
        sub = np.sort(rng.permutation(len(x1))[:ecc_n])
        # Warm-up (pyramids, allocator, lazy imports) outside the timings.
        refine_affines(img1, img2, x1[:64], x2[:64], A[:64], rad[:64], options)
        for method, idx in (("lk", slice(None)), ("ecc", sub)):
            c = None if correct is None else correct[idx]
            row = _measure(scenario, img1, img2, H, x1[idx], x2[idx], A[idx], rad[idx],
                           options, method, repeats if method == "lk" else 1, c)
            log(f"{scenario:>12} {method:>3}: {row['ms_per_ac_wall']:.3f} ms/AC, "
                f"median error {row['err_init_median']:.4f} -> {row['err_median']:.4f}")
            rows.append(row)

    # Synthetic warp: points whose patches stay inside both images.
    img1, img2, H = synthetic_warp_pair(rng)
    h, w = img1.shape
    m = int(math.ceil(radius * 2 + 8))
    x1 = rng.uniform([m, m], [w - m, h - m], (4 * n, 2))
    y = apply_homography(H, x1)
    inside = (y[:, 0] > m) & (y[:, 0] < w - m) & (y[:, 1] > m) & (y[:, 1] < h - m)
    x1 = x1[inside][:n]
    x2, A = perturbed_acs(rng, H, x1, affine_noise, point_noise)
    run("synthetic", img1, img2, H, x1, x2, A)

    graf = None if graf_dir is False else load_graf(graf_dir or default_graf_dir())
    if graf is not None:
        g1, g2, Hg = graf
        x1, x2, A, size1 = sift_similarity_acs(g1, g2)
        correct = np.linalg.norm(apply_homography(Hg, x1) - x2, axis=1) < 3.0
        run("graf-sift", g1, g2, Hg, x1, x2, A, correct)
        # Patch radius from the feature scale: 4 keypoint diameters, 12–30 px.
        run("graf-sift-scale", g1, g2, Hg, x1, x2, A, correct, np.clip(4.0 * size1, 12.0, 30.0))
        x2p, Ap = perturbed_acs(rng, Hg, x1, affine_noise, point_noise)
        run("graf-trueH", g1, g2, Hg, x1, x2p, Ap)
    else:
        log("graf not found: skipped")
    return rows


def epipolar_gain(planes=20, n_points=100, affine_noise=0.1, point_noise=0.5, seed=0):
    """Median relative AC error before/after :func:`correct_affines`.

    Scenes from :func:`hafpipe.synthetic.random_plane_scene`; ACs = true
    A·(I + E), points + Gaussian noise (as :func:`perturbed_acs`). F is
    either the true one or estimated (8-point, ``cv2.FM_8POINT``) from the
    same cameras' noisy projections of 200 off-plane points. Norms: Frobenius,
    and Mahalanobis with the covariance of the multiplicative noise model.

    Returns
    -------
    list of dict rows: F source, weighting, median/p90 error before/after,
    median epipolar residual ‖r‖ before/after.
    """
    rng = np.random.default_rng(seed)
    acc = {}
    for _ in range(planes):
        s = random_plane_scene(rng, n_points=n_points)
        x2, A = perturbed_acs(rng, s.H, s.x1, affine_noise, 0.0)
        x1 = s.x1 + point_noise / math.sqrt(2) * rng.standard_normal(s.x1.shape)
        x2 = x2 + point_noise / math.sqrt(2) * rng.standard_normal(x2.shape)
        X = rng.uniform(-12, 12, (200, 3))           # a volume around the plane
        p1 = project(s.P1, X) + point_noise / math.sqrt(2) * rng.standard_normal((200, 2))
        p2 = project(s.P2, X) + point_noise / math.sqrt(2) * rng.standard_normal((200, 2))
        F_est, _ = cv2.findFundamentalMat(p1, p2, cv2.FM_8POINT)
        for f_name, F in (("true F", s.F), ("8-point F", F_est)):
            if F is None or F.shape != (3, 3):
                continue
            # Σ of vec(A) under the model A_true (I + E): δA = A E, so
            # Σ ∝ kron(A, I) kron(A, I)ᵀ
            # (evaluated at the noisy A; the structure of RefinedACs.cov_A).
            K = np.einsum("nij,kl->nikjl", A, np.eye(2)).reshape(-1, 4, 4)
            for w_name, cov in (("Frobenius", None), ("Mahalanobis", K @ K.transpose(0, 2, 1))):
                _, _, Ac = correct_affines(F, x1, x2, A, cov=cov)
                key = (f_name, w_name)
                d = acc.setdefault(key, {"before": [], "after": [], "r0": [], "r1": []})
                d["before"].append(relative_affine_error(A, s.A))
                d["after"].append(relative_affine_error(Ac, s.A))
                for name, M in (("r0", A), ("r1", Ac)):
                    r = affine_epipolar_residual(s.F, s.x1, s.x2, M)
                    d[name].append(np.linalg.norm(r, axis=1))
    rows = []
    for (f_name, w_name), d in acc.items():
        b, a = np.concatenate(d["before"]), np.concatenate(d["after"])
        rows.append({"F": f_name, "norm": w_name, "n_acs": len(b),
                     "affine_noise": affine_noise, "point_noise": point_noise,
                     "err_median_before": float(np.median(b)),
                     "err_median_after": float(np.median(a)),
                     "err_p90_before": float(np.percentile(b, 90)),
                     "err_p90_after": float(np.percentile(a, 90)),
                     "true_F_residual_median_before": float(np.median(np.concatenate(d["r0"]))),
                     "true_F_residual_median_after": float(np.median(np.concatenate(d["r1"])))})
    return rows


def epipolar_gain_refined(n=1000, image_noise=0.02, radius=15.0, seed=0):
    """Epipolar correction applied after refinement, on the synthetic warp.

    Images get Gaussian noise (σ = ``image_noise``, intensities in [0, 1]);
    ACs start from the true A perturbed by 15 % and 1 px and are refined
    (LK, defaults). A plane's homography is compatible with every
    ``F = [e2]× H``; two epipoles are tried. Rows compare the refined ACs
    with their Frobenius and ``cov_A``-weighted corrections.
    """
    from ..geometry import skew

    rng = np.random.default_rng(seed)
    img1, img2, H = synthetic_warp_pair(rng)
    h, w = img1.shape
    m = int(math.ceil(radius * 2 + 8))
    x1 = rng.uniform([m, m], [w - m, h - m], (4 * n, 2))
    y = apply_homography(H, x1)
    x1 = x1[(y[:, 0] > m) & (y[:, 0] < w - m) & (y[:, 1] > m) & (y[:, 1] < h - m)][:n]
    x2, A = perturbed_acs(rng, H, x1)
    noisy = [im + image_noise * rng.standard_normal(im.shape).astype(np.float32)
             for im in (img1, img2)]
    r = refine_affines(noisy[0], noisy[1], x1, x2, A, radius)
    ok = r.accepted
    A_true = affine_from_homography(H, x1[ok])
    rows = []
    for e2 in ((2000.0, 300.0, 1.0), (400.0, -3000.0, 1.0)):
        F = skew(np.array(e2)) @ H
        _, _, Af = correct_affines(F, x1[ok], r.x2[ok], r.A[ok])
        _, _, Aw = correct_affines(F, x1[ok], r.x2[ok], r.A[ok], cov=r.cov_A[ok])
        rows.append({"epipole": f"({e2[0]:g}, {e2[1]:g})", "image_noise": image_noise,
                     "n_acs": int(ok.sum()),
                     "err_median_refined":
                         float(np.median(relative_affine_error(r.A[ok], A_true))),
                     "err_median_frobenius": float(np.median(relative_affine_error(Af, A_true))),
                     "err_median_cov_A": float(np.median(relative_affine_error(Aw, A_true)))})
    return rows


# --------------------------------------------------------------------------- output

def _csv(rows: list[dict]) -> str:
    """CSV of uniform dict rows as the ``csv`` module writes them (CRLF); no rows: ""."""
    return report.csv_text(rows, list(rows[0]), float_format=str, nan=None,
                           lineterminator="\r\n") if rows else ""


def run(out_dir=None, n=2000, radius=15.0, ecc_n=200, repeats=3, seed=0, graf_dir=None,
        planes=20, log=None) -> str:
    """All three measurements; writes ``affine_speed.{csv,md}``, ``epipolar_gain*.csv``.

    Parameters
    ----------
    out_dir : folder (created if missing), or None to write nothing.
    n, radius, ecc_n, repeats, seed, graf_dir, log : see :func:`affine_speed`.
    planes : scenes of :func:`epipolar_gain`.

    Returns
    -------
    The markdown text (also ``affine_speed.md``).
    """
    rows = affine_speed(n=n, radius=radius, ecc_n=ecc_n, repeats=repeats, seed=seed,
                        graf_dir=graf_dir, log=log)
    epi = epipolar_gain(planes=planes, seed=seed)
    epi_ref = epipolar_gain_refined(n=min(n, 1000), radius=radius, seed=seed)
    text = ("## AC refinement (relative error ‖A − A_true‖_F/‖A_true‖_F)\n\n"
            + records_table(rows) + "\n## Epipolar correction of noisy ACs\n\n"
            + records_table(epi) + "\n## Epipolar correction after refinement\n\n"
            + records_table(epi_ref))
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        write_text_atomic(out / "affine_speed.csv", _csv(rows))
        write_text_atomic(out / "affine_speed.md", text)
        write_text_atomic(out / "epipolar_gain.csv", _csv(epi))
        write_text_atomic(out / "epipolar_gain_refined.csv", _csv(epi_ref))
    return text
