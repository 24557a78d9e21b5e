"""``hafpipe bench rhe`` — speed of the batched RHE against the paper's loop.

Both estimators run on the same point pairs of one image pair, side by side
in one process: :func:`hafpipe.solvers.rhe.rhe_many` (batched coarse-to-fine
search) and :func:`hafpipe.solvers.rhe.rhe_bruteforce` (the exhaustive
angle-by-angle, patch-by-patch loop of Barath & Hajder, section 3). The
default image pair is rendered: a textured plane seen by the cameras of a
:func:`hafpipe.synthetic.random_plane_scene`, so the true plane is known and
the accuracy of both is reported too.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.atomic import write_text_atomic
from ..report import key_value_table
from ..geometry.normals import angle_between
from ..synthetic import PlaneScene, random_plane_scene
from .common import procedural_texture, timed


def textured_plane_pair(rng: np.random.Generator, texture=None, image_size=(800, 600),
                        **scene_kwargs) -> tuple[PlaneScene, np.ndarray, np.ndarray]:
    """Render a calibrated image pair of one textured plane.

    Image 1 is the texture (resized to ``image_size``) seen as the plane by
    camera 1; image 2 is image 1 warped through the plane's true homography
    (``cv2.warpPerspective``: image2(x) = image1(H⁻¹ x), black outside).

    Parameters
    ----------
    rng : generator for the scene (and the texture when none is given).
    texture : (h, w) grey array or path, optional (default: procedural).
    image_size : (width, height).
    scene_kwargs : passed to :func:`random_plane_scene`.

    Returns
    -------
    scene, image1, image2 — images float32 in [0, 1], shape (height, width).
    """
    import cv2

    w, h = image_size
    if texture is None:
        img1 = procedural_texture(rng, image_size)
    else:
        if isinstance(texture, (str, Path)):
            tex = cv2.imread(str(texture), cv2.IMREAD_GRAYSCALE)
            if tex is None:
                raise InputError(f"cannot read texture image {texture}")
        else:
            tex = np.asarray(texture)
        tex = tex.astype(np.float32)
        tex = (tex - tex.min()) / max(float(tex.max() - tex.min()), 1e-12)
        img1 = cv2.resize(tex, (w, h), interpolation=cv2.INTER_AREA)
    scene = random_plane_scene(rng, image_size=image_size, **scene_kwargs)
    img2 = cv2.warpPerspective(img1, scene.H, (w, h), flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    return scene, img1, img2


def _pair_normal_error(result, scene) -> float:
    if not result.ok:
        return float("nan")
    return float(np.degrees(angle_between(result.normal, scene.normal)))


@dataclass(frozen=True)
class RHESpeed:
    """Timings (ms per point pair) and agreement of fast and brute-force RHE.

    Wall-clock and process CPU time are both reported: on a shared machine
    the CPU time (all threads of this process) is the steadier figure.
    """

    n_pairs: int
    fast_ms: float           # rhe_many wall time / pairs (median of repeats)
    fast_cpu_ms: float       # …its CPU time
    fast_single_ms: float    # one rhe() call per pair, wall: median over pairs
    brute_ms: float          # rhe_bruteforce wall time / pairs (one run)
    brute_cpu_ms: float
    max_alpha_diff_deg: float    # max |α_fast − α_brute| over pairs both solved
    fast_normal_err_deg: float   # median angle to the true normal
    brute_normal_err_deg: float
    fast_evaluations: float      # mean number of angles scored per pair
    brute_evaluations: float

    @property
    def ratio(self) -> float:
        """Wall-clock speed-up, brute force / fast (batched)."""
        return self.brute_ms / self.fast_ms

    @property
    def cpu_ratio(self) -> float:
        """CPU-time speed-up, brute force / fast (batched)."""
        return self.brute_cpu_ms / self.fast_cpu_ms

    def table(self) -> str:
        """The markdown table of these figures (``rhe_speed.md``)."""
        per_angle_fast = 1e3 * self.fast_cpu_ms / self.fast_evaluations
        per_angle_brute = 1e3 * self.brute_cpu_ms / self.brute_evaluations
        rows = [
            ("point pairs", f"{self.n_pairs}"),
            ("fast RHE, batched: wall / CPU (ms/pair)",
             f"{self.fast_ms:.2f} / {self.fast_cpu_ms:.2f}"),
            ("fast RHE, one call per pair: wall (ms/pair)", f"{self.fast_single_ms:.2f}"),
            ("brute force: wall / CPU (ms/pair)",
             f"{self.brute_ms:.1f} / {self.brute_cpu_ms:.1f}"),
            ("speed-up brute / fast: wall, CPU", f"{self.ratio:.1f}×, {self.cpu_ratio:.1f}×"),
            ("angles scored per pair, fast / brute",
             f"{self.fast_evaluations:.0f} / {self.brute_evaluations:.0f}"),
            ("CPU per scored angle, fast / brute (µs)",
             f"{per_angle_fast:.0f} / {per_angle_brute:.0f}"),
            ("max |Δα| fast vs brute (deg)", f"{self.max_alpha_diff_deg:.3f}"),
            ("median normal error, fast (deg)", f"{self.fast_normal_err_deg:.3f}"),
            ("median normal error, brute (deg)", f"{self.brute_normal_err_deg:.3f}"),
        ]
        return key_value_table(rows)


def rhe_speed(n_pairs: int = 10, patch_size: int = 61, coarse: int = 36,
              brute_step_deg: float = 0.25, seed: int = 0, texture=None,
              min_pixel_distance: float = 40.0, repeats: int = 3) -> RHESpeed:
    """Time RHE (fast) against the brute-force reference on a rendered pair.

    Parameters
    ----------
    n_pairs : number of point pairs (drawn among the scene's points, at least
        ``min_pixel_distance`` apart in image 1).
    patch_size, coarse : RHE options.
    brute_step_deg : angular step of the brute-force grid, degrees.
    seed : scene, texture and pair selection.
    texture : optional grey image or path used as the plane's texture.
    min_pixel_distance : smallest image-1 distance of the two points of a pair.
    repeats : runs of the fast estimators (cheap); the median is reported.
        The brute force runs once.

    Returns
    -------
    RHESpeed.
    """
    if n_pairs < 1 or repeats < 1:
        raise InputError(f"n_pairs and repeats must be ≥ 1, got {n_pairs}, {repeats}")
    rng = np.random.default_rng(seed)
    scene, img1, img2 = textured_plane_pair(rng, texture)
    x1, x2 = scene.x1, scene.x2
    pairs = []
    for _ in range(100 * n_pairs):
        i, j = rng.choice(len(x1), 2, replace=False)
        if np.linalg.norm(x1[i] - x1[j]) >= min_pixel_distance:
            pairs.append((i, j))
        if len(pairs) == n_pairs:
            break
    pairs = np.array(pairs, dtype=np.int64)
    args = (img1, img2, scene.K1, scene.K2, scene.R, scene.t)

    def normal_error(results):
        return float(np.nanmedian([_pair_normal_error(r, scene) for r in results]))

    return time_rhe_pairs(args, x1, x2, pairs, repeats, brute_step_deg, normal_error,
                          patch_size=patch_size, coarse=coarse)[0]


def alpha_differences(fast, brute):
    """[(|α_fast − α_brute| in radians, fast result, brute result)] of the pairs
    both solved (α of the same plane is periodic with period π)."""
    return [(abs((f.alpha - b.alpha + np.pi / 2) % np.pi - np.pi / 2), f, b)
            for f, b in zip(fast, brute) if f.ok and b.ok]


def time_rhe_pairs(args, x1, x2, pairs, repeats, brute_step_deg, normal_error, **opts):
    """Time fast RHE against the brute-force reference on the same point pairs.

    ``args`` = (img1, img2, K1, K2, R, t); ``pairs`` (E, 2) indices into
    ``x1``, ``x2``; ``opts`` the options of :func:`~hafpipe.solvers.rhe.rhe`
    (``patch_size`` is also the brute force's); ``normal_error(results)`` the
    median normal error (degrees) of a list of results. The batched fast RHE
    runs ``repeats`` times after a warm-up (median reported), one call per
    pair ``repeats`` times per pair, the brute force once.

    Returns
    -------
    (RHESpeed, fast results, brute-force results)
    """
    from ..solvers.rhe import rhe, rhe_bruteforce, rhe_many

    E = len(pairs)
    rhe_many(*args, x1, x2, pairs[:1], **opts)          # warm-up (imports, caches)
    runs = [timed(lambda: rhe_many(*args, x1, x2, pairs, **opts)) for _ in range(repeats)]
    fast = runs[0][0]
    single = [np.median([timed(lambda: rhe(*args, x1[[i, j]], x2[[i, j]], **opts))[1]
                         for _ in range(repeats)]) for i, j in pairs]
    brute, brute_wall, brute_cpu = timed(lambda: [
        rhe_bruteforce(*args, x1[[i, j]], x2[[i, j]], patch_size=opts["patch_size"],
                       step=np.radians(brute_step_deg)) for i, j in pairs])
    dal = [d for d, _, _ in alpha_differences(fast, brute)]
    speed = RHESpeed(
        n_pairs=E,
        fast_ms=float(np.median([r[1] for r in runs])) * 1e3 / E,
        fast_cpu_ms=float(np.median([r[2] for r in runs])) * 1e3 / E,
        fast_single_ms=float(np.median(single)) * 1e3,
        brute_ms=brute_wall * 1e3 / E, brute_cpu_ms=brute_cpu * 1e3 / E,
        max_alpha_diff_deg=float(np.degrees(max(dal))) if dal else float("nan"),
        fast_normal_err_deg=normal_error(fast), brute_normal_err_deg=normal_error(brute),
        fast_evaluations=float(np.mean([r.n_evaluations for r in fast])),
        brute_evaluations=float(np.mean([r.n_evaluations for r in brute])))
    return speed, fast, brute


def run(out_dir=None, **options) -> tuple[RHESpeed, str]:
    """Run :func:`rhe_speed` and write its table to ``<out_dir>/rhe_speed.md``.

    Parameters
    ----------
    out_dir : folder (created if missing), or None to write nothing.
    options : keyword arguments of :func:`rhe_speed`.

    Returns
    -------
    (RHESpeed, the markdown table).
    """
    res = rhe_speed(**options)
    text = res.table()
    if out_dir is not None:
        path = Path(out_dir)
        path.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path / "rhe_speed.md", text + "\n")
    return res, text
