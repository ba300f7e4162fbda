"""Closest-point projection of points onto a surface of quadratic or smooth facets (NumPy and C, no DOLFINx, no MPI).

A master surface is a chain of facets ordered along it; facet s is the quadratic
curve x_m(xi) = sum_j L_j(xi) y_sj, 0 <= xi <= 1, through its current points y_s0,
y_s1, y_s2 at xi = 0, 1/2, 1 (straight where y_s1 is the chord's mid-point), or on a
smooth surface the quartic through its vertices with the end tangents its
neighbours share, x_m = sum_j L_j y_sj + c0 D_s0 + c1 D_s1 (:mod:`.smooth`).  For a
point x_s the closest point solves

    f(xi) = (x_s - x_m(xi)) . x_m'(xi) = 0,        gap g = (x_s - x_m(xi)) . n      [docs/model.md §3]

with n = sign rot90(x_m') / |x_m'| the unit normal pointing out of the master body
(g < 0: interpenetration).  Invariants the callers rely on:

* Newton's method on f, Gauss-Newton where 1/2 |x_s - x_m|^2 is not convex in xi;
  inner facets are searched within -1/2 <= xi <= 3/2 (beyond, a neighbour is closer):
  a projection stopped at that limit has no closest point on its facet.  The iterations
  of a batch of points stop when no xi moved by 1e-14.
* Selection: the facet of the closest chord among the point's candidates, its two
  neighbours and the held facet are projected on with ``SELECTION_ITERATIONS`` Newton
  steps, from the chord's projection (on a smooth facet, which can be wavy: from the
  closest of ``SEED_POINTS``); the closest facet wins, at a tie (a vertex) one whose
  projection lies inside it; then ``PROJECTION_ITERATIONS`` at most on it, to roundoff.
* Hysteresis (``held``; on facets with kinks only, a smooth surface has none): a point
  keeps its previous facet while its xi stays within ``VERTEX_HYSTERESIS`` beyond the
  facet's ends, and inside a kink (no other facet contains the projection) within
  ``KINK_HYSTERESIS`` - short of the search limit: a point that moved on by more than a
  facet leaves its held facet.  Without it a point at a vertex flips between the two
  facets' normals from one Newton iterate to the next.
* With a candidate window, ``escaped`` reports an active point whose closest point lies
  beyond the window, and any point whose projection stopped at the search limit of the
  window's outer facet (its gap there means nothing: the step must be redone).
* Beyond a free end of the surface the end facet continues as its tangent line (C1),
  and the spring fades with the end factor phi = (1 - r^2)^2, r = overshoot / rho
  (``end_rounding`` rho, in facet lengths): a rounded corner.

The per-point work runs in C (closest_point.c, compiled with cffi on first use and cached:
:mod:`hatching_fenicsx.compiled`), every product and sum rounded as NumPy would; this module
holds the data, the constants and the facet bases the C code is given.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, cached_property
from pathlib import Path

import numpy as np

from ...compiled import load, pointer

#: tolerance on xi at the free ends of a master surface (end_rounding = 0: the spring is cut there)
END_TOLERANCE = 1e-6
#: Newton iterations of the closest-point projection on the candidate facets (to choose one) ...
SELECTION_ITERATIONS = 3
#: ... and at most on the chosen facet (to roundoff)
PROJECTION_ITERATIONS = 10
#: a point keeps its facet while its parameter stays within [-h, 1 + h] (hysteresis at vertices)
VERTEX_HYSTERESIS = 1e-3
#: ... and within [-h, 1 + h] with this h while no other facet contains its projection (inside a kink)
KINK_HYSTERESIS = 0.5
#: inner facets are searched within [-r, 1 + r] (beyond, a neighbour is closer)
INNER_REACH = 0.5
#: on a smooth facet (which can be wavy) a candidate's projection starts from the closest of these parameters
SEED_POINTS = np.linspace(0.0, 1.0, 9)

#: the facet bases as polynomials: basis function j = sum_k C[k, j] xi^k.  Quadratic: the Lagrange basis on
#: the nodes 0, 1/2, 1.  Smooth (smooth.py): the same, then c0 = xi (1 - xi)^2 (1 - 5 xi / 2) and
#: c1(xi) = -c0(1 - xi), which vanish at both ends, have c0'(0) = 1, c0'(1) = 0, c1'(0) = 0, c1'(1) = 1 and
#: mean zero over the facet (a uniform pressure loads the nodes as on the quadratic facet)
_QUADRATIC = np.array([[1.0, 0.0, 0.0], [-3.0, 4.0, -1.0], [2.0, -4.0, 2.0]])
_QUARTIC = np.array([[1.0, 0.0, 0.0, 0.0, 0.0], [-3.0, 4.0, -1.0, 1.0, 0.0], [2.0, -4.0, 2.0, -4.5, 1.5],
                     [0.0, 0.0, 0.0, 6.0, -4.0], [0.0, 0.0, 0.0, -2.5, 2.5]])


def _stacked(C: np.ndarray) -> np.ndarray:
    """(K, 3K): a basis's coefficient matrix C next to those of its first and second derivatives, all in the
    powers 1, xi, ..., xi^(K-1) (so that one product with the powers gives the three)."""
    K = len(C)
    k = np.arange(K, dtype=float)[:, None]
    dC, d2C = np.zeros_like(C), np.zeros_like(C)
    dC[:-1], d2C[:-2] = (k * C)[1:], (k * (k - 1) * C)[2:]
    return np.concatenate([C, dC, d2C], axis=1)


_BASES = {False: _stacked(_QUADRATIC), True: _stacked(_QUARTIC)}


def rot90(v: np.ndarray) -> np.ndarray:
    """The 2-vectors v (..., 2) turned by +90 degrees."""
    return np.stack([-v[..., 1], v[..., 0]], axis=-1)


def _powers(xi, K: int) -> np.ndarray:
    """(..., K): 1, xi, ..., xi^(K-1)."""
    xi = np.asarray(xi, dtype=float)
    powers = np.empty(xi.shape + (K,))
    powers[..., 0] = 1.0
    for k in range(1, K):
        powers[..., k] = powers[..., k - 1] * xi
    return powers


def facet_basis(xi, smooth: bool = False):
    """(L, dL, d2L): the basis of a facet curve at xi and its first and second xi-derivatives, (..., K) each:
    K = 3 quadratic Lagrange functions, or K = 5 on a smooth facet (``_QUARTIC``).  (Beyond a free end
    closest_points continues the facet by its tangent line: :attr:`ClosestPoints.basis`.)"""
    stacked = _BASES[smooth]
    K = len(stacked)
    values = _powers(xi, K) @ stacked
    return values[..., :K], values[..., K:2 * K], values[..., 2 * K:]


def lagrange(xi):
    """Quadratic Lagrange basis on the nodes 0, 1/2, 1 and its first derivative, (..., 3) each."""
    L, dL, _ = facet_basis(xi)
    return L, dL


@dataclass(frozen=True)
class MasterCurve:
    """A master surface in its current configuration: the chain of facets it is made of."""
    #: (S, K, 2) [R_i], ordered along the surface: each facet's current points at xi = 0, 1/2, 1 (K = 3, a
    #: quadratic facet), then its end-tangent corrections D0, D1 (K = 5, a smooth facet: :mod:`.smooth`)
    facets: np.ndarray
    sign: np.ndarray  #: (S,) +1/-1: outward normal = sign * rot90(dx/dxi) / |dx/dxi|
    free_start: bool = False  #: whether the surface's first vertex is a free end (else: continued by symmetry)
    free_end: bool = False  #: whether its last vertex is a free end
    end_rounding: float = 1.0  #: facet lengths over which a spring fades beyond a free end (0: cut at once)

    @property
    def smooth(self) -> bool:
        """Whether the facets are smooth (C1 across vertices: no hysteresis needed, :func:`closest_points`)."""
        return self.facets.shape[1] == 5

    @cached_property
    def coefficients(self) -> np.ndarray:
        """(S, K, 2) [R_i] each facet's curve in powers of its parameter, x_m(xi) = sum_k A_k xi^k."""
        return np.matmul(_BASES[self.smooth][:, :self.facets.shape[1]], self.facets)


