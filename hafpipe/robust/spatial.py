"""Spatial coherence of a multi-plane labelling: a plane is a region in both images.

Sequential RANSAC and nearest-plane assignment (:mod:`hafpipe.robust.assign`)
label each correspondence by its residuals alone, so near the line where two
planes meet, or wherever one homography happens to map points of another
plane within the threshold, the labels of two planes interleave. Two tools
here use the neighbourhood structure of the correspondences instead:

* :func:`spatial_labelling` — the labelling that minimises a Potts energy
  (as GC-RANSAC, Barath & Matas CVPR 2018, and Progressive-X, ICCV 2019, do
  with a graph cut; PEARL, Isack & Boykov IJCV 2012, alternates it with
  refits)::

      E(L) = Σ_p D_p(L_p) + λ Σ_(p,q) [L_p ≠ L_q, both planes]

  with ``D_p(k) = (r_pk / s)²`` for a residual ``r_pk < t`` (a plane cannot
  take a point it does not map within the assignment threshold ``t``) and
  ``D_p(outlier) = (t / s)²``; ``s`` is the search threshold (the noise
  scale: 2σ), so λ means the same at any assignment threshold. The sum runs
  over the edges of :func:`neighbourhood_graph`. Only the
  disagreement of two *planes* costs: gross outliers are spread over the
  images, and charging a plane for neighbouring outliers would eat its
  border. The energy is minimised by α-expansion (Boykov, Veksler & Zabih
  2001) over the plane labels, each move an s–t minimum cut
  (:func:`scipy.sparse.csgraph.maximum_flow`). A point moves from plane a
  to plane b (which also maps it within ``t``) when its neighbours are
  mostly b's: ``D_p(b) − D_p(a) < λ (n_b − n_a)``.
* :func:`coherent_parts` — the connected parts of one plane's points in the
  neighbourhood graph of *all* points: a true plane is one region (or a few
  large ones); the points that one homography maps by accident on other
  planes are scattered between those planes' points and fall apart into
  small parts. CC-RANSAC (Gallo, Manduchi & Rafii, PRL 2011) scores plane
  hypotheses by their largest connected component for the same reason.

The graph: each correspondence is a point ``(x1, y1, x2, y2)`` of the joint
4-D space (GC-RANSAC's neighbourhood), joined to its ``k`` nearest
neighbours there, so two correspondences are neighbours only when they are
close in both images. scipy only: the cuts are small (one node per point
that can switch), and scipy's Dinic max-flow takes milliseconds for the
thousands of matches of a pair.
"""
from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import breadth_first_order, connected_components, maximum_flow
from scipy.spatial import cKDTree

__all__ = ["neighbourhood_graph", "potts_energy", "spatial_labelling", "coherent_parts"]

#: Energies are scaled to integers for the max-flow (it takes integer capacities).
_SCALE = 1000


def neighbourhood_graph(x1, x2, k: int = 8) -> sparse.csr_matrix:
    """The symmetric k-nearest-neighbour graph of correspondences in joint (x1, x2) space.

    Parameters
    ----------
    x1, x2 : (N, 2) pixel coordinates.
    k : neighbours per correspondence (fewer if N ≤ k).

    Returns
    -------
    (N, N) csr_matrix of 0/1 (bool) entries, symmetric, no self-loops.
    """
    z = np.hstack([np.asarray(x1, np.float64), np.asarray(x2, np.float64)])
    n = len(z)
    kk = min(int(k), n - 1)
    if kk < 1:
        return sparse.csr_matrix((n, n), dtype=bool)
    _, nb = cKDTree(z).query(z, kk + 1)
    rows = np.repeat(np.arange(n), kk)
    cols = nb[:, 1:].ravel()
    ok = cols < n
    G = sparse.csr_matrix((np.ones(int(ok.sum()), bool), (rows[ok], cols[ok])), shape=(n, n))
    G = (G + G.T).astype(bool).tocsr()
    G.setdiag(False)
    G.eliminate_zeros()
    return G


def _edges(graph):
    """(i, j) with i < j of a symmetric graph."""
    g = sparse.triu(graph, k=1).tocoo()
    return g.row.astype(np.int64), g.col.astype(np.int64)


def _unary(residuals, threshold, scale=None):
    """(K + 1, N) data costs: planes 0…K−1, then the outlier label (row K)."""
    R = np.asarray(residuals, np.float64)
    s = float(threshold if scale is None else scale)
    D = np.where(R < threshold, (R / s) ** 2, np.inf)
    return np.vstack([D, np.full((1, R.shape[1]), (threshold / s) ** 2)])


def potts_energy(residuals, labels, threshold, graph, weight, scale=None) -> float:
    """The energy of a labelling (module docstring); inf if a plane holds a point beyond ``t``."""
    D = _unary(residuals, threshold, scale)
    lab = np.asarray(labels)
    K = D.shape[0] - 1
    data = D[np.where(lab >= 0, lab, K), np.arange(lab.size)].sum()
    i, j = _edges(graph)
    clash = (lab[i] >= 0) & (lab[j] >= 0) & (lab[i] != lab[j])
    return float(data + weight * clash.sum())


