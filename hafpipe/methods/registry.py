"""The method registry: typed inputs and results, entries, specs, registration.

See :mod:`hafpipe.methods` for the contract; this module holds the types and
the table, the built-in entries are registered by :mod:`.builtin`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import total_ordering
from typing import Callable, Iterable, Mapping

import numpy as np

from ..errors import HafpipeError, InputError

#: What a method can need besides the points (``Method.needs``).
NEEDS = ("points", "acs", "F", "calibration", "images")

#: Inflation of the estimated affine σ for ACs derived from the points
#: (Delaunay/3PT): their errors are correlated with the point noise, see
#: :mod:`hafpipe.solvers.problem`. √(points per affine), about 3.
DERIVED_AFFINE_SIGMA_SCALE = 3.0

#: The pipeline's AC sources, the one list of them: the sources of
#: :mod:`hafpipe.stages.affine` (their index is what ``affines.npz`` stores),
#: what an AC method accepts as ``@SOURCE`` unless the caller offers more,
#: and the choices of ``hafpipe affine --source``.
AC_SOURCES = ("delaunay", "asift", "refined")

#: The AC sources best first: ``estimate.affine_source = auto`` takes the
#: first one present, and :func:`hafpipe.stages.estimate.best_method` ranks
#: a method's source variants by it.
AC_SOURCE_PREFERENCE = ("refined", "asift", "delaunay")


@dataclass(frozen=True, eq=False)
class Calibration:
    """Intrinsics of both views and the relative pose (x_cam2 = R x_cam1 + t)."""

    K1: np.ndarray
    K2: np.ndarray
    R: np.ndarray
    t: np.ndarray


@dataclass(frozen=True, eq=False)
class PlaneInput:
    """The data of one plane, as every method's ``estimate()`` takes it.

    Attributes
    ----------
    x1, x2 : (N, 2) pixel correspondences of the plane (x2 ≃ H x1).
    A : (N, 2, 2) ACs (``A[i, r, c] = ∂x2_r/∂x1_c``) or None.
    F : (3, 3) fundamental matrix (``x2ᵀ F x1 = 0``) or None.
    derived : the ACs were computed from the points themselves (Delaunay/3PT,
        neighbour fits): their estimated σ is inflated by ``sigma_scale``.
    sigma_scale : the inflation used when ``derived``; None:
        :data:`DERIVED_AFFINE_SIGMA_SCALE`.
    quality : (N,) per-AC weights of the affine rows in [0, 1], or None.
    calibration : :class:`Calibration` (RHE) or None.
    images : (grey1, grey2) float images (RHE) or None.
    edges : (E, 2) int point pairs (indices into ``x1``) for RHE, or None
        for :func:`hafpipe.methods.rhe_edges` of all the points.
    select_x1, select_x2 : points on which ``rhe-min`` judges the candidate
        planes (RMS transfer error); None: ``x1``, ``x2``.
    shared : scratch space of the methods run on the same plane (the RHE
        entries compute the edges' planes once for ``rhe`` and ``rhe-min``);
        pass one dict per plane, or leave the default (no sharing).
    """

    x1: np.ndarray
    x2: np.ndarray
    A: np.ndarray | None = None
    F: np.ndarray | None = None
    derived: bool = False
    sigma_scale: float | None = None
    quality: np.ndarray | None = None
    calibration: Calibration | None = None
    images: tuple | None = None
    edges: np.ndarray | None = None
    select_x1: np.ndarray | None = None
    select_x2: np.ndarray | None = None
    shared: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        """Number of correspondences."""
        return int(len(self.x1))

    def affine_sigma_scale(self) -> float:
        """The ``affine_sigma_scale`` of the solvers: 1, or the derived inflation."""
        if not self.derived:
            return 1.0
        if self.sigma_scale is not None:
            return float(self.sigma_scale)
        return DERIVED_AFFINE_SIGMA_SCALE


@dataclass(frozen=True, eq=False)
class PlaneResult:
    """What a method's ``estimate()`` returns.

    Attributes
    ----------
    H : (3, 3) homography image 1 → image 2, ``H[2, 2] = 1``.
    inliers : (N,) bool over the input's points.
    extra : JSON-able statistics the method reports besides (e.g. RHE's
        ``rhe_avg_rms_px``, ``n_edges``); written into ``estimates.json``.
    details : the estimator's own result object, not written anywhere (a
        :class:`hafpipe.robust.ransac.RansacResult` for hafpipe's RANSAC,
        :class:`hafpipe.methods.RHECandidates` for RHE), or None.
    covariance : the first-order covariance of H on its inliers, a
        :class:`hafpipe.solvers.covariance.HomographyCovariance` (the final
        fit's for hafpipe's RANSAC, the Gauss–Newton one of the point
        transfer cost at OpenCV's H), or None (not computable; RHE, whose H
        is a chosen candidate, not a least-squares fit).
    """

    H: np.ndarray
    inliers: np.ndarray
    extra: dict = field(default_factory=dict)
    details: object = None
    covariance: object = None


@dataclass(frozen=True)
class Method:
    """One registry entry.

    Attributes
    ----------
    name : the spec's NAME (lower case, no ``@``).
    summary : one line for ``--help`` and reports.
    estimate : ``estimate(inp: PlaneInput, section: Mapping) -> PlaneResult``;
        ``section`` is the ``[estimate]`` config section. Raises
        :class:`hafpipe.HafpipeError` when the method fails on the plane.
    needs : subset of :data:`NEEDS`.
    sample_size : minimal sample of the robust loop (None: not sampled, RHE).
    sources : accepted ``@SOURCE`` names (AC sources for AC methods); the
        caller of :func:`parse_method` can widen them.
    solver : name in :data:`hafpipe.solvers.SOLVERS` of the one-shot fit
        (:meth:`fit`), or None.
    one_shot : ``one_shot(inp, **options) -> H``, the one-shot fit of a
        method without a hafpipe solver (OpenCV's least squares), or None.
    robust : estimate() copes with outliers (a RANSAC); False: a one-shot fit.
    aliases : other names parsed to this entry (e.g. ``rhe-ncc`` → ``rhe``).
    """

    name: str
    summary: str
    estimate: Callable[[PlaneInput, Mapping], PlaneResult]
    needs: frozenset = frozenset({"points"})
    sample_size: int | None = None
    sources: tuple = ()
    solver: str | None = None
    robust: bool = True
    aliases: tuple = ()
    one_shot: Callable | None = None

    @property
    def needs_acs(self) -> bool:
        """The method uses ACs (``PlaneInput.A``)."""
        return "acs" in self.needs

    @property
    def needs_F(self) -> bool:
        """The method uses the fundamental matrix (``PlaneInput.F``)."""
        return "F" in self.needs

    @property
    def needs_calibration(self) -> bool:
        """The method uses :class:`Calibration` (``PlaneInput.calibration``)."""
        return "calibration" in self.needs

    @property
    def needs_images(self) -> bool:
        """The method uses the grey images (``PlaneInput.images``)."""
        return "images" in self.needs

    def missing(self, inp: PlaneInput) -> list[str]:
        """The needed inputs ``inp`` lacks (names of :data:`NEEDS`)."""
        have = {"points": inp.x1 is not None, "acs": inp.A is not None,
                "F": inp.F is not None, "calibration": inp.calibration is not None,
                "images": inp.images is not None}
        return [k for k in NEEDS if k in self.needs and not have[k]]

    def run(self, inp: PlaneInput, section: Mapping) -> PlaneResult:
        """:attr:`estimate` after checking that ``inp`` has what it needs.

        Raises
        ------
        InputError
            A needed input is None.
        HafpipeError
            The method failed on this plane.
        """
        lack = self.missing(inp)
        if lack:
            raise InputError(f"method {self.name!r} needs {', '.join(lack)}")
        return self.estimate(inp, section)

    def fit(self, inp: PlaneInput, **options) -> np.ndarray:
        """Non-robust one-shot fit of all of ``inp``'s points (no RANSAC).

        :attr:`one_shot` if set, else
        :func:`hafpipe.solvers.problem.estimate_homography` with
        :attr:`solver` (ACs and F passed when needed, ``affine_sigma_scale``
        from ``inp``); ``options`` are its keywords (normalize, refine,
        point_sigma, affine_sigma).

        Raises
        ------
        HafpipeError
            The method has no one-shot fit, or the data do not determine H.
        """
        if self.one_shot is not None:
            return self.one_shot(inp, **options)
        if self.solver is None:
            raise HafpipeError(f"method {self.name!r} has no one-shot fit")
        from ..solvers.problem import estimate_homography

        options.setdefault("affine_sigma_scale", inp.affine_sigma_scale())
        return estimate_homography(inp.x1, inp.x2, inp.A if self.needs_acs else None,
                                   inp.F if self.needs_F else None, method=self.solver,
                                   **options)


REGISTRY: dict[str, Method] = {}
"""name → :class:`Method`, in registration order (the order of ``--help``)."""
_ALIASES: dict[str, str] = {}


def _check_name(name, what: str) -> None:
    if (not isinstance(name, str) or not name or "@" in name or name != name.lower()
            or any(c.isspace() for c in name)):
        raise InputError(f"{what} {name!r}: lower case, no '@', no spaces")


def register(method: Method, replace: bool = False) -> Method:
    """Add ``method`` to :data:`REGISTRY` (and its aliases); returns it.

    With ``replace``, an entry of the same name is replaced where it stands
    (the order of ``--help`` and of report columns is kept), and a name or
    alias that was another entry's alias now resolves to ``method``. An alias
    never hides another entry's name.

    Raises
    ------
    InputError
        A bad name or alias, unknown needs, or the name or an alias is taken
        (unless ``replace``).
    """
    name = method.name
    _check_name(name, "method name")
    for a in method.aliases:
        _check_name(a, f"method {name!r}: alias")
    if name in method.aliases or len(set(method.aliases)) != len(method.aliases):
        raise InputError(f"method {name!r}: repeated name in aliases {method.aliases}")
    bad = set(method.needs) - set(NEEDS)
    if bad:
        raise InputError(f"method {name!r}: unknown needs {sorted(bad)} (known: {NEEDS})")
    for a in method.aliases:
        if a in REGISTRY and a != name:
            raise InputError(f"method {name!r}: alias {a!r} is a registered method")
    if not replace:
        for n in (name, *method.aliases):
            if n in REGISTRY or _ALIASES.get(n, name) != name:
                raise InputError(f"method name {n!r} is already registered")
    old = REGISTRY.get(name)
    if old is not None:
        for a in old.aliases:
            if _ALIASES.get(a) == name:
                del _ALIASES[a]
    REGISTRY[name] = method           # in place when replacing
    _ALIASES.pop(name, None)          # the name is no longer another entry's alias
    for a in method.aliases:
        _ALIASES[a] = name
    return method


def unregister(name: str) -> Method:
    """Remove an entry (and its aliases); returns it. KeyError if absent."""
    method = REGISTRY.pop(name)
    for a in method.aliases:
        if _ALIASES.get(a) == name:
            del _ALIASES[a]
    return method


def canonical_name(name: str) -> str:
    """The registered name ``name`` stands for (an alias resolved); ``name``
    itself when it is a registered name or unknown."""
    return name if name in REGISTRY else _ALIASES.get(name, name)


def method_names() -> tuple[str, ...]:
    """The registered names, in registration order."""
    return tuple(REGISTRY)


def get_method(name: str) -> Method:
    """The entry of ``name`` (or of an alias).

    Raises
    ------
    InputError
        Unknown name; the message lists the known methods.
    """
    key = canonical_name(name)
    try:
        return REGISTRY[key]
    except KeyError:
        raise InputError(f"unknown method {name!r} (known: {', '.join(REGISTRY)})") from None


@total_ordering
@dataclass(frozen=True)
class MethodSpec:
    """A parsed method spec ``NAME`` or ``NAME@SOURCE`` (e.g. ``ha@refined``).

    ``str(spec)`` gives back the canonical text (aliases resolved). Build it
    with :func:`parse_method` (validated); the constructor does not check.
    Specs sort by (name, source), the spec without a source first.
    """

    name: str
    source: str | None = None

    def __lt__(self, other):
        if not isinstance(other, MethodSpec):
            return NotImplemented
        return (self.name, self.source or "") < (other.name, other.source or "")

    def __str__(self) -> str:
        return self.name if self.source is None else f"{self.name}@{self.source}"

    @property
    def text(self) -> str:
        """``NAME`` or ``NAME@SOURCE``."""
        return str(self)

    @property
    def method(self) -> Method:
        """The registry entry (InputError if it is no longer registered)."""
        return get_method(self.name)

    @classmethod
    def parse(cls, text, ac_sources: Iterable[str] = (), point_sources: Iterable[str] = (),
              check: bool = True) -> "MethodSpec":
        """:func:`parse_method`."""
        return parse_method(text, ac_sources, point_sources, check)


def parse_method(text, ac_sources: Iterable[str] = (), point_sources: Iterable[str] = (),
                 check: bool = True, what: str = "method") -> MethodSpec:
    """Parse and validate a spec ``NAME`` or ``NAME@SOURCE``.

    Parameters
    ----------
    text : str (or a :class:`MethodSpec`, returned re-validated).
    ac_sources : AC sources the caller offers besides each AC method's own
        :attr:`Method.sources` (e.g. ``delaunay-grid``, ``sim1`` in eval vgg).
    point_sources : point sources the caller offers for methods without ACs
        (e.g. ``refined``: ``dlt@refined``, ``opencv@refined`` run on the
        refined points).
    check : False: syntax only (no registry look-up, any source), for reading
        specs back from files.
    what : how the error message names the spec (e.g. ``estimate.methods``).

    Returns
    -------
    MethodSpec with the canonical name (aliases resolved).

    Raises
    ------
    InputError
        Empty name, unknown method, or a source the method does not accept;
        the message names the spec and the known methods / sources.
    """
    if isinstance(text, MethodSpec):
        text = str(text)
    if not isinstance(text, str):
        raise InputError(f"{what}: {text!r} is not a method name")
    name, at, source = text.strip().partition("@")
    name, source = name.strip(), source.strip()
    if not name or (at and not source):
        raise InputError(f"{what}: bad method spec {text!r} (NAME or NAME@SOURCE; "
                         f"known: {', '.join(REGISTRY)})")
    if not check:
        return MethodSpec(name, source or None)
    try:
        m = get_method(name)
    except InputError:
        raise InputError(f"{what}: {text!r}: unknown method {name!r} "
                         f"(known: {', '.join(REGISTRY)})") from None
    if source:
        extra = tuple(ac_sources) if m.needs_acs else tuple(point_sources)
        accepted = tuple(dict.fromkeys(m.sources + extra))
        if source not in accepted:
            ok = (f"accepted: {', '.join(accepted)}" if accepted
                  else f"{m.name} takes no source")
            raise InputError(f"{what}: {text!r}: source {source!r} not accepted ({ok}; "
                             f"known methods: {', '.join(REGISTRY)})")
    return MethodSpec(m.name, source or None)


def describe(width: int = 10) -> str:
    """One line per registered method (``NAME  summary``), for ``--help``."""
    return "\n".join(f"{m.name:<{width}} {m.summary}" for m in REGISTRY.values())


__all__ = ["NEEDS", "AC_SOURCES", "AC_SOURCE_PREFERENCE", "DERIVED_AFFINE_SIGMA_SCALE",
           "Calibration", "PlaneInput", "PlaneResult", "Method", "REGISTRY", "register",
           "unregister", "canonical_name", "method_names", "get_method", "MethodSpec",
           "parse_method", "describe"]

