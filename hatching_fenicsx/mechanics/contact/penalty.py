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
"""

from __future__ import annotations

import math

import numpy as np

from .projection import ClosestPoints
from .surface import Surface


def slave_weights(s: Surface, x: np.ndarray, u_nodes: np.ndarray, pts: np.ndarray, current_area: bool):
    """Area weights [R_i^2] of slave points ``pts`` (current positions ``x``) and their derivative
    w.r.t. the slave's 6 dofs (None for the reference area).

    Reference: w = w_q 2 pi R |dX/dxi| (constant).  Current [Eq. 4]: w = w_q 2 pi r |t|,
    t = dx/dxi = sum_a N_a' x_a, so dw/dx_a = w_q 2 pi (N_a |t| e_r + r N_a' t/|t|).
    """
    if not current_area:
        return s.weights[pts], None
    t = s.points_dX[pts] + np.matmul(s.point_dbasis[pts][:, None, :], u_nodes[s.point_rows[pts]])[:, 0]
    speed = np.sqrt(t[:, 0] ** 2 + t[:, 1] ** 2)
    scale = 2 * math.pi * s.rule_weights[pts]
    dw = (scale[:, None, None] * (s.point_basis[pts][:, :, None] * (speed[:, None] * [1.0, 0.0])[:, None, :]
                                  + (x[:, 0] / speed)[:, None, None] * s.point_dbasis[pts][:, :, None]
                                  * t[:, None, :])).reshape(len(pts), 6)
    return scale * x[:, 0] * speed, dw


def xi_hessian(N, M, dM, d2M, n, tau, curvature, g, mm, dxi):
    """Second derivative of the projection xi w.r.t. the D dofs, (A, D, D); used beyond a free end only,
    where the facet's continuation is straight (no third derivative of x_m).

    From f(xi, q) = (x_s - x_m(xi)) . x_m'(xi) = 0, with D = dx_s - dx_m, T = dx_m',
    T2 = dx_m'' (per dof, 2-vectors), f_xi = -m, f_xixi = -3 tau . x_m'':
        d2xi = (f_qq + f_qxi dxi^T + dxi f_qxi^T + f_xixi dxi dxi^T) / m,
        f_qq = D T^T + T D^T,  f_qxi = D . x_m'' - 2 T . tau + g T2 . n.
    """
    A = len(N)
    eye = np.eye(2)

    def per_dof(slave_w, master_w):  # (A, 3 + n) node weights -> (A, D, 2) dof vectors
        w = np.concatenate([slave_w, master_w], axis=1)
        return (w[:, :, None, None] * eye[None, None]).reshape(A, 2 * w.shape[1], 2)

    zero = np.zeros_like(N)
    D, T, T2 = per_dof(N, -M), per_dof(zero, dM), per_dof(zero, d2M)
    f_qq = np.einsum("aic,ajc->aij", D, T)
    f_qq = f_qq + f_qq.transpose(0, 2, 1)
    f_qxi = (np.einsum("aic,ac->ai", D, curvature) - 2 * np.einsum("aic,ac->ai", T, tau)
             + g[:, None] * np.einsum("aic,ac->ai", T2, n))
    f_xixi = -3 * np.einsum("ac,ac->a", tau, curvature)
    outer = np.einsum("ai,aj->aij", f_qxi, dxi)
    return (f_qq + outer + outer.transpose(0, 2, 1)
            + f_xixi[:, None, None] * np.einsum("ai,aj->aij", dxi, dxi)) / mm[:, None, None]


def point_terms(s: Surface, m: Surface, cp: ClosestPoints, x_s: np.ndarray, points: np.ndarray, u_nodes,
                k: float, current_area: bool, coupling: bool, want_matrix: bool):
    """(nodes (A, 3 + n), residual (A, D), Jacobian (A, D, D) or None) of the active points of a pass.

    ``cp``: the closest points of the slave points ``points`` (current positions ``x_s``)
    of ``s`` on the master ``m``; k = K/delta_n x w_pass [E_i^a / R_i]; ``coupling`` False
    drops the blocks that couple the two bodies (for comparison only).  Module docstring.
    """
    act = np.flatnonzero(cp.active)
    g = cp.g[act]
    pts, seg = points[act], cp.seg[act]
    area, darea = slave_weights(s, x_s[act], u_nodes, pts, current_area)
    kw = k * area
    nodes = np.concatenate([s.point_nodes[pts], m.master_nodes[seg]], axis=1)  # (A, 3 + n)
    L, dL, d2L = (B[act] for B in cp.basis)
    B = m.master_basis[seg]
    M, dM = np.matmul(L[:, None, :], B)[:, 0], np.matmul(dL[:, None, :], B)[:, 0]
    N = s.point_basis[pts]

    def dof_vector(slave_w, master_w, vec):  # (A, 3 + n nodes, 2) -> (A, 6 + 2 n)
        w = np.concatenate([slave_w, master_w], axis=1)
        return (w[:, :, None] * vec[:, None, :]).reshape(len(act), 2 * w.shape[1])

    n, tau = cp.n[act], cp.tau[act]
    c, a, b = dof_vector(N, -M, n), dof_vector(N, -M, tau), dof_vector(np.zeros_like(N), dM, n)
    mm = cp.l2[act] - g * cp.kappa[act]
    dxi = (a + g[:, None] * b) / mm[:, None]  # d xi / d dofs
    grad = (cp.phi[act] * g)[:, None] * c + (0.5 * g**2 * cp.dphi[act])[:, None] * dxi  # grad(1/2 phi(xi) g^2)
    residual = kw[:, None] * grad
    if not want_matrix:
        return nodes, residual, None
    K = _stiffness(cp, act, kw, c, a, b, dxi, mm)
    fading = np.flatnonzero(cp.dphi[act] != 0)
    if len(fading):  # beyond the rim corner phi depends on xi: add 1/2 k g^2 phi' d2xi
        f = fading
        K[f] += (0.5 * kw[f] * g[f] ** 2 * cp.dphi[act][f])[:, None, None] * xi_hessian(
            N[f], M[f], dM[f], np.matmul(d2L[f][:, None, :], B[f])[:, 0],
            n[f], tau[f], cp.curvature[act][f], g[f], mm[f], dxi[f])
    if darea is not None:  # the current area moves with the slave's nodes
        K[:, :, :6] += k * grad[:, :, None] * darea[:, None, :]
    if not coupling:  # drop the blocks that couple the two bodies
        K[:, :6, 6:] = 0.0
        K[:, 6:, :6] = 0.0
    return nodes, residual, K


def _stiffness(cp: ClosestPoints, act, kw, c, a, b, dxi, mm):
    """k w Hess(1/2 phi(xi) g^2) without the phi' d2xi term (added beyond a free end), (A, D, D):

        k w phi (c c^T + g Hess g) + k w g phi' (c dxi^T + dxi c^T) + 1/2 k w g^2 phi'' dxi dxi^T,

    a sum of outer products of the dof vectors U = (c, a, b, dxi), evaluated as U W U^T with W (A, 4, 4)."""
    g, l2, kappa = cp.g[act], cp.l2[act], cp.kappa[act]
    phi, dphi, d2phi = cp.phi[act], cp.dphi[act], cp.d2phi[act]
    W = np.zeros((len(act), 4, 4))
    W[:, 0, 0] = kw * phi
    W[:, 1, 1] = -kw * phi * g * kappa / (l2 * mm)  # g Hess g = -g kappa/(l^2 m) a a^T - g (a b^T + b a^T)/m
    W[:, 1, 2] = W[:, 2, 1] = -kw * phi * g / mm  # ... - g^2/m b b^T
    W[:, 2, 2] = -kw * phi * g**2 / mm
    W[:, 0, 3] = W[:, 3, 0] = kw * g * dphi
    W[:, 3, 3] = 0.5 * kw * g**2 * d2phi
    U = np.stack([c, a, b, dxi], axis=2)  # (A, D, 4)
    return np.matmul(np.matmul(U, W), U.transpose(0, 2, 1))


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
