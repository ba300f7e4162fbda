"""The smooth (C1) master surface: quartic facets whose end tangents their neighbours share (docs/model.md §8.5).

Facet s of a chain has its points P_s0, P_s1, P_s2 at xi = 0, 1/2, 1 (each a fixed
combination of its nodes, surface.py) and its quadratic's end tangents

    a_s = x'(0) = -3 P_s0 + 4 P_s1 - P_s2,      b_s = x'(1) = P_s0 - 4 P_s1 + 3 P_s2.

At the vertex between facets s-1 and s the smooth surface's tangent is their average,
scaled to each facet's parameter by the ratio of their rest speeds rho_s = |a_s| / |b_{s-1}|
(at rest):

    T_s(0) = (a_s + rho_s b_{s-1}) / 2,         T_{s-1}(1) = T_s(0) / rho_s,

so that both facets have one tangent direction there: the normal is continuous.  Facet s
is the quartic through its vertices with these end tangents,

    x(xi) = sum_j L_j(xi) P_sj + c0(xi) D_s0 + c1(xi) D_s1,   D_s0 = T_s(0) - a_s,  D_s1 = T_s(1) - b_s,

with c0, c1 vanishing at both ends and of mean zero over the facet (projection._QUARTIC):
a uniform pressure loads the nodes as it does on the facet itself.  (Corrections that
also vanish at xi = 1/2 do not have mean zero; with them the closed-zona patch test on
23/17 facets transmitted the pressure within 5.2 % instead of 0.6 %.)  The curve is the
facet's own quadratic wherever its neighbours' tangents agree with it, else it passes the
mid-point off by (D_s1 - D_s0) / 32; it is linear in the node positions, so the springs'
exact Jacobian (penalty.py) holds as on quadratic facets, with the master's nodes those of
facets s-1, s and s+1 (7 nodes).
At an end of the surface (free, or on the symmetry axis) and at a corner (rest tangents
more than ``CORNER_ANGLE`` apart: the opening rim's face) D = 0 there: the facet keeps
its quadratic's end tangent, and the corner stays a kink.
"""

from __future__ import annotations

import numpy as np

from .projection import lagrange

#: a vertex where the two facets' rest tangents differ by more than this [deg] stays a corner (a kink)
CORNER_ANGLE = 30.0

#: a = x'(0) and b = x'(1) of a quadratic facet from its points at xi = 0, 1/2, 1: [-3, 4, -1] and [1, -4, 3]
_START, _END = lagrange(np.array([0.0, 1.0]))[1]
#: the 7 master nodes of facet s: (s-1: vertex 0, mid), (s: vertex 0, mid, vertex 1), (s+1: mid, vertex 1);
#: for each facet's nodes (vertex 0, vertex 1, mid) in facets s-1, s, s+1 the master node they are
_SLOT = np.array([0, 2, 1, 2, 4, 3, 4, 6, 5])


def smooth_facets(nodes: np.ndarray, X: np.ndarray, B: np.ndarray):
    """The smooth surface of a chain of facets ordered along it (module docstring).

    ``nodes`` (S, 3) global nodes (vertex, vertex, edge), ``X`` (S, 3, 2) rest points at
    xi = 0, 1/2, 1 [R_i], ``B`` (S, 3, 3) their basis values.  Returns the master nodes
    (S, 7), the rest control vectors (S, 5, 2) [R_i] (P_s0, P_s1, P_s2, D_s0, D_s1) and their
    basis (S, 5, 7): control vector k of facet s = rest + sum_b basis[s, k, b] u(node b)."""
    S = len(nodes)
    prev, nxt = np.maximum(np.arange(S) - 1, 0), np.minimum(np.arange(S) + 1, S - 1)
    a_rest, b_rest = np.einsum("j,sjc->sc", _START, X), np.einsum("j,sjc->sc", _END, X)
    # joined[s]: facets s-1 and s share their vertex and meet at less than CORNER_ANGLE
    joined = np.zeros(S, dtype=bool)
    cos = np.einsum("sc,sc->s", a_rest[1:], b_rest[:-1]) / (
        np.linalg.norm(a_rest[1:], axis=1) * np.linalg.norm(b_rest[:-1], axis=1))
    joined[1:] = (nodes[1:, 0] == nodes[:-1, 1]) & (cos > np.cos(np.radians(CORNER_ANGLE)))
    rho = np.ones(S)
    rho[1:] = np.linalg.norm(a_rest[1:], axis=1) / np.linalg.norm(b_rest[:-1], axis=1)
    w0 = 0.5 * joined  # D_s0 = w0 (rho_s b_{s-1} - a_s)
    w1 = 0.5 * np.append(joined[1:], False)  # D_s1 = w1 (a_{s+1} / rho_{s+1} - b_s)
    rho_next = np.append(rho[1:], 1.0)

    def corrections(values_prev, values, values_next):  # (S, 3, n) per facet point -> D0, D1 (S, n)
        D0 = (w0 * rho)[:, None] * np.einsum("j,sjn->sn", _END, values_prev) \
            - w0[:, None] * np.einsum("j,sjn->sn", _START, values)
        D1 = (w1 / rho_next)[:, None] * np.einsum("j,sjn->sn", _START, values_next) \
            - w1[:, None] * np.einsum("j,sjn->sn", _END, values)
        return D0, D1

    D0_X, D1_X = corrections(X[prev], X, X[nxt])
    control_X = np.concatenate([X, D0_X[:, None], D1_X[:, None]], axis=1)
    zero = np.zeros_like(B)
    # the basis over the 9 nodes of facets s-1, s, s+1, then summed onto the 7 distinct ones
    wide = np.concatenate([np.concatenate([zero, B, zero], axis=2),
                           np.stack(corrections(np.concatenate([B[prev], zero, zero], axis=2),
                                                np.concatenate([zero, B, zero], axis=2),
                                                np.concatenate([zero, zero, B[nxt]], axis=2)), axis=1)], axis=1)
    basis = np.zeros((S, 5, 7))
    np.add.at(basis, (slice(None), slice(None), _SLOT), wide)
    master = np.stack([nodes[prev, 0], nodes[prev, 2], nodes[:, 0], nodes[:, 2], nodes[:, 1],
                       nodes[nxt, 2], nodes[nxt, 1]], axis=1)
    return master, control_X, basis
