"""The Lebeda–Matas–Chum "homogr" single-homography pairs (BMVC 2012), in
the layouts they are published in.

A pair ``<pair>`` is

* ``<pair>A.*`` and ``<pair>B.*`` — the two images (png, jpg, …);
* its ground truth, one or more of:

  - ``<pair>_vpts.mat`` — the authors' file: a struct ``validation`` with
    ``pts`` (6×N homogeneous ``xA yA 1 xB yB 1``, the manually annotated,
    bundle-adjusted validation points, about 8) and, in most pairs,
    ``model`` (3×3, the same H as ``_model.txt``);
  - ``<pair>_model.txt`` — the ground-truth 3×3 homography. **Direction:**
    it maps image B to image A, ``x_A ≃ H_model · x_B`` (measured: the
    annotated points agree to 1e-13 px that way);
  - ``<pair>_pts.txt`` — ``xA yA 1 xB yB 1 label`` rows, image A first;
    label 1 rows are the validation points (the ``_vpts.mat`` points, to the
    last digit), label 0 rows tentative matches (not used here).

Layouts of a data-set folder ``D``: one folder per pair (``D/<pair>/…``, the
copy in ``../shared/data``), or the authors' distribution with every pair's
files side by side in ``D`` (``adamA.png``, ``adamB.png``, ``adam_vpts.mat``,
…; its ``vpts_old/`` folder of superseded points is then not looked into).
A pair is found by its ``_model.txt`` or ``_vpts.mat``.

The truth of a pair (:func:`read_truth`): the homography from
``_model.txt``, else from ``validation.model``, else fitted (normalized
DLT) to the ``_vpts.mat`` points; the validation points from ``_pts.txt``
(label 1), else from ``_vpts.mat``. A pair with only ``_model.txt`` has no
annotated points: it is scored on the points of a 10 × 10 grid over image A
whose image under H falls inside image B (``validation = "grid"``, the mean
transfer error over the overlap).

hafpipe matches A (image 1) to B (image 2), so its homographies map A to B:
:attr:`HomogrTruth.H_ab` is ``H_model⁻¹``.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.matches import read_homogr_vpts, read_pts_txt
from ..io.matrices import read_homography
from . import discover, find_image

__all__ = ["HomogrPair", "HomogrTruth", "GRID", "find_pairs", "read_truth", "overlap_grid"]

#: Grid (columns, rows) over image A of the validation points of a pair
#: whose only ground truth is its H.
GRID = (10, 10)


@dataclass(frozen=True)
class HomogrPair:
    """The files of one pair (image A = image 1, image B = image 2); the
    ground-truth files that are absent are None."""

    name: str
    root: Path
    image_a: Path
    image_b: Path
    model: Path | None
    points: Path | None
    vpts: Path | None = None


@dataclass(frozen=True)
class HomogrTruth:
    """Ground truth of a pair in hafpipe's direction (image A → image B).

    Attributes
    ----------
    H_ab : (3, 3) ``x_B ≃ H_ab x_A``, ``H_ab[2, 2] = 1`` (inverse of the file's).
    xa, xb : (M, 2) the validation points in A and B.
    validation : ``"annotated"`` (the authors' points) or ``"grid"`` (made
        from H: the pair has no annotated points).
    grid : (columns, rows) of the grid when ``validation`` is ``"grid"``.
    """

    H_ab: np.ndarray
    xa: np.ndarray
    xb: np.ndarray
    validation: str = "annotated"
    grid: tuple | None = None


def _pairs(folder: Path, on_incomplete) -> list[HomogrPair]:
    """The pairs whose ground-truth files are in ``folder``, by name."""
    def named(suffix):
        return {p.name[:-len(suffix)]: p for p in folder.glob(f"*{suffix}")
                if p.is_file() and len(p.name) > len(suffix)}

    models, vpts, pts = named("_model.txt"), named("_vpts.mat"), named("_pts.txt")
    out = []
    for name in sorted(set(models) | set(vpts), key=str.lower):
        a, b = find_image(folder, f"{name}A"), find_image(folder, f"{name}B")
        missing = [what for what, p in (("image A", a), ("image B", b)) if p is None]
        if missing:
            msg = (f"{folder}: homogr pair {name!r} lacks its {', '.join(missing)} "
                   f"(looked for {name}A.*, {name}B.* beside {name}_model.txt / "
                   f"{name}_vpts.mat)")
            if on_incomplete is None:
                raise InputError(msg)
            on_incomplete(msg)
            continue
        out.append(HomogrPair(name=name, root=folder, image_a=a, image_b=b,
                              model=models.get(name), points=pts.get(name),
                              vpts=vpts.get(name)))
    return out


def find_pairs(directory, names=None, on_incomplete=None) -> list[HomogrPair]:
    """The pairs of a homogr folder in either layout (case-insensitive name order).

    Parameters
    ----------
    directory : a folder of pair folders, a folder of pairs side by side (the
        authors' layout), or one pair folder.
    names : optional subset of pair names (all must exist).
    on_incomplete : None (an incomplete pair is an error), or a callable
        taking the message: the incomplete pair is then reported to it and
        left out (a benchmark skipping only that pair).

    Raises
    ------
    InputError
        Missing folder, no pair in it, incomplete pair (``on_incomplete``
        None), unknown name.
    """
    return discover(directory, lambda d: _pairs(d, on_incomplete), "homogr", "pair",
                    "<pair>A.*, <pair>B.* and <pair>_model.txt or <pair>_vpts.mat, in "
                    "<pair>/ or side by side", names, sort_key=lambda d: d.name.lower())


def _normalised_inverse(H_ba: np.ndarray, source) -> np.ndarray:
    try:
        H_ab = np.linalg.inv(H_ba)
    except np.linalg.LinAlgError:
        raise InputError(f"{source}: singular homography") from None
    if not np.isfinite(H_ab).all() or abs(H_ab[2, 2]) < 1e-300:
        raise InputError(f"{source}: cannot normalise the inverse homography")
    return H_ab / H_ab[2, 2]


def overlap_grid(H_ab: np.ndarray, size_a, size_b, grid=GRID, source="") -> tuple[np.ndarray,
                                                                                   np.ndarray]:
    """The points of a grid over image A that ``H_ab`` maps inside image B.

    Parameters
    ----------
    H_ab : (3, 3) ``x_B ≃ H_ab x_A``.
    size_a, size_b : (height, width) of images A and B.
    grid : (columns, rows); the points are the cell centres.
    source : names the truth in the error message.

    Returns
    -------
    (xa, xb) — (M, 2) each: the grid points inside the overlap and their images.

    Raises
    ------
    InputError
        Fewer than 4 grid points fall inside image B.
    """
    from ..geometry import apply_homography

    (ha, wa), (hb, wb) = size_a, size_b
    cols, rows = grid
    gx, gy = np.meshgrid((np.arange(cols) + 0.5) * wa / cols, (np.arange(rows) + 0.5) * ha / rows)
    xa = np.column_stack([gx.ravel(), gy.ravel()])
    with np.errstate(all="ignore"):
        xb = apply_homography(H_ab, xa)
    ok = np.all(np.isfinite(xb), axis=1) & (xb[:, 0] >= 0) & (xb[:, 0] <= wb - 1) \
        & (xb[:, 1] >= 0) & (xb[:, 1] <= hb - 1)
    if ok.sum() < 4:
        raise InputError(f"{source}: H maps only {int(ok.sum())} of the {cols}×{rows} grid "
                         f"points of image A into image B: no validation points")
    return xa[ok], xb[ok]


def _grid_points(pair: HomogrPair, H_ab: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Grid points of image A that H maps inside image B (see :data:`GRID`)."""
    from ..io.images import read_image

    try:
        return overlap_grid(H_ab, read_image(pair.image_a)[0].shape,
                            read_image(pair.image_b)[0].shape, GRID, str(pair.model))
    except InputError as exc:
        raise InputError(f"{exc} (add {pair.name}_pts.txt or {pair.name}_vpts.mat)") from None


def read_truth(pair: HomogrPair) -> HomogrTruth:
    """The ground-truth homography A → B and the validation points (see the
    module docstring for which file gives what).

    Raises
    ------
    InputError
        Unreadable or singular model, a points file without labels or
        without any label-1 row, a ``_vpts.mat`` with fewer than 4 points and
        no model, or (model only) no grid point inside image B.
    """
    from ..solvers.problem import estimate_homography

    vp = read_homogr_vpts(pair.vpts) if pair.vpts is not None else None
    if pair.model is not None:
        H_ab = _normalised_inverse(read_homography(pair.model), pair.model)
    elif vp is not None and vp[1] is not None:
        H_ab = _normalised_inverse(vp[1], f"{pair.vpts} (validation.model)")
    elif vp is not None:
        if len(vp[0]) < 4:
            raise InputError(f"{pair.vpts}: no 'validation.model' and only {len(vp[0])} "
                             f"points: cannot make the ground-truth H")
        H_ab = estimate_homography(vp[0].x1, vp[0].x2, method="dlt")
        H_ab = H_ab / H_ab[2, 2]
    else:  # never: a pair is found by one of the two files
        raise InputError(f"{pair.root}: pair {pair.name!r} has no ground truth")
    if pair.points is not None:
        m = read_pts_txt(pair.points)
        if m.labels is None:
            raise InputError(f"{pair.points}: no label column (label 1 marks the validation "
                             f"points)")
        val = m.labels == 1
        if not val.any():
            raise InputError(f"{pair.points}: no annotated validation point (label 1)")
        return HomogrTruth(H_ab=H_ab, xa=m.x1[val], xb=m.x2[val])
    if vp is not None:
        return HomogrTruth(H_ab=H_ab, xa=vp[0].x1, xb=vp[0].x2)
    xa, xb = _grid_points(pair, H_ab)
    return HomogrTruth(H_ab=H_ab, xa=xa, xb=xb, validation="grid", grid=GRID)