@dataclass(frozen=True)
class ClosestPoints:
    """The closest points of P slave points on a :class:`MasterCurve` and the local geometry there."""
    seg: np.ndarray  #: (P,) facet of each point's closest point
    xi: np.ndarray  #: (P,) its parameter on that facet (beyond [0, 1] only near a vertex, a kink or a free end)
    g: np.ndarray  #: (P,) gap (x_s - x_m) . n [R_i], negative where the point penetrates
    n: np.ndarray  #: (P, 2) unit outward normal of the master at x_m
    tau: np.ndarray  #: (P, 2) tangent x_m' = dx_m/dxi [R_i]
    l2: np.ndarray  #: (P,) tau . tau [R_i^2]
    curvature: np.ndarray  #: (P, 2) x_m'' [R_i] (0 on a continuation beyond a free end)
    kappa: np.ndarray  #: (P,) n . x_m'' [R_i]
    dist: np.ndarray  #: (P,) distance to the chosen facet at the selection stage [R_i]
    phi: np.ndarray  #: (P,) end factor (1 on the surface, fading beyond a free end)
    dphi: np.ndarray  #: (P,) d phi / d xi
    d2phi: np.ndarray  #: (P,) d2 phi / d xi^2
    basis: tuple  #: (L, dL, d2L), (P, K) each: the facet basis at xi (K = 3 quadratic, 5 smooth)
    escaped: bool = False  #: a point's closest facet lies beyond its candidate window (closest_points)

    @property
    def active(self) -> np.ndarray:
        """(P,) the points whose spring acts: penetrating (g < 0) and not beyond a free end (phi > 0)."""
        return (self.g < 0) & (self.phi > 0)


