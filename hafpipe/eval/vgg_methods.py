"""The methods of ``hafpipe eval vgg``: the specs each protocol runs, built
from the method registry (:mod:`hafpipe.methods`) plus this evaluation's own
sources, and the one place each protocol turns a spec into a homography.

*Dense* specs: every registered method except ``dlt`` (the paper's Table 3
compares the RANSACs against OpenCV's 4-point RSC, which plays that part),
an AC method once per AC source (:data:`SOURCES`: the pipeline's
``delaunay``, ``asift``, ``refined`` plus this evaluation's
``delaunay-grid``); RHE as the paper's three figures from one set of
candidate planes (:data:`RHE_PICKS`: ``rhe-avg``, the evaluation's own;
``rhe-min`` and ``rhe``, the registry's picks: lowest RMS, best NCC).

*Sparse* specs: every registered method with a hafpipe solver
(:attr:`hafpipe.methods.Method.solver`), fitted once, non-robustly, to k ≥ its
sample size points; a point method also ``@refined`` (on the refined
points), an AC method once per real source and then once per simulated
source (:data:`SIMULATED`).

``--methods`` takes families (a registered name, all its specs; the family
``rhe``: the three RHE figures ``rhe-avg``, ``rhe-min`` and ``rhe``) or single
specs (:func:`expand_methods`; the registry's aliases too: ``rhe-ncc`` selects
the NCC figure alone, whose key in the tables, CSV and JSON is ``rhe``).
"""
from __future__ import annotations

import math

import numpy as np

from ..errors import HafpipeError, InputError
from ..metrics import rms_transfer_error
from ..methods import REGISTRY, Calibration, MethodSpec, PlaneInput, parse_method

__all__ = ["SOURCES", "DELAUNAY_GRID_PX", "SIMULATED", "RHE_PICKS", "DENSE_EXCLUDED",
           "dense_specs", "sparse_specs", "ratio_pairs", "needs_images", "dense_label",
           "sparse_label", "sample_size", "sparse_left_out", "min_k", "families", "expand_methods", "is_rhe", "parse", "source_of",
           "affines", "dense_estimate", "rhe_errors", "sparse_estimate", "sparse_error"]

#: AC sources for AC methods: the pipeline's and the thinned-mesh Delaunay.
SOURCES = ("delaunay", "delaunay-grid", "asift", "refined")
#: Grid (px) of the thinned mesh of the ``delaunay-grid`` source.
DELAUNAY_GRID_PX = 32.0
#: Simulated AC sources of the sparse protocol: name → relative error σ of
#: ground-truth-plane affines (:func:`hafpipe.synthetic.perturb_affines`).
SIMULATED = {"sim1": 0.01, "sim3": 0.03}
#: RHE's figures: spec → how the candidate is chosen ("avg": the mean error
#: over all candidates, the paper's RHE AVG; "rms": the lowest RMS on the
#: plane's correspondences, registry ``rhe-min``; "ncc": the best
#: photo-consistency over the plane, registry ``rhe``, alias ``rhe-ncc``;
#: "edge": the best NCC of a candidate's own edge, the pick ``rhe`` made
#: before, kept as a figure). :meth:`hafpipe.methods.RHECandidates.pick`.
RHE_PICKS = {"rhe-avg": "avg", "rhe-min": "rms", "rhe": "ncc", "rhe-edge": "edge"}
#: Registered methods the dense protocol leaves out (see the module docstring).
DENSE_EXCLUDED = ("dlt",)

_LABELS = {"opencv": "OpenCV RSC", "magsac": "OpenCV USAC_MAGSAC", "rhe-avg": "RHE AVG",
           "rhe-min": "RHE MIN", "rhe": "RHE NCC", "rhe-edge": "RHE edge NCC"}


def _is_rhe_method(m) -> bool:
    """A registered RHE pick: it needs the calibration and images and has no solver."""
    return m.needs_calibration and m.needs_images and m.solver is None


