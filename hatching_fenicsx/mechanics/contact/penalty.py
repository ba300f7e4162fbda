"""The penalty springs' residual and exact Jacobian per slave point, in terms of the point's D dofs [Eqs. 4-5].

Traction on the slave T = -(K/delta_n) g n for g <= 0, 0 otherwise; its virtual work
per pass is w_pass int T . d[u] dS over the slave's current interface
(``contact.area = "current"``: dS = 2 pi r |dx/dxi| dxi, as the publication writes it)
or its reference interface (``"reference"``: 2 pi R |dX/dxi| dxi, which makes the
springs the gradient of the energy w_pass int 1/2 (K/delta_n) <-g>^2 phi dS).

The D = 6 + 2 n dofs of a point: its facet's 3 nodes (basis N_a) x 2 components, then
the master facet's n nodes (basis M_b(xi)) x 2: n = 3, or 7 on a smooth surface (the
facet's and its neighbours', smooth.py).  The formulas hold for any master curve linear
in its nodes' positions.  With tau = x_m', l^2 = tau.tau,
kappa = n.x_m'', m = l^2 - g kappa and the dof vectors
    c = (N n, -M n),  a = (N tau, -M tau),  b = (0, M' n):
    grad g = c,   d xi = (a + g b)/m,
    Hess g = -kappa/(l^2 m) a a^T - (a b^T + b a^T)/m - g/m b b^T.
Per point the residual is k w G, G = grad(1/2 phi g^2), k = K/delta_n x w_pass, w the
area weight; the Jacobian k w Hess(1/2 phi g^2) + k G (dw/dq)^T.  The exact Jacobian
(the normal and the projection move with the master's nodes) couples the shells and
keeps Newton quadratic while they slide; with the current area it is unsymmetric.

The per-point arithmetic (the area weights too) runs in C (penalty.c, whose header comment
adds the projection's second derivative used beyond a free end; compiled with cffi on first
use and cached: :mod:`hatching_fenicsx.compiled`); this module gathers each point's data.
"""

from __future__ import annotations

import math
from functools import cache
from pathlib import Path

import numpy as np

from ...compiled import load, pointer
from .projection import ClosestPoints
from .surface import Surface


@cache
def _compiled():
    """(ffi, lib) of penalty.c, compiled on first use (hatching_fenicsx.compiled)."""
    module = load(Path(__file__).with_name("penalty.c"))
    return module.ffi, module.lib


def slave_weights(s: Surface, x: np.ndarray, u_nodes: np.ndarray, pts: np.ndarray, current_area: bool):
    """Area weights [R_i^2] of slave points ``pts`` (current positions ``x``) and their derivative [R_i]
    w.r.t. the slave's 6 dofs (None for the reference area).

    Reference: w = w_q 2 pi R |dX/dxi| (constant).  Current [Eq. 4]: w = w_q 2 pi r |t|,
    t = dx/dxi = sum_a N_a' x_a, so dw/dx_a = w_q 2 pi (N_a |t| e_r + r N_a' t/|t|) (penalty.c).
    """
    if not current_area:
        return s.weights[pts], None
    ffi, lib = _compiled()
    A = len(pts)
    w, dw = np.empty(A), np.empty((A, 6))
    lib.slave_area(A, pointer(ffi, pts, integer=True), pointer(ffi, 2 * math.pi * s.rule_weights),
                   pointer(ffi, np.asarray(x)[:, 0]), pointer(ffi, s.points_dX), pointer(ffi, s.point_basis),
                   pointer(ffi, s.point_dbasis), pointer(ffi, s.point_rows, integer=True), pointer(ffi, u_nodes),
                   pointer(ffi, w, writable=True), pointer(ffi, dw, writable=True))
    return w, dw


def point_terms(s: Surface, m: Surface, cp: ClosestPoints, x_s: np.ndarray, points: np.ndarray, u_nodes,
                k: float, current_area: bool, coupling: bool, want_matrix: bool):
    """(nodes (A, 3 + n), residual (A, D) [E_i^a R_i^2], Jacobian (A, D, D) [E_i^a R_i] or None) of the active
    points of a pass (the arithmetic in penalty.c).

    ``cp``: the closest points of the slave points ``points`` (current positions ``x_s``)
    of ``s`` on the master ``m``; k = K/delta_n x w_pass [E_i^a / R_i]; ``coupling`` False
    drops the blocks that couple the two bodies (for comparison only).  Module docstring.
    """
    act = np.flatnonzero(cp.active)
    pts = points[act]
    area, darea = slave_weights(s, x_s[act], u_nodes, pts, current_area)
    nodes = np.concatenate([s.point_nodes[pts], m.master_nodes[cp.seg[act]]], axis=1)  # (A, 3 + n)
    _, KB, n_master = m.master_basis.shape
    A, D = len(act), 6 + 2 * n_master
    ffi, lib = _compiled()
    L, dL, d2L = cp.basis
    integers = {"closest": act, "seg": cp.seg, "point": pts}
    reals = {"L": L, "dL": dL, "d2L": d2L, "n": cp.n, "tau": cp.tau, "curvature": cp.curvature, "g": cp.g,
             "l2": cp.l2, "kappa": cp.kappa, "phi": cp.phi, "dphi": cp.dphi, "d2phi": cp.d2phi, "B": m.master_basis,
             "N": s.point_basis, "w": area, "dw": darea}  # dw None: the reference area
    fields = {**{name: pointer(ffi, a, integer=True) for name, a in integers.items()},
              **{name: pointer(ffi, a) for name, a in reals.items()}}  # alive through the call
    residual = np.empty((A, D))
    jacobian = np.empty((A, D, D)) if want_matrix else None
    status = lib.spring_terms(A, KB, n_master, ffi.new("springs_t *", fields), k, bool(coupling),
                              pointer(ffi, residual, writable=True), pointer(ffi, jacobian, writable=True))
    if status:
        raise ValueError(f"master facets of {KB} curve points and {n_master} nodes: at most 5 and 7 expected")
    return nodes, residual, jacobian


def normal_stiffness_rows(s: Surface, m: Surface, cp: ClosestPoints, x_s: np.ndarray, points: np.ndarray, u_nodes,
                          k: float, current_area: bool) -> tuple[np.ndarray, np.ndarray]:
    """(nodes (P, 3 + n), row sums (P, D)) of |k w c c^T|, the springs' normal stiffness, of every point as if it
    were in contact [E_i^a R_i]: sum_j |k w c_i c_j| = k w |c_i| sum_j |c_j|, c = (N n, -M n).

    Summed over the points sharing a dof it bounds the Gershgorin row sums of the springs' Jacobian near
    contact (where g k Hess g, the phi terms and the area's derivative are small against it).
    """
    area, _ = slave_weights(s, x_s, u_nodes, points, current_area)
    M = np.einsum("aj,ajb->ab", cp.basis[0], m.master_basis[cp.seg])
    c = np.abs((np.concatenate([s.point_basis[points], -M], axis=1)[:, :, None] * cp.n[:, None, :])
               .reshape(len(points), 2 * (3 + M.shape[1])))
    nodes = np.concatenate([s.point_nodes[points], m.master_nodes[cp.seg]], axis=1)
    return nodes, (k * area)[:, None] * c * c.sum(axis=1)[:, None]