#: the real fields of :class:`ClosestPoints` in the order closest_point.c writes them, with their columns per point
#: (0: a scalar per point; "K": one per point of the facet)
_REAL_FIELDS = (("xi", 0), ("g", 0), ("n", 2), ("tau", 2), ("l2", 0), ("curvature", 2), ("kappa", 0), ("dist", 0),
                ("phi", 0), ("dphi", 0), ("d2phi", 0), ("L", "K"), ("dL", "K"), ("d2L", "K"))


@cache
def _layout(K: int) -> tuple[list, int]:
    """([(field, its first row, its columns, whether (P, columns) else (P,))], rows) of the real fields' block
    (rows of P values each) for facets of K points."""
    layout, rows = [], 0
    for name, columns in _REAL_FIELDS:
        width = K if columns == "K" else max(columns, 1)
        layout.append((name, rows, width, columns != 0))
        rows += width
    return layout, rows


@cache
def _compiled():
    """(ffi, lib, {smooth: (the search's settings, the basis)}, the arrays they point to) of closest_point.c,
    compiled on first use (hatching_fenicsx.compiled)."""
    module = load(Path(__file__).with_name("closest_point.c"))
    ffi = module.ffi
    arrays = {"seeds": pointer(ffi, SEED_POINTS), **{smooth: pointer(ffi, basis) for smooth, basis in _BASES.items()}}
    settings = {"selection_iterations": SELECTION_ITERATIONS, "projection_iterations": PROJECTION_ITERATIONS,
                "vertex_hysteresis": VERTEX_HYSTERESIS, "kink_hysteresis": KINK_HYSTERESIS,
                "inner_reach": INNER_REACH, "end_tolerance": END_TOLERANCE}
    search = {False: ffi.new("search_t *", {**settings, "seeds_count": 0, "seeds": ffi.NULL}),
              True: ffi.new("search_t *", {**settings, "seeds_count": len(SEED_POINTS), "seeds": arrays["seeds"]})}
    return ffi, module.lib, {smooth: (search[smooth], arrays[smooth]) for smooth in (False, True)}, arrays


def closest_points(points: np.ndarray, curve: MasterCurve, candidates: np.ndarray | None = None,
                   held: np.ndarray | None = None) -> ClosestPoints:
    """The closest points of ``points`` (P, 2) [R_i] on ``curve`` (module docstring; closest_point.c).

    ``candidates``: (P, C) facets to search per point, a window of consecutive facets
    (default: all facets); ``held``: (P,) each point's facet at its previous evaluation
    (the hysteresis; None, and on a smooth curve: none).  With a window, ``escaped`` tells whether an
    active point's closest point lies beyond the window's outer facets, or any point's projection
    stopped at an outer facet's search limit.
    """
    P, S = len(points), len(curve.facets)
    C = S if candidates is None else np.shape(candidates)[1]
    # the C code indexes with these: check them here
    if np.shape(points) != (P, 2) or (held is not None and len(held) != P):
        raise ValueError(f"points {np.shape(points)} and held {np.shape(held)}: (P, 2) and (P,) expected")
    if candidates is not None and (np.shape(candidates) != (P, C) or C < 1
                                   or (P and not 0 <= np.min(candidates) <= np.max(candidates) < S)):
        raise ValueError(f"candidates {np.shape(candidates)}: (P = {P}, C >= 1) facets among {S} expected")
    ffi, lib, settings, _ = _compiled()
    smooth = curve.smooth
    search, c_basis = settings[smooth]
    K = curve.facets.shape[1]
    held = None if smooth else held  # no hysteresis across a smooth surface's vertices
    c = {name: pointer(ffi, a) for name, a in  # alive through the call
         (("points", points), ("facets", curve.facets), ("coefficients", curve.coefficients), ("sign", curve.sign))}
    c.update((name, pointer(ffi, a, integer=True)) for name, a in (("candidates", candidates), ("held", held)))
    c_curve = ffi.new("curve_t *", {"S": S, "K": K, "facets": c["facets"], "coefficients": c["coefficients"],
                                    "sign": c["sign"], "basis": c_basis, "free_start": bool(curve.free_start),
                                    "free_end": bool(curve.free_end), "end_rounding": curve.end_rounding})
    layout, rows = _layout(K)
    seg, real, escaped = np.empty(P, dtype=np.int64), np.empty(rows * P), ffi.new("int *")
    status = lib.closest_points(P, c["points"], c_curve, search, C,
                                c["candidates"], c["held"], pointer(ffi, seg, integer=True, writable=True),
                                pointer(ffi, real, writable=True), escaped)
    if status == -2:
        raise ValueError(f"facets of {K} points: 3 (quadratic) or 5 (smooth) expected")
    if status:
        raise MemoryError(f"closest points of {P} points on {S} facets")
    fields = {name: real[row * P:(row + width) * P].reshape(P, width) if shaped else real[row * P:(row + 1) * P]
              for name, row, width, shaped in layout}
    basis = fields.pop("L"), fields.pop("dL"), fields.pop("d2L")
    return ClosestPoints(seg=seg, **fields, basis=basis, escaped=bool(escaped[0]))