def dense_specs() -> list[str]:
    """Every dense spec, in table order (registry order, RHE's figures last)."""
    out, rhe = [], False
    for m in REGISTRY.values():
        if m.name in DENSE_EXCLUDED:
            continue
        if _is_rhe_method(m):
            rhe = True
        elif m.needs_acs:
            out += _specs(m, SOURCES)
        else:
            out.append(m.name)
    return out + (list(RHE_PICKS) if rhe else [])


def _specs(m, sources) -> list[str]:
    """The spec texts ``NAME@SOURCE`` of a method (``NAME`` for a None source)."""
    return [str(MethodSpec(m.name, s)) for s in sources]


def sample_size(m) -> int | None:
    """A method's minimal sample: its own :attr:`~hafpipe.methods.Method.sample_size`,
    else its solver's (:data:`hafpipe.solvers.SOLVERS`); None when neither is known."""
    from ..solvers import SOLVERS

    if m.sample_size is not None:
        return int(m.sample_size)
    solver = SOLVERS.get(m.solver)
    return None if solver is None else int(solver.sample_size)


def _sparse_methods() -> list:
    """The registered methods of the sparse protocol: a hafpipe solver and a
    known minimal sample (:func:`sparse_left_out` names the others)."""
    return [m for m in REGISTRY.values() if m.solver is not None and sample_size(m) is not None]


def sparse_left_out() -> list[str]:
    """Registered methods with a solver but no known minimal sample: the
    sparse protocol cannot draw their samples and leaves them out."""
    return [m.name for m in REGISTRY.values() if m.solver is not None and sample_size(m) is None]


def sparse_specs() -> list[str]:
    """Every sparse spec, in table order (simulated AC sources last)."""
    solvers = _sparse_methods()
    out = []
    for m in solvers:
        out += _specs(m, SOURCES) if m.needs_acs else _specs(m, (None, "refined"))
    out += [s for m in solvers if m.needs_acs for s in _specs(m, SIMULATED)]
    return out


def ratio_pairs() -> list[tuple[str, str]]:
    """(AC method, point method) pairs whose sparse medians are compared: each
    AC solver with the first point solver of the same need for F (HA / DLT,
    HAF / 3PT)."""
    solvers = _sparse_methods()
    out = []
    for m in solvers:
        if m.needs_acs:
            den = next((d for d in solvers if not d.needs_acs and d.needs_F == m.needs_F), None)
            if den is not None:
                out.append((m.name, den.name))
    return out


def needs_images(specs) -> bool:
    """Some dense spec needs the grey images (RHE's figures, or a method that
    says so)."""
    return any(is_rhe(s) or parse(s).method.needs_images for s in specs)


def dense_label(spec: str) -> str:
    """Table label of a dense spec (``HA RSC (refined)``)."""
    if spec in _LABELS:
        return _LABELS[spec]
    ms = parse(spec)
    return f"{ms.name.upper()} RSC" + (f" ({ms.source})" if ms.source else "")


def sparse_label(spec: str) -> str:
    """Table label of a sparse spec (``DLT (refined points)``, ``HA (simulated ACs, 3 %)``)."""
    ms = parse(spec)
    name, source = ms.name.upper(), ms.source
    if source in SIMULATED:
        return f"{name} (simulated ACs, {100 * SIMULATED[source]:.0f} %)"
    if source == "refined" and not ms.method.needs_acs:
        return f"{name} (refined points)"
    return name + (f" ({source})" if source else "")


def min_k(spec: str) -> int:
    """Smallest sparse sample of a spec: its method's minimal sample
    (:func:`sample_size`; a sparse spec always has one)."""
    return sample_size(parse(spec).method)


