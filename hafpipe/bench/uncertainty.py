"""``hafpipe bench uncertainty`` — is the predicted covariance of H right?

The covariance of :mod:`hafpipe.solvers.covariance` (and its propagation to
the normal, :func:`hafpipe.geometry.normals.normal_covariance`) is a
prediction; this benchmark compares it with what happens.

Synthetic (:func:`run_synthetic`)
---------------------------------
Scenes of :func:`hafpipe.synthetic.random_plane_scene` (``points`` fitted
points and :data:`N_TEST` further test points of the same plane, never
fitted). Per scene the truth is fixed and the noise is redrawn ``draws``
times: Gaussian σ (px) on the point coordinates of both images, relative
affine noise :data:`AFFINE_NOISE` (:func:`hafpipe.synthetic.perturb_affines`,
the model of the affine weighting). Each draw is fitted by
:func:`hafpipe.robust.homography.ransac_homography` with HA, HAF, 3PT and
DLT (true F for 3PT/HAF), inlier threshold ``threshold_factor × σ``
(:data:`THRESHOLD_FACTOR`, so the inlier set is not truncated: the a
posteriori σ̂₀ is then the noise) — and once more with the pipeline's fixed
2 px threshold, the "fixed 2 px" rows, which truncate the residuals at
σ ≥ 1 px.

Per method and σ, pooled over scenes, draws and test points:

* **transfer**: the error ``e = H(x) − H_true(x)`` at the test points against
  its predicted 2 × 2 covariance Σ_x: the Mahalanobis ``eᵀ Σ_x⁺ e`` below the
  χ² quantiles of 68.27 % and 95.45 % with **2 dof** (DLT, HA) or **1 dof**
  (3PT, HAF: an F-compatible H moves a point only along its epipolar line,
  so Σ_x has rank 1 and so has e, F being exact); and the ratio of the
  predicted RMS (√mean trace Σ_x) to the actual RMS of ‖e‖;
* **normal**: the angle between the normal of H (known R, t) and the true
  one, against the predicted 3 × 3 Σ_n (tangent to the sphere, rank 2): the
  Mahalanobis coverage with **2 dof** (the tangent-plane error), the share
  of angles below 1× and 2× the predicted RMS angle ``normal_sigma_deg``
  (for an isotropic error these are 63 % and 98 %), and the RMS ratio.

Targets: 60–76 % at 1σ, 90–98 % at 2σ.

Real planes (:mod:`hafpipe.bench.uncertainty_real`)
---------------------------------------------------
On Model House (``eval vgg``'s ground truth): the predicted transfer σ at the
ground-truth corners against the actual error there.

Outputs in ``--out``: ``uncertainty.md``, ``uncertainty.csv`` (one row per
method, σ and threshold regime; then the real planes).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.stats import chi2

from .. import report
from ..errors import HafpipeError
from ..geometry import apply_homography
from ..geometry.normals import angle_between, normal_covariance, normal_sigma_deg
from ..progress import counted
from ..synthetic import perturb_affines, random_plane_scene

log = logging.getLogger(__name__)

__all__ = ["UncertaintyResult", "run_synthetic", "run", "METHODS", "DEFAULT_SIGMAS",
           "COVERAGE_LEVELS", "THRESHOLD_FACTOR", "AFFINE_NOISE", "N_TEST"]

METHODS = ("dlt", "3pt", "ha", "haf")
DEFAULT_SIGMAS = (0.5, 1.0, 2.0)
#: The nominal coverages of "1σ" and "2σ" of a Gaussian.
COVERAGE_LEVELS = (0.6827, 0.9545)
#: Inlier threshold as a multiple of σ (the 2-D residual of noise σ in both
#: images has scale σ√2; 5σ keeps 99.8 % of the inliers).
THRESHOLD_FACTOR = 5.0
#: The pipeline's default inlier threshold (px), the "fixed 2 px" regime.
FIXED_THRESHOLD = 2.0
#: Relative affine noise of the synthetic ACs.
AFFINE_NOISE = 0.05
#: Test points per scene (on the plane, never fitted).
N_TEST = 10


@dataclass
class UncertaintyResult:
    """Everything measured; :func:`run` formats it."""

    rows: list = field(default_factory=list)         # synthetic, one per method/σ/regime
    real: list = field(default_factory=list)         # real planes
    settings: dict = field(default_factory=dict)


def _coverage(d2, dof):
    """Shares of Mahalanobis² values below the χ²(dof) quantiles of COVERAGE_LEVELS."""
    d2 = np.asarray(d2, dtype=np.float64)
    return [float(np.mean(d2 < chi2.ppf(q, dof))) for q in COVERAGE_LEVELS]


def _tangent_mahalanobis2(err_vec, n_est, cov_n):
    """eᵀ Σ⁻¹ e of a normal's error in the tangent plane at ``n_est`` (2 dof)."""
    a = np.cross(n_est, [1.0, 0, 0] if abs(n_est[0]) < 0.9 else [0, 1.0, 0])
    a /= np.linalg.norm(a)
    b = np.cross(n_est, a)
    B = np.stack([a, b])                   # (2, 3)
    e = B @ err_vec
    S = B @ cov_n @ B.T
    return float(e @ np.linalg.solve(S, e))


