"""``hafpipe bench synthetic`` — the paper's synthetic benchmark (section 4.1).

Barath & Hajder, Figs. 2–3: planes seen by two random cameras
(:func:`hafpipe.synthetic.random_plane_scene`: centres on a 30×30 square 60
units from the origin, looking at it with a random roll, a random plane
through the origin, 50 points), Gaussian noise of spread σ on the point
coordinates of both images, 100 planes per σ. Three regimes of affine input:

1. **exact affines** — noisy points, affines the true Jacobians (the paper's
   "noisy point coordinates");
2. **noisy affines** — noisy points, each true affine multiplied by a
   near-identity random factor, ``A (I + N(0, affine_noise))`` (the paper's
   "noisy affine transformations");
3. **affines from points** — each affine the least-squares affine map fitted
   to the point and its :data:`K_NEIGHBOURS` nearest neighbours (in noisy
   image 1), i.e. derived from the noisy points themselves, as a real
   pipeline without affine features would. Its errors are correlated with the
   point noise (and biased by the perspective over the neighbourhood); the
   automatic weighting cannot see that, so HA is also run "unweighted", and
   HA/HAF "derived" are told so (``affine_sigma_scale`` = √(k+1), which
   inflates the estimated affine σ by the number of fits each point enters).

Methods (:data:`METHODS`, one-shot fits of :mod:`hafpipe.methods` entries): OpenCV
``findHomography(x1, x2, 0)`` (all points,
DLT + its LM), Norm DLT, Norm 3PT, and HA, HAF in their LIN / Norm / LM forms
(automatic affine weighting), and HA "unweighted" (Norm, LM) with the fixed
:data:`UNWEIGHTED_AFFINE_SIGMA` to show what the automatic weighting does
(most of all in regime 3). 3PT and HAF get the true F.

Error: per plane, the mean transfer error ‖H(x1) − x2‖ of the noise-free
points under the estimated H, in pixels; per σ and method the mean and the
median over planes. Outputs in ``--out``: ``synthetic.csv`` (one row per
regime, σ, plane and method), ``synthetic.md`` (tables), and the plots of
:mod:`hafpipe.bench.plots`. Same seed → byte-identical CSV.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import report
from ..errors import HafpipeError, InputError
from ..metrics import mean_transfer_error_or_nan
from ..progress import counted
from ..report import markdown_table
from ..synthetic import random_plane_scene

log = logging.getLogger(__name__)

DEFAULT_SIGMAS = (0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0)

#: Neighbours (besides the point itself) of the local affine fit, regime 3.
K_NEIGHBOURS = 8

#: Relative affine σ of "HA unweighted" (with point_sigma = 1 px). Trusting an
#: affine as much as a point means the paper's plain eq. 7 in Hartley
#: coordinates, where a point row and an affine row weigh the same: the
#: library's weights 1/(σ_p k2) and 1/(σ_rel ‖A'‖_F/2), with A' = (k2/k1) A,
#: are equal for σ_rel = 2 k1 σ_p / ‖A‖_F. Over scenes of this generator that
#: is 0.016–0.025 (5–95 %), median 0.019; fixed here, blind to the data.
UNWEIGHTED_AFFINE_SIGMA = 0.02

#: Inflation of the estimated affine σ when the affines are known to be derived
#: from the points (regime 3): each point's noise enters the affines of its
#: k + 1 = 9 neighbourhoods, so √9 (see :mod:`hafpipe.solvers.problem`).
DERIVED_SIGMA_SCALE = float(np.sqrt(K_NEIGHBOURS + 1))

REGIMES = {
    1: "noisy points, exact affines",
    2: "noisy points, noisy affines",
    3: "affines fitted to the noisy points",
}

CSV_COLUMNS = ("regime", "sigma", "plane", "method", "error_px")


@dataclass(frozen=True)
class SyntheticMethod:
    """One estimator of the benchmark: a registry method's one-shot fit.

    ``method`` is a name of :mod:`hafpipe.methods` (its
    :meth:`~hafpipe.methods.Method.fit`: hafpipe's solver on all points, or
    OpenCV's ``findHomography(x1, x2, 0)`` for ``opencv``); ``normalize``,
    ``refine``, ``affine_sigma`` its options (point σ 1 px);
    ``affine_sigma_scale`` ≠ 1 marks the affines as derived from the points
    (σ inflated by it); ``regimes`` the regimes it is run in.
    """

    method: str
    normalize: bool = True
    refine: bool = False
    affine_sigma: float | None = None
    regimes: tuple[int, ...] = (1, 2, 3)
    affine_sigma_scale: float = 1.0

    def estimate(self, x1, x2, A, F) -> np.ndarray | None:
        """H (3, 3) from (N, 2) points, (N, 2, 2) affines and F, or None."""
        from ..methods import PlaneInput, get_method

        inp = PlaneInput(x1, x2, A, F, derived=self.affine_sigma_scale != 1.0,
                         sigma_scale=self.affine_sigma_scale)
        try:
            return get_method(self.method).fit(
                inp, normalize=self.normalize, refine=self.refine, point_sigma=1.0,
                affine_sigma=self.affine_sigma)
        except HafpipeError as exc:  # degenerate draw: recorded as a failure
            log.debug("%s failed: %s", self, exc)
            return None


#: Label → estimator; the order is the order of the tables and legends.
METHODS: dict[str, SyntheticMethod] = {
    "OpenCV": SyntheticMethod("opencv"),
    "Norm DLT": SyntheticMethod("dlt"),
    "Norm 3PT": SyntheticMethod("3pt"),
    "LIN HA": SyntheticMethod("ha", normalize=False),
    "Norm HA": SyntheticMethod("ha"),
    "LM HA": SyntheticMethod("ha", refine=True),
    "Norm HA unweighted": SyntheticMethod("ha", affine_sigma=UNWEIGHTED_AFFINE_SIGMA),
    "LM HA unweighted": SyntheticMethod("ha", refine=True, affine_sigma=UNWEIGHTED_AFFINE_SIGMA),
    "LIN HAF": SyntheticMethod("haf", normalize=False),
    "Norm HAF": SyntheticMethod("haf"),
    "LM HAF": SyntheticMethod("haf", refine=True),
    # Regime 3 told that its affines are derived from the points (σ × √(k+1)).
    "LM HA derived": SyntheticMethod("ha", refine=True, regimes=(3,),
                                     affine_sigma_scale=DERIVED_SIGMA_SCALE),
    "LM HAF derived": SyntheticMethod("haf", refine=True, regimes=(3,),
                                      affine_sigma_scale=DERIVED_SIGMA_SCALE),
}


# -- data ------------------------------------------------------------------------

def local_affines(x1: np.ndarray, x2: np.ndarray, k: int = K_NEIGHBOURS) -> np.ndarray:
    """Affine at each point from a least-squares fit on its neighbourhood.

    For point i, with N_i the point and its ``k`` nearest neighbours in image
    1, solves ``x2_j ≈ A_i (x1_j − x1_i) + b_i`` (j ∈ N_i) for the 2×2 ``A_i``.

    Parameters
    ----------
    x1, x2 : (N, 2) matched points, N > k.
    k : neighbours besides the point itself (k ≥ 2).

    Returns
    -------
    A : (N, 2, 2), ``A[i, r, c] ≈ ∂x2_r/∂x1_c`` at ``x1[i]``.
    """
    d2 = np.sum((x1[:, None, :] - x1[None, :, :]) ** 2, axis=-1)
    nbr = np.argsort(d2, axis=1, kind="stable")[:, :k + 1]  # (N, k+1), self first
    G = np.concatenate([x1[nbr] - x1[:, None, :], np.ones(nbr.shape + (1,))], axis=-1)
    Y = x2[nbr]                                              # (N, k+1, 2)
    coef = np.linalg.solve(np.swapaxes(G, 1, 2) @ G, np.swapaxes(G, 1, 2) @ Y)  # (N, 3, 2)
    return np.swapaxes(coef[:, :2, :], 1, 2)


def plane_inputs(scene, z1, z2, za, sigma, affine_noise):
    """The estimator inputs of one plane at one σ, per regime.

    ``z1, z2`` (N, 2) and ``za`` (N, 2, 2) are standard normal draws of the
    plane, shared by all σ (common random numbers: smooth, paired curves).

    Returns
    -------
    dict regime → (x1 (N, 2), x2 (N, 2), A (N, 2, 2), F (3, 3))
    """
    x1 = scene.x1 + sigma * z1
    x2 = scene.x2 + sigma * z2
    return {
        1: (x1, x2, scene.A, scene.F),
        2: (x1, x2, scene.A @ (np.eye(2) + affine_noise * za), scene.F),
        3: (x1, x2, local_affines(x1, x2), scene.F),
    }


# -- the benchmark ---------------------------------------------------------------

@dataclass
class SyntheticResult:
    """What :func:`run_benchmark` measured.

    Attributes
    ----------
    records : list of (regime, sigma, plane, method label, error px), in the
        order regime, σ, plane, method.
    methods : label → :class:`SyntheticMethod`, the rows in table order.
    params : planes, sigmas, points, affine_noise, seed.
    """

    records: list
    methods: dict
    params: dict

    @property
    def summary(self) -> dict:
        """:func:`summarize` of the records."""
        return summarize(self.records)


def run_benchmark(planes=100, sigmas=DEFAULT_SIGMAS, points=50, affine_noise=0.02, seed=0,
                  methods=None, progress=None) -> SyntheticResult:
    """Run every method on every plane, σ and regime.

    Parameters
    ----------
    planes, sigmas, points, affine_noise, seed : see :func:`run`.
    methods : label → :class:`SyntheticMethod` (default :data:`METHODS`).
    progress : :class:`hafpipe.progress.Progress`, optional
        Hears ``step(done, planes, "planes", "plane")`` per plane drawn.
    """
    methods = dict(METHODS if methods is None else methods)
    rows = {}
    for p in counted(range(planes), progress, "planes", "plane"):
        rng = np.random.default_rng([seed, p])
        scene = random_plane_scene(rng, n_points=points)
        z1 = rng.standard_normal((points, 2))
        z2 = rng.standard_normal((points, 2))
        za = rng.standard_normal((points, 2, 2))
        for sigma in sigmas:
            for regime, (x1, x2, A, F) in plane_inputs(scene, z1, z2, za, sigma,
                                                      affine_noise).items():
                for label, spec in methods.items():
                    if regime in spec.regimes:
                        H = spec.estimate(x1, x2, A, F)
                        rows[regime, sigma, p, label] = mean_transfer_error_or_nan(H, scene.x1,
                                                                            scene.x2)
    order = {label: i for i, label in enumerate(methods)}
    keys = sorted(rows, key=lambda k: (k[0], k[1], k[2], order[k[3]]))
    params = dict(planes=planes, sigmas=tuple(sigmas), points=points,
                  affine_noise=affine_noise, seed=seed)
    return SyntheticResult([(*k, rows[k]) for k in keys], methods, params)


def summarize(records):
    """Mean, median and failures per (regime, method, σ).

    Returns
    -------
    dict (regime, label, sigma) → dict(mean, median, n, failed)
    """
    groups: dict = {}
    for regime, sigma, _, label, err in records:
        groups.setdefault((regime, label, sigma), []).append(err)
    out = {}
    for key, errs in groups.items():
        e = np.asarray(errs)
        ok = e[np.isfinite(e)]
        out[key] = dict(mean=float(ok.mean()) if ok.size else float("nan"),
                        median=float(np.median(ok)) if ok.size else float("nan"),
                        n=int(e.size), failed=int(e.size - ok.size))
    return out


# -- outputs ---------------------------------------------------------------------

def csv_text(records) -> str:
    """``synthetic.csv``: one row per (regime, σ, plane, method), errors to 9 digits.

    A NaN or infinite error is written "nan"; cells are not quoted.
    """
    rows = [(regime, sigma, plane, label, err if np.isfinite(err) else np.nan)
            for regime, sigma, plane, label, err in records]
    return report.csv_text(rows, CSV_COLUMNS, float_format="{}",
                           formats={"sigma": "{:g}", "error_px": "{:.9g}"}, nan=None,
                           float_types=(float, np.floating), quote=False)


def markdown_text(summary, params: dict, methods=None) -> str:
    """Tables per regime: median, mean, and median relative to OpenCV.

    ``methods``: the rows, label → :class:`SyntheticMethod` (default :data:`METHODS`).
    """
    methods = METHODS if methods is None else methods
    sigmas = sorted({k[2] for k in summary})
    header = ["method"] + [f"σ={s:g}" for s in sigmas]
    lines = [
        "# Synthetic benchmark (Barath & Hajder, section 4.1)\n\n",
        f"Command: `hafpipe bench synthetic --planes {params['planes']} "
        f"--sigmas {','.join(f'{s:g}' for s in params['sigmas'])} --points {params['points']} "
        f"--affine-noise {params['affine_noise']:g} --seed {params['seed']}`\n\n",
        f"{params['planes']} planes per σ, {params['points']} points, point noise σ px on "
        f"both images; regime 2 multiplies each affine by I + N(0, {params['affine_noise']:g}); "
        f"regime 3 fits each affine to the point and its {K_NEIGHBOURS} nearest neighbours. "
        "Error: mean transfer error (px) of the noise-free points under the estimated H, "
        "per plane; the tables give its median and mean over planes. HA/HAF weight the "
        "affines automatically; \"unweighted\" uses a fixed affine σ of "
        f"{UNWEIGHTED_AFFINE_SIGMA:g} per px of point σ (a point row and an affine row weigh "
        "the same in Hartley coordinates, as in the paper's eq. 7). 3PT/HAF get the true F. "
        "Ratios to OpenCV are left out (—) at σ = 0, where OpenCV's own error is only "
        "numerical (~1e-5 px; ours ~1e-13 px).\n",
    ]
    for regime, title in REGIMES.items():
        labels = [lab for lab, spec in methods.items() if regime in spec.regimes]
        lines.append(f"\n## Regime {regime}: {title}\n")
        for what, fn in (("Median error (px)", lambda s: s["median"]),
                         ("Mean error (px)", lambda s: s["mean"])):
            rows = [[lab] + [f"{fn(summary[regime, lab, s]):.3f}" for s in sigmas]
                    for lab in labels]
            lines.append(f"\n{what}\n\n" + markdown_table(header, rows))
        rows = []
        for lab in labels:
            vals = []
            for s in sigmas:
                ref = summary[regime, "OpenCV", s]["median"]
                v = summary[regime, lab, s]["median"]
                vals.append("—" if s == 0 or not ref > 0 else f"{v / ref:.2f}")
            rows.append([lab] + vals)
        lines.append("\nMedian error relative to OpenCV\n\n" + markdown_table(header, rows))
        failed = {lab: sum(summary[regime, lab, s]["failed"] for s in sigmas) for lab in labels}
        if any(failed.values()):
            lines.append("\nFailures (no H): " + ", ".join(
                f"{lab} {n}" for lab, n in failed.items() if n) + "\n")
    return "".join(lines)


def run(out_dir, planes=100, sigmas=DEFAULT_SIGMAS, points=50, affine_noise=0.02, seed=0,
        plots=True, methods=None, progress=None) -> Path:
    """Run the benchmark and write ``synthetic.csv``, ``synthetic.md`` and plots.

    Parameters
    ----------
    out_dir : folder (created if missing).
    planes : planes per σ (≥ 1). sigmas : point noise levels, px (≥ 0).
    points : points per plane (> :data:`K_NEIGHBOURS`).
    affine_noise : spread of the regime-2 affine factor I + N(0, ·).
    seed : seed of every draw. plots : also write the PNG figures.
    methods : label → :class:`SyntheticMethod` (default :data:`METHODS`).
    progress : :class:`hafpipe.progress.Progress`, optional
        Steps per plane (:func:`run_benchmark`).

    Returns
    -------
    Path of ``synthetic.md``.
    """
    from ..io.atomic import write_text_atomic

    if planes < 1:
        raise InputError(f"--planes must be at least 1, got {planes}")
    if points <= K_NEIGHBOURS:
        raise InputError(f"--points must be more than {K_NEIGHBOURS}, got {points}")
    sigmas = tuple(float(s) for s in sigmas)
    if not sigmas or any(not (np.isfinite(s) and s >= 0) for s in sigmas):
        raise InputError(f"--sigmas must be non-negative numbers, got {sigmas}")
    if not (np.isfinite(affine_noise) and affine_noise >= 0):
        raise InputError(f"--affine-noise must be non-negative, got {affine_noise}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)

    t0 = time.perf_counter()
    result = run_benchmark(planes, sigmas, points, affine_noise, seed, methods, progress)
    log.info("synthetic benchmark: %d estimates in %.1f s", len(result.records),
             time.perf_counter() - t0)
    summary = result.summary
    write_text_atomic(out / "synthetic.csv", csv_text(result.records))
    md = write_text_atomic(out / "synthetic.md",
                           markdown_text(summary, result.params, result.methods))
    if plots:
        from .plots import write_synthetic_plots

        write_synthetic_plots(summary, out, REGIMES)
    return md