def families() -> list[str]:
    """The names ``--methods`` accepts as families: the registered methods the
    protocols run, and ``rhe`` (RHE's three figures)."""
    specs = dense_specs() + sparse_specs()
    names = [n for n, m in REGISTRY.items() if not _is_rhe_method(m)
             and any(_family_of(s) == n for s in specs)]
    return names + (["rhe"] if any(is_rhe(s) for s in specs) and "rhe" not in names else [])


def _family_of(spec: str) -> str:
    return "rhe" if is_rhe(spec) else parse(spec).name


def expand_methods(selection) -> tuple[list[str], list[str]]:
    """Dense and sparse method specs selected by families or specs.

    Parameters
    ----------
    selection : names of :func:`families` (all their specs) or single specs
        (``ha@refined``, ``rhe-min``); None selects everything.

    Returns
    -------
    (dense specs, sparse specs), each in table order.

    Raises
    ------
    InputError
        An unknown name.
    """
    dense_all, sparse_all = dense_specs(), sparse_specs()
    if selection is None:
        return dense_all, sparse_all
    fams = families()
    dense, sparse = [], []
    for f in selection:
        f = f.strip()
        if f in fams:
            dense += [m for m in dense_all if _family_of(m) == f]
            sparse += [m for m in sparse_all if _family_of(m) == f]
        elif _canonical(f) in dense_all or _canonical(f) in sparse_all:
            c = _canonical(f)
            dense += [c] if c in dense_all else []
            sparse += [c] if c in sparse_all else []
        else:
            raise InputError(f"unknown method {f!r} (families: {', '.join(fams)}; "
                             f"or a spec such as ha@refined, rhe-min)")
    keep = lambda xs, order: [m for m in order if m in xs]  # noqa: E731
    return keep(dense, dense_all), keep(sparse, sparse_all)


def _canonical(spec: str) -> str:
    """A spec as listed (``rhe-avg``), or as the registry spells it (aliases
    resolved: ``rhe-ncc`` → ``rhe``); the text itself if it parses not."""
    if spec in RHE_PICKS:
        return spec
    try:
        return str(parse(spec))
    except InputError:
        return spec


def is_rhe(spec: str) -> bool:
    """The spec is one of RHE's figures (all computed per plane at once)."""
    return spec in RHE_PICKS


def parse(spec: str):
    """The :class:`hafpipe.methods.MethodSpec` of a dense/sparse spec (not an
    RHE figure), this evaluation's sources allowed."""
    return parse_method(spec, ac_sources=SOURCES + tuple(SIMULATED), point_sources=("refined",))


def source_of(spec: str) -> str:
    """The AC/point source of a spec (``"asift"`` when it names none)."""
    return parse(spec).source or "asift"


def affines(source, corr, idx, F, max_edge_factor):
    """(x2, A) of the correspondences ``idx`` for an AC source; NaN rows where none.

    Parameters
    ----------
    source : a name of :data:`SOURCES`.
    corr : :class:`hafpipe.eval.pairs.PairMatches`.
    idx : (M,) indices into it.
    F : (3, 3) the cameras' F (Delaunay ACs).
    max_edge_factor : the ``[affine]`` mesh's longest-edge factor.

    Raises
    ------
    HafpipeError
        ``refined`` without refined ACs.
    """
    from ..features.delaunay import delaunay_affines, grid_delaunay_affines, mean_per_point

    if source == "delaunay-grid":
        p, A, _ = grid_delaunay_affines(corr.x1[idx], corr.x2[idx], F, DELAUNAY_GRID_PX,
                                        max_edge_factor)
        return corr.x2[idx], mean_per_point(len(idx), p, A)[0]
    if source == "asift":
        return corr.x2[idx], corr.A[idx]
    if source == "refined":
        if corr.A_refined is None:
            raise HafpipeError("no refined ACs (refinement unavailable)")
        return corr.x2_refined[idx], corr.A_refined[idx]
    p, A, _ = delaunay_affines(corr.x1[idx], corr.x2[idx], F, max_edge_factor=max_edge_factor)
    return corr.x2[idx], mean_per_point(len(idx), p, A)[0]


