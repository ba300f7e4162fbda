"""Newton on (u, p) for a step whose cavity volume obeys a law (``loading.mode`` "volume" or "influx").

Unknowns: the displacement u and the cavity pressure p (one global scalar).  Equations:

    R(u, p) = R_0(u) + p g(u) = 0            virtual work [Eq. 2]; g: the follower load per unit pressure
    C(u, p) = V(u)/V0 - v_target + c p = 0    the cavity's volume law

* volume: v_target = V(t_{n+1})/V0, c = 0 (p is the Lagrange multiplier of V(u) = V(t))
* influx: backward Euler of dV/dt = Q - L p: v_target = V_n/V0 + dt Q, c = dt L

Newton's consistent linearisation is the bordered system

    [ K    g ] [du]     [R]        K = dR/du at fixed p (with the load stiffness of the follower pressure)
    [ G^T  c ] [dp] = - [C]        G = dV/du / V0, the exact derivative of the discrete volume

solved by block elimination on the scalar (its Schur complement): one LU of K, two back-substitutions,

    K a = -R,   K b = -g,   dp = -(C + G.a) / (G.b + c),   du = a + dp b.

With a lag > 1 (``numerics.jacobian_lag``) the matrix, g, G, b and the LU are rebuilt at every lag-th iteration
only (the first included); in between, one back-substitution K a = -R with the kept ones (modified Newton, as
newton.py's Jacobian callback does for SNES).

Convergence by the SNES's rule (newton.py's StoppingRule: same tolerances and reason names) on the residual
norm sqrt(|R|^2 + (w C)^2), w = |g| / |G.b + c| fixed at the step's first iterate (w C is the load of the
pressure change that closes the constraint), the update's displacement part, and |C| <= ``VOLUME_TOLERANCE``.
"""

from __future__ import annotations

import math
from typing import Callable

import dolfinx.fem
import dolfinx.fem.petsc
from petsc4py import PETSc

from .cavity_terms import CavityTerms
from .newton import NewtonSolver, StoppingRule

#: the volume law must hold to this (|C|, in units of V0) for a step to converge
VOLUME_TOLERANCE = 1e-10


class BorderedNewton:
    """The Newton loop above on a NewtonSolver's residual, Jacobian and linear solver (the implicit scheme's)."""

    def __init__(self, newton: NewtonSolver, cavity: CavityTerms, pressure: dolfinx.fem.Constant,
                 trial_volume_ratio: Callable[[], float], V0: float):
        """``newton``: owns u, the residual R(u, p), the Jacobian K and its LU; ``cavity``: g(u) and dV/du;
        ``pressure``: the constant p of the forms [E_i^a]; ``trial_volume_ratio()``: V(u)/V0 of the current u;
        ``V0``: the reference cavity volume [R_i^3]."""
        self.newton, self.cavity, self.pressure, self.trial_volume_ratio, self.V0 = \
            newton, cavity, pressure, trial_volume_ratio, V0
        x = newton.x
        self.g, self.G, self.a, self.b = (x.duplicate() for _ in range(4))  # ghosted, as x
        self.ksp = newton.ksp

    def solve(self, v_target: float, c: float, p: float, lag: int) -> tuple[str, int, list[float], float]:
        """Newton from the current u and pressure p [E_i^a], the Jacobian rebuilt at every ``lag``-th iteration:
        (reason, iterations, residual norms, p)."""
        x, R, timings = self.newton.x, self.newton.b, self.newton.timings
        dolfinx.fem.petsc.assign(self.newton.u, x)
        rule = StoppingRule.of(self.newton.snes, self.newton.update_tolerance)
        residuals, step_norm, step_max, weight = [], math.inf, math.inf, 0.0
        it = 0
        while True:
            self.pressure.value = p
            self.newton.assemble_residual(x, R)
            force, C = R.norm(), self.trial_volume_ratio() - v_target + c * p
            norm = math.hypot(force, weight * C)
            if not (math.isfinite(norm) and math.isfinite(C)):
                return "DIVERGED_FNORM_NAN", it, residuals + [norm], p
            if it > 0:
                residuals.append(norm)
                reason = rule.reason(it, residuals[0], norm, step_max, step_norm, x.norm())
                if reason is not None and (reason.startswith("DIVERGED") or abs(C) <= VOLUME_TOLERANCE):
                    return reason, it, residuals, p
                if it == rule.max_it:
                    return "DIVERGED_MAX_IT", it, residuals, p
            rebuild = it % lag == 0  # else the chord (modified Newton): K, g, G and b of the last rebuild
            if rebuild:
                A = self.newton.assemble_jacobian(x)
                with timings("assemble jacobian"):
                    self.cavity.load(self.g)
                    self.cavity.volume_derivative(self.G)
                    self.G.scale(1.0 / self.V0)
            with timings("linear solves"):
                if rebuild:
                    self.ksp.setOperators(A, A)
                    self.g.scale(-1.0)
                    self.ksp.solve(self.g, self.b)
                R.scale(-1.0)
                self.ksp.solve(R, self.a)
            if self.ksp.getConvergedReason() < 0:
                return "DIVERGED_LINEAR_SOLVE", it, residuals, p
            if rebuild:
                schur = self.G.dot(self.b) + c
            if it == 0:  # the constraint's force scale: the load of the pressure that would close it
                weight = self.g.norm() / abs(schur)
                residuals.append(math.hypot(force, weight * C))
            dp = -(C + self.G.dot(self.a)) / schur
            self.a.axpy(dp, self.b)  # du
            x.axpy(1.0, self.a)
            p += dp
            step_norm, step_max = self.a.norm(), self.a.norm(PETSc.NormType.NORM_INFINITY)
            it += 1
