"""Closest-point projection of points onto a surface of quadratic or smooth facets (pure NumPy, no DOLFINx, no MPI).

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
  a projection stopped at that limit has no closest point on its facet.
* The closest facet wins; at a tie (a vertex) a facet whose projection lies inside it.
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
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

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


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a . b over the last axis of 2-vectors (..., 2) (several times faster than einsum on small arrays)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


def _powers(xi, K: int) -> np.ndarray:
    """(..., K): 1, xi, ..., xi^(K-1)."""
    xi = np.asarray(xi, dtype=float)
    powers = np.empty(xi.shape + (K,))
    powers[..., 0] = 1.0
    for k in range(1, K):
        powers[..., k] = powers[..., k - 1] * xi
    return powers


def _basis(xi, smooth: bool):
    """(L, dL, d2L) at xi, (..., K) each: the K = 3 quadratic facet functions, or K = 5 on a smooth facet."""
    stacked = _BASES[smooth]
    K = len(stacked)
    values = _powers(xi, K) @ stacked
    return values[..., :K], values[..., K:2 * K], values[..., 2 * K:]


def _polynomial(A: np.ndarray, xi: np.ndarray, derivatives: bool = True):
    """x_m (and x_m', x_m'') (..., 2) at xi (...) of the facet curves x_m = sum_k A_k xi^k, A (K, ..., 2) (Horner;
    the powers first, so that each A_k is one contiguous array)."""
    t = xi[..., None]
    K = A.shape[0]
    x = A[K - 1]
    for k in range(K - 2, -1, -1):
        x = x * t + A[k]
    if not derivatives:
        return x
    dx, d2x = (K - 1) * A[K - 1], (K - 1) * (K - 2) * A[K - 1]
    for k in range(K - 2, 0, -1):
        dx = dx * t + k * A[k]
        if k >= 2:
            d2x = d2x * t + (k * (k - 1)) * A[k]
    return x, dx, d2x


def _continued(evaluate, xi, linear):
    """(f, f', f'') at xi from ``evaluate`` (the parameter -> three arrays (..., n)); where ``linear``, the tangent
    line at the nearer end of [0, 1] instead (f'' = 0): a facet's C1 continuation beyond a free end."""
    if not np.any(linear):  # no point on a continuation (the common case)
        return evaluate(xi)
    end = np.minimum(np.maximum(xi, 0.0), 1.0)  # (np.clip is several times slower on small arrays)
    f, df, d2f = evaluate(np.where(linear, end, xi))
    lin = np.asarray(linear)[..., None]
    return np.where(lin, f + (xi - end)[..., None] * df, f), df, np.where(lin, 0.0, d2f)


def facet_curve(A: np.ndarray, xi: np.ndarray, linear):
    """x_m, x_m', x_m'' (..., 2) at xi on the facet curves A (K, ..., 2) (:attr:`MasterCurve.coefficients`);
    where ``linear``, on the tangent line at the facet's nearer end (the continuation beyond a free end)."""
    return _continued(lambda t: _polynomial(A, t), xi, linear)


#: on a smooth facet (which can be wavy) a candidate's projection starts from the closest of these points
SEED_POINTS = np.linspace(0.0, 1.0, 9)
_SEED_POWERS = _powers(SEED_POINTS, 5)


def lagrange(xi):
    """Quadratic Lagrange basis on the nodes 0, 1/2, 1 and its first derivative, (..., 3) each."""
    L, dL, _ = _basis(xi, False)
    return L, dL


def facet_basis(xi, linear, smooth: bool = False):
    """Basis of a facet curve at xi and its first and second xi-derivatives, (..., K) each (read only):
    K = 3 quadratic Lagrange functions, or K = 5 on a smooth facet (``_QUARTIC``).

    Where ``linear`` the facet is continued beyond its nearer end by its tangent line at
    that end (C1; used beyond a free end).
    """
    return _continued(lambda t: _basis(t, smooth), np.asarray(xi, dtype=float), linear)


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
        """(K, S, 2) [R_i] each facet's curve in powers of its parameter, x_m(xi) = sum_k A_k xi^k: A_k of every
        facet (index [:, facets] for a set of facets)."""
        return np.ascontiguousarray(np.matmul(_BASES[self.smooth][:, :self.facets.shape[1]], self.facets)
                                    .transpose(1, 0, 2))

    def continued(self, seg: np.ndarray, xi: np.ndarray) -> np.ndarray:
        """Where xi lies beyond a free end of the surface (there the facet continues as a straight line)."""
        S = len(self.facets)
        return (self.free_start & (seg == 0) & (xi < 0)) | (self.free_end & (seg == S - 1) & (xi > 1))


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
    basis: tuple  #: (L, dL, d2L), (P, 3) each: the facet basis at xi
    escaped: bool = False  #: a point's closest facet lies beyond its candidate window (closest_points)

    @property
    def active(self) -> np.ndarray:
        """(P,) the points whose spring acts: penetrating (g < 0) and not beyond a free end (phi > 0)."""
        return (self.g < 0) & (self.phi > 0)


def search_range(curve: MasterCurve, seg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) bounds of xi searched on facets seg: [-INNER_REACH, 1 + INNER_REACH] on inner facets,
    as far as the fading continuation reaches beyond a free end."""
    reach = 1.0 + max(curve.end_rounding, 0.0)
    low = np.where(curve.free_start & (seg == 0), -reach, -INNER_REACH)
    high = np.where(curve.free_end & (seg == len(curve.facets) - 1), 1.0 + reach, 1.0 + INNER_REACH)
    return low, high


def at_search_limit(curve: MasterCurve, seg: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """Where a projection onto facets seg stopped at its search range's bound (the closest point lies farther on)."""
    low, high = search_range(curve, seg)
    return (xi <= low) | (xi >= high)


def project(curve: MasterCurve, x_s, A, seg, xi, iterations: int):
    """Newton's method for the closest point xi of x_s (..., 2) on the facet curves A (K, ..., 2) of facets seg
    (:attr:`MasterCurve.coefficients`).

    The search is bounded by :func:`search_range`."""
    low, high = search_range(curve, seg)
    for _ in range(iterations):
        x_m, tau, curv = facet_curve(A, xi, curve.continued(seg, xi))
        r = x_s - x_m
        l2 = _dot(tau, tau)
        hessian = l2 - _dot(r, curv)  # of 1/2 |x_s - x_m(xi)|^2
        # far from a curved facet the distance is not convex in xi: Gauss-Newton step there
        hessian = np.where(hessian > 0.1 * l2, hessian, l2)
        new = np.minimum(np.maximum(xi + _dot(r, tau) / hessian, low), high)
        converged = np.abs(new - xi).max(initial=0.0) < 1e-14
        xi = new
        if converged:
            break
    return xi


def end_factor(curve: MasterCurve, seg: np.ndarray, xi: np.ndarray):
    """Penalty factor phi(xi) and its xi-derivatives: 1 on the surface, fading beyond a free end.

    Beyond a free end (the rim corner) the end facet is continued for ``end_rounding``
    facet lengths rho with phi = (1 - r^2)^2, r = overshoot / rho, which rounds the
    corner: a point sliding off releases its spring force continuously instead of at once.
    """
    S = len(curve.facets)
    over = np.zeros_like(xi)
    side = np.zeros_like(xi)
    start = curve.free_start & (seg == 0) & (xi < 0)
    end = curve.free_end & (seg == S - 1) & (xi > 1)
    over[start], side[start] = -xi[start], -1.0
    over[end], side[end] = xi[end] - 1.0, 1.0
    rho = curve.end_rounding
    if rho <= 0:
        return (over <= END_TOLERANCE).astype(float), np.zeros_like(xi), np.zeros_like(xi)
    r = over / rho
    inside = r < 1
    phi = np.where(inside, (1 - r**2) ** 2, 0.0)
    dphi = np.where(inside, -4 * r * (1 - r**2) * side / rho, 0.0)
    d2phi = np.where(inside & (over > 0), (12 * r**2 - 4) / rho**2, 0.0)
    return phi, dphi, d2phi


def _select(curve: MasterCurve, x_s, cand, held):
    """Choose each point's facet among its candidates ``cand`` (P, C; None: every facet): (facet, xi, distance,
    window column).

    The closest chord and its two neighbours (and the held facet) are projected on with
    ``SELECTION_ITERATIONS`` Newton steps, from the chord's projection (on a smooth facet: from the closest
    of ``SEED_POINTS``); the closest one wins, subject to the hysteresis.
    """
    y, rows = curve.facets, np.arange(len(x_s))
    every = cand is None
    if every:  # its chord once per facet, broadcast over the points
        cand = np.arange(len(y))[None, :]
        x1, x2 = y[None, :, 0], y[None, :, 2]  # chords (1, S, 2)
    else:
        x1, x2 = y[cand, 0], y[cand, 2]  # chords (P, C, 2)
    t = x2 - x1
    chord_xi = _dot(x_s[:, None, :] - x1, t) / _dot(t, t)
    to_chord = x_s[:, None, :] - (x1 + np.clip(chord_xi, 0, 1)[..., None] * t)
    chord_dist = np.sqrt(_dot(to_chord, to_chord))
    nearest = np.argmin(chord_dist - 1e-12 * ((chord_xi >= 0) & (chord_xi <= 1)), axis=1)
    columns = [nearest - 1, nearest, nearest + 1]
    if held is not None:
        is_held = cand == held[:, None]
        columns.append(np.where(is_held.any(axis=1), np.argmax(is_held, axis=1), nearest))
    cols = np.clip(np.stack(columns, axis=1), 0, cand.shape[1] - 1)  # (P, K) columns of cand
    sub = cols if every else cand[rows[:, None], cols]
    A = curve.coefficients[:, sub]  # (K, P, 3 or 4, 2)
    if curve.smooth:  # a smooth facet can be wavy: start from its closest seed point
        offset = x_s[None, :, None, :] - np.tensordot(_SEED_POWERS, A, axes=(1, 0))  # (seeds, P, 3 or 4, 2)
        start = SEED_POINTS[np.argmin(_dot(offset, offset), axis=0)]
    else:
        start = np.clip(chord_xi[rows[:, None], cols], 0.0, 1.0)
    xi = project(curve, x_s[:, None, :], A, sub, start, SELECTION_ITERATIONS)
    offset = x_s[:, None, :] - _polynomial(A, np.clip(xi, 0.0, 1.0), derivatives=False)
    dist = np.sqrt(_dot(offset, offset))
    in_range = (xi >= 0) & (xi <= 1)
    best = np.argmin(dist - 1e-12 * in_range, axis=1)  # a tie at a vertex: prefer a facet that projects
    if held is not None:
        j = len(columns) - 1  # the held facet's column (the nearest chord's if not among the candidates)
        xi_held, dist_held = xi[:, j], dist[:, j]
        near_vertex = (xi_held >= -VERTEX_HYSTERESIS) & (xi_held <= 1 + VERTEX_HYSTERESIS)
        # in the overlap of two facets' continuations (a point inside a kink) no facet
        # contains the projection: keep the held one until another one does
        contained_elsewhere = (in_range & (dist < dist_held[:, None])).any(axis=1)
        in_kink = ((np.abs(xi_held - 0.5) <= 0.5 + KINK_HYSTERESIS) & ~contained_elsewhere
                   & ~at_search_limit(curve, sub[:, j], xi_held))
        best = np.where(is_held.any(axis=1) & (near_vertex | in_kink), j, best)
    return sub[rows, best], xi[rows, best], dist[rows, best], cols[rows, best]


def closest_points(points: np.ndarray, curve: MasterCurve, candidates: np.ndarray | None = None,
                   held: np.ndarray | None = None) -> ClosestPoints:
    """The closest points of ``points`` (P, 2) [R_i] on ``curve`` (module docstring).

    ``candidates``: (P, C) facets to search per point, a window of consecutive facets
    (default: all facets); ``held``: (P,) each point's facet at its previous evaluation
    (the hysteresis; None, and on a smooth curve: none).  With a window, ``escaped`` tells whether an
    active point's closest point lies beyond the window's outer facets, or any point's projection
    stopped at an outer facet's search limit.
    """
    S = len(curve.facets)
    held = None if curve.smooth else held  # across a smooth surface's vertices the normal does not jump
    seg, xi, dist, column = _select(curve, points, candidates, held)
    A = curve.coefficients[:, seg]
    xi = project(curve, points, A, seg, xi, PROJECTION_ITERATIONS)  # to roundoff on the chosen facet
    linear = curve.continued(seg, xi)
    x_m, tau, curv = facet_curve(A, xi, linear)  # x_m'': 0 on a continuation
    l2 = _dot(tau, tau)
    n = curve.sign[seg][:, None] * rot90(tau) / np.sqrt(l2)[:, None]
    g = _dot(points - x_m, n)
    phi, dphi, d2phi = end_factor(curve, seg, xi)
    escaped = False
    if candidates is not None:  # the closest facet may lie beyond the window: the step must be redone
        beyond = (((column == 0) & (xi < 0) & (seg > 0))
                  | ((column == candidates.shape[1] - 1) & (xi > 1) & (seg < S - 1)))
        escaped = bool(np.any(beyond & (((g < 0) & (phi > 0)) | at_search_limit(curve, seg, xi))))
    return ClosestPoints(seg=seg, xi=xi, g=g, n=n, tau=tau, l2=l2, curvature=curv,
                         kappa=_dot(n, curv), dist=dist, phi=phi, dphi=dphi, d2phi=d2phi,
                         basis=facet_basis(xi, linear, curve.smooth), escaped=escaped)