def _draw_and_fit(scene, rng, sigma, method, threshold, fit_n):
    """One noisy draw of ``scene`` fitted by ``method`` → (H, covariance) or None."""
    from ..robust.homography import ransac_homography

    x1 = scene.x1[:fit_n] + rng.normal(0, sigma, (fit_n, 2))
    x2 = scene.x2[:fit_n] + rng.normal(0, sigma, (fit_n, 2))
    A = perturb_affines(scene.A[:fit_n], AFFINE_NOISE, rng.normal(size=(fit_n, 2, 2)))
    try:
        r = ransac_homography(x1, x2, A, scene.F, method=method, threshold=threshold,
                              seed=0)
    except HafpipeError:
        return None
    return None if r.covariance is None else (r.H, r.covariance)


def run_synthetic(scenes: int = 20, draws: int = 25, sigmas=DEFAULT_SIGMAS, points: int = 30,
                  methods=METHODS, seed: int = 0, fixed_threshold: bool = True,
                  progress=None) -> UncertaintyResult:
    """Predicted against actual spread on synthetic scenes (module docstring).

    Parameters
    ----------
    scenes, draws : scenes per σ and noise draws per scene.
    sigmas : point noise levels σ (px).
    points : fitted correspondences per scene.
    methods : solver names (:data:`METHODS`).
    seed : seed of the scenes and draws.
    fixed_threshold : also the "fixed 2 px" regime.
    progress : :class:`hafpipe.progress.Progress`, optional.

    Returns
    -------
    UncertaintyResult with ``rows``: ``{regime, method, sigma, n, transfer_dof,
    transfer_cover_1s, transfer_cover_2s, transfer_rms_ratio, normal_cover_1s,
    normal_cover_2s, normal_angle_1s, normal_angle_2s, normal_rms_ratio,
    pred_transfer_px, actual_transfer_px, pred_normal_deg, actual_normal_deg,
    failed}``.
    """
    regimes = [("5σ", None)] + ([("fixed 2 px", FIXED_THRESHOLD)] if fixed_threshold else [])
    acc = {}
    jobs = [(s, k) for s in sigmas for k in range(scenes)]
    for sigma, k in counted(jobs, progress, "uncertainty", "scene"):
        scene = random_plane_scene(np.random.default_rng((seed, k)), n_points=points + N_TEST)
        test = scene.x1[points:]
        truth_test = apply_homography(scene.H, test)
        for regime, fixed in regimes:
            threshold = THRESHOLD_FACTOR * sigma if fixed is None else fixed
            for mi, method in enumerate(methods):
                rng = np.random.default_rng((seed, k, int(round(sigma * 1000)), mi, 7))
                a = acc.setdefault((regime, method, sigma), {
                    "t_d2": [], "t_err2": [], "t_pred2": [], "n_d2": [], "n_ang": [],
                    "n_pred": [], "failed": 0, "dof": None})
                for _ in range(draws):
                    fit = _draw_and_fit(scene, rng, sigma, method, threshold, points)
                    if fit is None:
                        a["failed"] += 1
                        continue
                    H, cov = fit
                    C = cov.transfer_covariance(test)
                    e = apply_homography(H, test) - truth_test
                    a["dof"] = 1 if cov.gauge == "family3" else 2
                    a["t_d2"] += [float(v @ np.linalg.pinv(S, rcond=1e-9) @ v)
                                  for v, S in zip(e, C)]
                    a["t_err2"] += np.sum(e ** 2, axis=1).tolist()
                    a["t_pred2"] += (C[:, 0, 0] + C[:, 1, 1]).tolist()
                    try:
                        n, _, cov_n = normal_covariance(H, cov.cov, scene.K1, scene.K2,
                                                        scene.R, scene.t)
                    except HafpipeError:
                        continue
                    a["n_d2"].append(_tangent_mahalanobis2(scene.normal - n, n, cov_n))
                    a["n_ang"].append(float(np.degrees(angle_between(n, scene.normal))))
                    a["n_pred"].append(normal_sigma_deg(cov_n))
    out = UncertaintyResult(settings={
        "scenes": scenes, "draws": draws, "sigmas": list(sigmas), "points": points,
        "test_points": N_TEST, "affine_noise": AFFINE_NOISE,
        "threshold_factor": THRESHOLD_FACTOR, "fixed_threshold": FIXED_THRESHOLD,
        "seed": seed, "methods": list(methods)})
    for (regime, method, sigma), a in acc.items():
        row = {"regime": regime, "method": method, "sigma": sigma,
               "n": len(a["n_ang"]), "failed": a["failed"], "transfer_dof": a["dof"]}
        if a["t_d2"]:
            c1, c2 = _coverage(a["t_d2"], a["dof"])
            pred, act = np.sqrt(np.mean(a["t_pred2"])), np.sqrt(np.mean(a["t_err2"]))
            row.update(transfer_cover_1s=c1, transfer_cover_2s=c2,
                       pred_transfer_px=float(pred), actual_transfer_px=float(act),
                       transfer_rms_ratio=float(pred / act))
        if a["n_d2"]:
            c1, c2 = _coverage(a["n_d2"], 2)
            ang, pred = np.asarray(a["n_ang"]), np.asarray(a["n_pred"])
            p_rms, a_rms = np.sqrt(np.mean(pred ** 2)), np.sqrt(np.mean(ang ** 2))
            row.update(normal_cover_1s=c1, normal_cover_2s=c2,
                       normal_angle_1s=float(np.mean(ang < pred)),
                       normal_angle_2s=float(np.mean(ang < 2 * pred)),
                       pred_normal_deg=float(p_rms), actual_normal_deg=float(a_rms),
                       normal_rms_ratio=float(p_rms / a_rms))
        out.rows.append(row)
    return out