def dense_estimate(spec, corr, fit, truth, section, max_edge_factor, grey=None):
    """One dense method's H from the fitting half ``fit`` of a plane
    (:meth:`hafpipe.methods.Method.run`).

    Parameters
    ----------
    spec : a dense spec (not an RHE figure).
    corr : :class:`hafpipe.eval.pairs.PairMatches`; fit : (M,) indices into it.
    truth : the pair's :class:`~hafpipe.datasets.vgg_truth.PairTruth` (F, K, R, t).
    section : the ``[estimate]`` config section.
    max_edge_factor : of the Delaunay ACs.
    grey : the pair's grey images, for a method that needs them.

    Returns
    -------
    (H, number of inliers, number of correspondences used)

    Raises
    ------
    HafpipeError
        The method failed, or the source's ACs are unavailable.
    """
    ms = parse(spec)
    m = ms.method
    x1, x2, A = corr.x1[fit], corr.x2[fit], None
    source = ms.source or ""
    if m.needs_acs:
        x2, A = affines(source, corr, fit, truth.F, max_edge_factor)
        ok = np.all(np.isfinite(A), axis=(1, 2)) & np.all(np.isfinite(x2), axis=1)
        x1, x2, A = x1[ok], x2[ok], A[ok]
    cal = Calibration(truth.K1, truth.K2, truth.R, truth.t) if m.needs_calibration else None
    r = m.run(PlaneInput(x1, x2, A, truth.F, derived=source.startswith("delaunay"),
                         calibration=cal, images=grey if m.needs_images else None), section)
    return r.H, int(np.sum(r.inliers)), len(x1)


def rhe_errors(specs, corr, fit, all_idx, truth, plane, grey, section):
    """RHE's figures (:data:`RHE_PICKS`) on the ground-truth corners.

    The candidate planes are :func:`hafpipe.methods.rhe_candidates` of the
    fitting half's edges, judged ("rms") on all the plane's correspondences.

    Returns
    -------
    ({spec: rms px}, edges that gave a plane, edges tried)

    Raises
    ------
    HafpipeError
        No edge gave a plane.
    """
    from ..methods import rhe_candidates

    inp = PlaneInput(corr.x1[fit], corr.x2[fit], F=truth.F,
                     calibration=Calibration(truth.K1, truth.K2, truth.R, truth.t),
                     images=grey, select_x1=corr.x1[all_idx], select_x2=corr.x2[all_idx])
    c = rhe_candidates(inp, section)
    gt = np.array([rms_transfer_error(r.H, plane.x1, plane.x2) for r in c.results])
    out = {"avg": float(np.mean(gt))}
    out.update({by: float(gt[c.pick(by)]) for by in ("rms", "ncc", "edge")})
    return {s: out[RHE_PICKS[s]] for s in specs}, len(c.results), c.n_edges


def sparse_estimate(spec, x1, x2s, As, F):
    """A non-robust fit of one sparse method on the points ``x1``
    (:meth:`hafpipe.methods.Method.fit`).

    ``x2s``/``As``: source → (k, 2) points in image 2 / (k, 2, 2) ACs.

    Raises
    ------
    HafpipeError
        Degenerate sample.
    """
    ms = parse(spec)
    m = ms.method
    source = ms.source or ""
    return m.fit(PlaneInput(x1, x2s[source or "asift"], As.get(source) if m.needs_acs else None,
                            F, derived=source.startswith("delaunay")))


def sparse_error(spec, x1, x2s, As, F, plane) -> float:
    """RMS error on the ground-truth corners of :func:`sparse_estimate` (∞ on failure)."""
    try:
        H = sparse_estimate(spec, x1, x2s, As, F)
    except HafpipeError:
        return math.inf
    e = rms_transfer_error(H, plane.x1, plane.x2)
    return e if np.isfinite(e) else math.inf