def _expand(D, lab, alpha, i, j, weight):
    """One α-expansion move; the new labels (a copy)."""
    n = lab.size
    K = D.shape[0] - 1
    cur = np.where(lab >= 0, lab, K)
    d0 = D[cur, np.arange(n)]
    d1 = D[alpha]
    free = np.isfinite(d1) & (lab != alpha)
    if not free.any():
        return lab
    # V(a, b) = weight if both planes and different
    def V(a, b):
        return weight * ((a >= 0) & (b >= 0) & (a != b))

    c0 = np.where(free, d0, 0.0)
    c1 = np.where(free, d1, 0.0)
    fi, fj = free[i], free[j]
    li, lj = lab[i], lab[j]
    # an edge with one free end: a unary term of that end
    m = fi & ~fj
    # free i, fixed j (at lab[j], or α if lab[j] == α)
    np.add.at(c0, i[m], V(li[m], lj[m]))
    np.add.at(c1, i[m], V(np.full(m.sum(), alpha), lj[m]))
    m = fj & ~fi
    np.add.at(c0, j[m], V(lj[m], li[m]))
    np.add.at(c1, j[m], V(np.full(m.sum(), alpha), li[m]))
    # both free: E = A + (C−A) x_i + (D−C) x_j + W (1−x_i) x_j, D = V(α, α) = 0
    m = fi & fj
    pi, pj = i[m], j[m]
    A = V(li[m], lj[m])
    B = V(li[m], np.full(m.sum(), alpha))      # x_i = 0, x_j = 1
    C = V(np.full(m.sum(), alpha), lj[m])      # x_i = 1, x_j = 0
    W = B + C - A                              # ≥ 0: Potts between planes is a metric
    np.add.at(c1, pi, C - A)
    np.add.at(c1, pj, -C)
    # node ids: the free points 0…F−1, source F, sink F+1
    idx = np.flatnonzero(free)
    F = idx.size
    pos = np.full(n, -1)
    pos[idx] = np.arange(F)
    a = c1[idx] - c0[idx]                      # cost of switching, per free point
    s, t = F, F + 1
    cap_s = np.round(np.maximum(a, 0) * _SCALE).astype(np.int64)    # s→p: paid if p switches
    cap_t = np.round(np.maximum(-a, 0) * _SCALE).astype(np.int64)   # p→t: paid if p stays
    w = np.round(W * _SCALE).astype(np.int64)
    keep = w > 0
    rows = np.concatenate([np.full(F, s), np.arange(F), pos[pi[keep]]])
    cols = np.concatenate([np.arange(F), np.full(F, t), pos[pj[keep]]])
    caps = np.concatenate([cap_s, cap_t, w[keep]])
    nz = caps > 0
    G = sparse.csr_matrix((caps[nz].astype(np.int32), (rows[nz], cols[nz])), shape=(F + 2, F + 2))
    G.sum_duplicates()
    flow = maximum_flow(G, s, t).flow
    residual = (G - flow).tocsr()
    residual.data = (residual.data > 0).astype(np.int8)
    residual.eliminate_zeros()
    reach = breadth_first_order(residual, s, directed=True, return_predecessors=False)
    stay = np.zeros(F + 2, bool)
    stay[reach] = True
    new = lab.copy()
    new[idx[~stay[:F]]] = alpha
    return new


def spatial_labelling(residuals, threshold, graph, weight, labels=None, max_sweeps=5,
                      scale=None):
    """Minimise the Potts energy of the module docstring by α-expansion.

    Parameters
    ----------
    residuals : (K, N) transfer errors of K planes (px), +inf where a plane
        cannot map a point.
    threshold : px — a plane can take a point only within it.
    graph : (N, N) symmetric neighbourhood (:func:`neighbourhood_graph`).
    weight : λ, the cost of one edge between two different planes, in units
        of a residual of ``scale`` (0: nearest-plane labels).
    labels : (N,) start (−1 outlier); default the nearest plane within
        ``threshold``.
    max_sweeps : cap on the sweeps over all plane labels.
    scale : px, the residual of unit cost ``s`` (default ``threshold``).

    Returns
    -------
    (N,) int labels, −1 outlier. Every expansion lowers the energy or
    leaves it, so the result is never worse than the start (a start label
    whose plane does not map the point within ``threshold`` is first
    replaced by the nearest plane that does, else by the outlier label).
    """
    R = np.asarray(residuals, np.float64)
    K, n = R.shape
    D = _unary(R, threshold, scale)
    if labels is None:
        best = np.argmin(D[:K], axis=0) if K else np.zeros(n, int)
        labels = np.where(np.isfinite(D[best, np.arange(n)]) if K else False, best, -1)
    lab = np.asarray(labels, np.int64).copy()
    # a start label whose plane no longer maps the point within t (after a
    # refit): the nearest plane that does, else the outlier label
    cur = D[np.where(lab >= 0, lab, K), np.arange(n)]
    bad = ~np.isfinite(cur)
    if bad.any():
        best = np.argmin(D[:K], axis=0)
        ok = np.isfinite(D[best, np.arange(n)])
        lab[bad] = np.where(ok[bad], best[bad], -1)
    if K < 2 or weight <= 0:
        return lab
    i, j = _edges(graph)
    energy = potts_energy(R, lab, threshold, graph, weight, scale)
    for _ in range(int(max_sweeps)):
        changed = False
        for alpha in range(K):
            new = _expand(D, lab, alpha, i, j, weight)
            if np.array_equal(new, lab):
                continue
            e = potts_energy(R, new, threshold, graph, weight, scale)
            if e < energy - 1e-9:
                lab, energy, changed = new, e, True
        if not changed:
            break
    return lab


def coherent_parts(members, graph):
    """The connected parts of a point set in the neighbourhood graph, largest first.

    Parameters
    ----------
    members : (M,) int indices of one plane's points.
    graph : (N, N) the neighbourhood graph of all points
        (:func:`neighbourhood_graph`).

    Returns
    -------
    list of (m,) int arrays (indices into the N points), by decreasing size.
    """
    members = np.asarray(members, np.int64)
    if members.size == 0:
        return []
    sub = graph[members][:, members]
    _, comp = connected_components(sub, directed=False)
    parts = [members[comp == c] for c in range(comp.max() + 1)]
    return sorted(parts, key=len, reverse=True)
