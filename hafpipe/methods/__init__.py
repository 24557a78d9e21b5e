"""The method registry: every homography method of hafpipe, in one table.

This docstring is the contract the estimate stage, the evaluations and the
benchmarks code against.

Entries
-------
:data:`REGISTRY` maps a name to a :class:`Method` (registration order is the
order of ``hafpipe estimate --help``, :func:`describe`):

=========  ============================================  ======================  ======
name       what                                           needs                   sample
=========  ============================================  ======================  ======
opencv     ``cv2.findHomography(…, RANSAC)``, LM-refined  points                  4
magsac     ``cv2.findHomography(…, USAC_MAGSAC)``         points                  4
dlt        hafpipe LO-RANSAC, normalized DLT              points                  4
3pt        hafpipe LO-RANSAC, 3PT                         points, F               3
ha         hafpipe LO-RANSAC, HA                          points, acs             2
haf        hafpipe LO-RANSAC, HAF                         points, acs, F          1
rhe        RHE on the Delaunay edges, best NCC            points, calibration,    —
           (alias ``rhe-ncc``)                            images
rhe-min    RHE, lowest RMS on the plane's points          same                    —
=========  ============================================  ======================  ======

"RHE AVG" is no entry: it is a figure the RHE entries report
(``extra["rhe_avg_rms_px"]``; :attr:`RHECandidates.avg_rms`).

A :class:`Method` has ``name``, ``summary`` (one line), ``needs`` (a subset
of :data:`NEEDS` = points, acs, F, calibration, images; also as
``needs_acs``, ``needs_F``, ``needs_calibration``, ``needs_images``),
``sample_size`` (minimal sample, None for RHE), ``sources`` (the
``@SOURCE`` names it accepts: :data:`AC_SOURCES` for ha/haf, none for the
others), ``solver`` (the :data:`hafpipe.solvers.SOLVERS` key of its one-shot
fit), ``robust`` and ``aliases``, and:

``method.estimate(inp: PlaneInput, section) -> PlaneResult``
    the method on one plane, ``section`` the ``[estimate]`` config section
    (threshold, confidence, max_iterations, seed, refine, normalize,
    scoring, magsac_cutoff, rhe_*). ``method.run(inp, section)`` is the same
    after checking that ``inp`` has what ``needs`` says (InputError
    otherwise). Failure on the plane: :class:`hafpipe.HafpipeError`.
``method.fit(inp, **options) -> H``
    the non-robust one-shot fit of all of ``inp``'s points
    (:func:`hafpipe.solvers.problem.estimate_homography` with ``solver``;
    OpenCV's least squares ``findHomography(…, 0)`` for opencv/magsac);
    ``options``: normalize, refine, point_sigma, affine_sigma. RHE has none.

Input and result
----------------
:class:`PlaneInput` (frozen): ``x1``, ``x2`` (N, 2); ``A`` (N, 2, 2) or None;
``F`` or None; ``derived`` (ACs computed from the points: σ inflated by
``sigma_scale``, default :data:`DERIVED_AFFINE_SIGMA_SCALE`); ``quality``
(N,) AC weights or None; ``calibration`` (:class:`Calibration` K1, K2, R, t)
and ``images`` (grey1, grey2) for RHE; ``edges`` (E, 2) RHE point pairs
(None: :func:`rhe_edges` of all the points); ``select_x1``/``select_x2``,
the points ``rhe-min`` judges by (None: x1, x2); ``shared``, a dict shared by
the methods run on the same plane (rhe and rhe-min compute the edges' planes
once: pass the same dict to both).

:class:`PlaneResult` (frozen): ``H`` (3, 3) image 1 → 2 with H[2, 2] = 1,
``inliers`` (N,) bool, ``extra`` (JSON-able statistics, written into
``estimates.json`` by the stage: RHE's n_edges, n_edges_ok, rhe_avg_rms_px,
edge_ncc, plane_ncc, selected_by; empty for the others) and ``details`` (the
estimator's own object, never written: the
:class:`~hafpipe.robust.ransac.RansacResult` with iterations/score for
dlt/3pt/ha/haf, the :class:`RHECandidates` for RHE, None for OpenCV).

OpenCV's methods draw from OpenCV's global RNG: a caller that needs a
fixed draw calls ``cv2.setRNGSeed`` first (the stage does not).

Specs
-----
:func:`parse_method` (also ``MethodSpec.parse``) turns ``"NAME"`` or
``"NAME@SOURCE"`` into a frozen, hashable :class:`MethodSpec`, ordered by
(name, source)
(``.name`` canonical, ``.source`` or None, ``str(spec)`` the text,
``.method`` the entry). Unknown names, and sources the method does not
accept, raise :class:`hafpipe.InputError` naming the spec and the known
methods. A caller offering more sources widens the check:
``parse_method(s, ac_sources=("delaunay-grid", "sim1"),
point_sources=("refined",))`` accepts ``ha@sim1`` and ``dlt@refined``;
the caller then builds the arrays of that source itself. ``check=False``
parses the syntax only (reading specs back from files);
:func:`canonical_name` resolves an alias (``rhe-ncc`` → ``rhe``).
:data:`AC_SOURCES` is the one list of the pipeline's AC sources,
:data:`AC_SOURCE_PREFERENCE` the same best first (``affine_source = auto``).

Adding a method
---------------
One solver file (e.g. ``hafpipe/solvers/my.py``, or any function) and one
entry::

    from hafpipe.methods import Method, PlaneResult, register
    register(Method("mine", "my solver in one line", my_estimate,
                    needs=frozenset({"points"}), sample_size=4))

``unregister("mine")`` removes it (tests); ``register(m, replace=True)``
replaces an entry where it stands (same place in ``--help`` and reports). The estimate stage validates
``estimate.methods`` against the registry at run time, and eval/bench
iterate :data:`REGISTRY` / :func:`method_names`, so a registered method is
accepted everywhere with no other edit. Built-in entries: :mod:`.builtin`.

Shared helpers
--------------
:func:`estimate_plane` (arrays in, ``(H, inliers)`` out: a thin wrapper
over ``Method.run``), :func:`scoring_options` (the RANSAC ``scoring`` /
``max_threshold`` of a section, validated), :data:`DERIVED_AFFINE_SIGMA_SCALE`
(3), :func:`rhe_edges`, :func:`rhe_candidates` (all of a plane's RHE planes,
for eval vgg's AVG/MIN/NCC triple on given calibration, images and edges),
:class:`RHEContext` (a pair's calibration, images and matches;
:func:`hafpipe.stages.estimate.rhe_context` builds it from a run folder).
"""
from __future__ import annotations

from .registry import (AC_SOURCE_PREFERENCE, AC_SOURCES, NEEDS, REGISTRY, Calibration, Method,
                       MethodSpec, PlaneInput, PlaneResult, canonical_name, describe,
                       get_method, method_names, parse_method, register, unregister)
from .rhe_entries import RHECandidates, RHEContext, rhe_candidates, rhe_edges, rhe_estimator
from .ransac_entries import (DERIVED_AFFINE_SIGMA_SCALE, estimate_plane, opencv_estimator,
                     ransac_estimator, scoring_options)
from . import builtin  # noqa: F401  (registers the built-in entries)

__all__ = [
    "AC_SOURCES", "AC_SOURCE_PREFERENCE", "canonical_name", "NEEDS", "REGISTRY", "Calibration", "Method", "MethodSpec", "PlaneInput",
    "PlaneResult", "describe", "get_method", "method_names", "parse_method", "register",
    "unregister", "RHECandidates", "RHEContext", "rhe_candidates", "rhe_edges",
    "rhe_estimator", "DERIVED_AFFINE_SIGMA_SCALE", "estimate_plane", "opencv_estimator",
    "ransac_estimator", "scoring_options",
]