def _pct(v):
    return "—" if v is None else f"{100 * v:.0f} %"


def _num(v, fmt="{:.3f}"):
    return "—" if v is None or not np.isfinite(v) else fmt.format(v)


def markdown(result: UncertaintyResult, command: str) -> str:
    """The report ``uncertainty.md``."""
    s = result.settings
    lines = [
        "# Uncertainty of H and of the normal: predicted against actual", "",
        report.run_header(command),
        "The first-order covariance of every estimate (`hafpipe.solvers.covariance`: "
        "Gauss–Newton at the estimate of the weighted geometric cost, a posteriori σ̂₀ of "
        "the point terms; the 8-dof chart for DLT/HA, the 3 parameters of the F-compatible "
        "family for 3PT/HAF) and its propagation to the normal, checked against the spread "
        "of repeated draws.", "",
        "## Synthetic scenes", "",
        f"{s.get('scenes')} scenes (`random_plane_scene`) per σ, {s.get('draws')} noise draws "
        f"each; {s.get('points')} fitted correspondences, {s.get('test_points')} test points "
        f"per scene (never fitted); Gaussian σ on the points of both images, relative affine "
        f"noise {s.get('affine_noise')}; `ransac_homography` with the true F, threshold "
        f"{s.get('threshold_factor'):g}σ (\"5σ\") or the pipeline's fixed "
        f"{s.get('fixed_threshold'):g} px. Coverage: share below the χ² quantiles of "
        "68.27 % / 95.45 % of the Mahalanobis distance — transfer at the test points with "
        "2 dof (DLT, HA) or 1 dof (3PT, HAF: an F-compatible H moves a point along its "
        "epipolar line only), normal in its tangent plane with 2 dof; \"angle < kσ\": the "
        "share of normal angles below k × the predicted RMS angle (isotropic: 63 % / 98 %). "
        "Ratio: predicted RMS / actual RMS. Targets 60–76 % (1σ), 90–98 % (2σ).", ""]
    five = [r for r in result.rows if r["regime"] == "5σ" and "transfer_cover_1s" in r]
    if five:
        def span(key):
            v = [100 * r[key] for r in five if r.get(key) is not None]
            return f"{min(v):.0f}–{max(v):.0f} %" if v else "—"
        lines += [f"Reading: with a threshold of {s.get('threshold_factor'):g}σ the 1σ "
                  f"coverage is {span('transfer_cover_1s')} (transfer) and "
                  f"{span('normal_cover_1s')} (normal), the 2σ coverage "
                  f"{span('transfer_cover_2s')} and {span('normal_cover_2s')}, over every "
                  "method and σ. The pipeline's fixed 2 px threshold is right for σ ≤ 0.5 px "
                  "(ASIFT's matches); at σ ≥ 1 px it cuts off part of the inliers' residuals, "
                  "σ̂₀ from the survivors is too small and so is the prediction — set "
                  "`estimate.threshold` to at least 4–5 × the point noise.", ""]
    for regime in sorted({r["regime"] for r in result.rows}, key=lambda g: g != "5σ"):
        rows = [r for r in result.rows if r["regime"] == regime]
        lines += [f"### Threshold {regime}", ""]
        lines.append(report.markdown_table(
            ["method", "σ px", "fits", "transfer 1σ", "transfer 2σ", "dof",
             "pred / actual RMS px", "normal 1σ", "normal 2σ", "angle < σ", "angle < 2σ",
             "pred / actual RMS °"],
            [[r["method"].upper(), f"{r['sigma']:g}", r["n"],
              _pct(r.get("transfer_cover_1s")), _pct(r.get("transfer_cover_2s")),
              r.get("transfer_dof") or "—",
              f"{_num(r.get('pred_transfer_px'))} / {_num(r.get('actual_transfer_px'))}",
              _pct(r.get("normal_cover_1s")), _pct(r.get("normal_cover_2s")),
              _pct(r.get("normal_angle_1s")), _pct(r.get("normal_angle_2s")),
              f"{_num(r.get('pred_normal_deg'))} / {_num(r.get('actual_normal_deg'))}"]
             for r in rows]))
        lines.append("")
    if result.real:
        from .uncertainty_real import markdown_real
        lines += markdown_real(result)
    return "\n".join(lines) + "\n"


