"""The viscous medium's force and the inertia of the implicit residual as the mass matrix times the rates.

    int (c v + rho a) . du 2piR dA  =  M (c v + rho a),        M = int N . N 2piR dA      [Eqs. 2, 3]

holds exactly in the dofs: the rates v, a of implicit.py (Newmark, or backward Euler) are linear combinations
of u, u_n, v_n, a_n in the same space, and M has the Gauss rule of the form (``numerics.mass_points``). M is
assembled once. A residual adds one product M w, w = c v + rho a; a Jacobian adds (dw/du) M, w being linear
in u, from a copy of M in the Jacobian's own sparsity pattern (made again when newton.py rebuilds that
matrix), cheaper than these terms as an integral of the form (docs/numerical_method.md has the timings).

M's rows and columns at the Dirichlet dofs are zero: the axis condition is homogeneous, so u, u_n, v_n, a_n
and hence w vanish there, and the Jacobian's unit diagonal there is the form assembly's.
"""

from __future__ import annotations

from typing import Callable

import dolfinx.fem as fem
import dolfinx.fem.petsc
import ufl
from petsc4py import PETSc

from ..mechanics.forms import VirtualWork
from ..mechanics.state import MechanicsState


class MassTerms:
    """M (c v + rho a) in the residual and its derivative in the Jacobian (module docstring)."""

    def __init__(self, state: MechanicsState, forms: VirtualWork, bcs: list, c: float, rho: float,
                 rates: Callable):
        """``c`` [E_i^a t_i / R_i^2] the medium's viscosity (or the drag regularisation), ``rho`` the density
        [E_i^a t_i^2 / R_i^2] (0: no inertia), ``rates(u, u_n, v_n, a_n, dt)`` -> (v, a) (a None without
        inertia), linear in u."""
        self.state, self.forms, self.c, self.rho, self.rates = state, forms, c, rho, rates
        self.matrix = dolfinx.fem.petsc.assemble_matrix(
            fem.form(forms.mass(ufl.TrialFunction(state.V))), bcs=bcs, diag=0.0)  #: M [R_i^3]
        self.matrix.assemble()
        self._rates_vector = self.matrix.createVecRight()
        self._product = self.matrix.createVecLeft()
        self._left = self.matrix.createVecLeft()
        self._in_pattern: PETSc.Mat | None = None  #: M in the Jacobian's pattern (:meth:`new_pattern`)

    def _combined(self, v, a):
        return self.c * v + (self.rho * a if a is not None else 0.0)

    def coefficient(self) -> float:
        """dw/du = c dv/du + rho da/du at the current step dt [E_i^a / R_i^2]: the Jacobian's factor of M."""
        return float(self._combined(*self.rates(1.0, 0.0, 0.0, 0.0, float(self.forms.dt.value))))

    def add_residual(self, b: PETSc.Vec) -> None:
        """b += M w at the current u, w = c v + rho a [E_i^a / R_i] (this rank's rows; Dirichlet rows get 0)."""
        s = self.state
        w = self._combined(*self.rates(s.u.x.array, s.u_n.x.array, s.v_n.x.array, s.a_n.x.array,
                                       float(self.forms.dt.value)))
        self._rates_vector.setArray(w[: self._rates_vector.getLocalSize()])
        self.matrix.mult(self._rates_vector, self._product)
        b.axpy(1.0, self._product)

    def inner(self, x, y) -> float:
        """x . M y [R_i^3 times the units of x and y] of two local dof arrays (owned and ghosts; all ranks);
        the energy account's products (implicit.py)."""
        n = self._rates_vector.getLocalSize()
        self._rates_vector.setArray(y[:n])
        self._left.setArray(x[:n])
        self.matrix.mult(self._rates_vector, self._product)
        return self._left.dot(self._product)

    def new_pattern(self) -> None:
        """The Jacobian's matrix was replaced (newton.py): M is put into the new one's pattern at its next build."""
        if self._in_pattern is not None:
            self._in_pattern.destroy()
        self._in_pattern = None

    def add_jacobian(self, A: PETSc.Mat) -> None:
        """A += (dw/du) M into the Jacobian A, assembled (its pattern a superset of M's); collective."""
        if self._in_pattern is None:
            self._in_pattern = A.duplicate(copy=False)
            self._in_pattern.axpy(1.0, self.matrix, PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)
        A.axpy(self.coefficient(), self._in_pattern, PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