def run(out_dir, scenes: int = 20, draws: int = 25, sigmas=DEFAULT_SIGMAS, points: int = 30,
        seed: int = 0, real: bool = True, data_root=None, cache_dir=None,
        command: str = "hafpipe bench uncertainty", progress=None) -> Path:
    """Measure and write ``uncertainty.md`` and ``uncertainty.csv`` into ``out_dir``.

    Parameters
    ----------
    out_dir : output folder.
    scenes, draws, sigmas, points, seed : as :func:`run_synthetic`.
    real : also the real planes (skipped with a warning when the data are absent).
    data_root : the shared data folder (default ``../shared/data``).
    cache_dir : the match cache of the real pairs (None: no cache).
    command : recorded in the report.
    progress : :class:`hafpipe.progress.Progress`, optional.

    Returns
    -------
    Path of ``uncertainty.md``.
    """
    result = run_synthetic(scenes, draws, sigmas, points, seed=seed, progress=progress)
    if real:
        from .uncertainty_real import run_real
        result.real = run_real(data_root, cache_dir, progress=progress)
    keys = ["regime", "method", "sigma", "n", "failed", "transfer_dof", "transfer_cover_1s",
            "transfer_cover_2s", "pred_transfer_px", "actual_transfer_px",
            "transfer_rms_ratio", "normal_cover_1s", "normal_cover_2s", "normal_angle_1s",
            "normal_angle_2s", "pred_normal_deg", "actual_normal_deg", "normal_rms_ratio"]
    rows = [{k: r.get(k) for k in keys} for r in result.rows]
    rows += [{**{k: None for k in keys}, "regime": f"real {r['pair']} {r['plane']}",
              "method": r["method"], "n": r["n_fit"], "pred_transfer_px": r.get("pred_px"),
              "actual_transfer_px": r.get("excess_px")} for r in result.real]
    paths = report.write_report(out_dir, "uncertainty", markdown(result, command), rows)
    return paths["md"]
