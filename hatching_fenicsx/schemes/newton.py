"""Newton's method (PETSc SNES, dolfinx's NonlinearProblem) on a residual form plus named contributions.

The solver owns its callbacks, its Jacobian matrix and its status.  The residual and
Jacobian at u are

    b = assemble(F(u)) + M w(u) + sum_c c.add_residual,      A = (dw/du) M + sum_c c.add_jacobian + assemble(dF/du)

over the contributions c (e.g. contact springs, which are not forms), with M w the medium's
force and the inertia as a constant matrix times the rates (mass_terms.py; optional), and the
Dirichlet conditions applied by the form assembly (rows and columns of M and of the
contributions at Dirichlet dofs are left out by them).  The conditions are homogeneous (u_r = 0 on the
axis) and every iterate meets them exactly (the predictor and the Newton updates are 0 there), so the
residual skips the lifting b -= A (g - x), which is then 0 (it would run the Jacobian's kernel on every cell
at the axis); an iterate that does not meet them, or a condition of another value, is lifted as dolfinx
does.  The forms are compiled with
``JIT_OPTIONS``.  The matrix has the form's
sparsity pattern; a contribution that couples other node pairs says so through
:meth:`NewtonSolver.couple`, and the solver rebuilds its matrix only when they do not fit its
pattern (then with the contribution's reserve, so that the new one lasts): a kept matrix keeps
the LU's symbolic factorisation.

The iteration stops (:class:`StoppingRule`, SNES's convergence test and the bordered loop's) on PETSc's
default tests, except that the residual's relative drop (``rtol``) counts only once the last update's
largest component is below ``numerics.newton_update_fraction`` x ``numerics.error_tolerance`` [R_i]: the
Newton error is then a small fraction of the local time-discretisation error the step controller allows,
and a residual that has fallen but still moves the solution (a contact point switching state) does not end
the step.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Callable, Protocol

import dolfinx.fem.petsc
import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

from ..mechanics.contact.pattern import contains, form_pairs, jacobian_matrix, owned_pair_keys
from ..timing import Timings
from . import solver_options
from .mass_terms import MassTerms

log = logging.getLogger(__name__)

#: C compiler flags of the residual and Jacobian kernels: -march=native (vector instructions and FMA) makes
#: the Jacobian's kernel, the stress update differentiated by UFL, about 20 % faster (docs/numerical_method.md)
JIT_OPTIONS = {"cffi_extra_compile_args": ["-O2", "-march=native", "-g0"]}

SNES_REASONS = {getattr(PETSc.SNES.ConvergedReason, k): k for k in dir(PETSc.SNES.ConvergedReason)
                if not k.startswith("_") and isinstance(getattr(PETSc.SNES.ConvergedReason, k), int)}


@dataclass(frozen=True)
class StoppingRule:
    """When Newton has converged or failed (module docstring): PETSc's SNESConvergedDefault with the update
    condition on ``rtol``.  Residual norms are 2-norms; ``update_tolerance`` bounds the last update's largest
    component [R_i]."""
    rtol: float
    atol: float
    stol: float
    divtol: float  #: a residual above divtol times the first one diverges (PETSc's -snes_divergence_tolerance)
    max_it: int
    update_tolerance: float

    @classmethod
    def of(cls, snes: PETSc.SNES, update_tolerance: float) -> "StoppingRule":
        """The rule with the SNES's current tolerances (numerics, petsc.* options, or set directly)."""
        rtol, atol, stol, max_it = snes.getTolerances()
        return cls(rtol, atol, stol, snes.getDivergenceTolerance(), max_it, update_tolerance)

    def reason(self, it: int, first: float, residual: float, update_max: float, update_norm: float,
               solution_norm: float) -> str | None:
        """The SNES reason name after iteration ``it`` (0: the initial guess, never converged), or None to go on:
        ``first`` and ``residual`` the residual norms at the initial guess and now, the last update's largest
        component and norm, and the solution's norm."""
        if not math.isfinite(residual):
            return "DIVERGED_FNORM_NAN"
        if it == 0:
            return None
        if residual < self.atol:
            return "CONVERGED_FNORM_ABS"
        if residual <= self.rtol * first and update_max <= self.update_tolerance:
            return "CONVERGED_FNORM_RELATIVE"
        if update_norm < self.stol * solution_norm:
            return "CONVERGED_SNORM_RELATIVE"
        if self.divtol > 0 and residual > self.divtol * first:
            return "DIVERGED_DTOL"
        if it >= self.max_it:
            return "DIVERGED_MAX_IT"
        return None


def _values(value) -> np.ndarray:
    """The values of a Dirichlet condition's g (a Function's dof values or a Constant's value)."""
    return value.x.array if hasattr(value, "x") else np.asarray(value.value)


class Contribution(Protocol):
    """Terms of the residual and Jacobian that are not forms (added on this rank's rows)."""

    def add_residual(self, b: PETSc.Vec, bcs) -> None:
        """Add to the residual vector b (before its ghost update, Dirichlet rows left alone)."""

    def add_jacobian(self, A: PETSc.Mat, bcs) -> None:
        """Add to the Jacobian A (ADD_VALUES, before the form's assembly; Dirichlet rows/columns left out)."""


class NewtonSolver:
    """Newton (SNES) on F(u) = 0 with contributions (module docstring); options from the run's parameters."""

    def __init__(self, residual: ufl.Form, u: dolfinx.fem.Function, bcs: list, params,
                 timings: Timings | None = None, mass_terms: MassTerms | None = None):
        self.u, self.bcs = u, bcs
        self.mass_terms = mass_terms  #: M w(u), added to the form's residual and Jacobian (None: none)
        self.timings = timings if timings is not None else Timings()
        self._options = solver_options.solver_options(params)
        self._problem = dolfinx.fem.petsc.NonlinearProblem(
            residual, u, bcs=bcs, J=ufl.derivative(residual, u),
            petsc_options_prefix=solver_options.PREFIX, petsc_options=self._options, jit_options=JIT_OPTIONS)
        self.snes = self._problem.solver  #: the PETSc SNES (its tolerances may be set directly)
        self.snes.setConvergenceHistory(reset=True)
        self.snes.setFunction(self._residual_callback, self._problem.b)
        n = params.numerics
        #: the largest component a Newton update may have for the step to converge on rtol [R_i]
        self.update_tolerance = n.newton_update_fraction * n.error_tolerance
        self.rule = StoppingRule.of(self.snes, self.update_tolerance)  #: renewed from the SNES at every solve
        #: this rank's owned (unrolled) dofs of the Dirichlet conditions, where an iterate must be 0 to skip the
        #: lifting; it is skipped only while every condition's value is 0 (it is lifted as dolfinx does otherwise)
        self._bc_dofs = np.concatenate([bc.dof_indices()[0][: bc.dof_indices()[1]] for bc in bcs] +
                                       [np.zeros(0, dtype=np.int32)])
        self._homogeneous = all(not np.any(_values(bc.g)) for bc in bcs)
        self._first_residual = math.nan
        self.snes.setConvergenceTest(self._convergence_test)
        self.contributions: list[tuple[str, Contribution]] = []  #: (name, contribution), added in this order
        self.matrix: PETSc.Mat | None = None  #: the Jacobian matrix (replaced when coupled pairs fall outside its pattern)
        self._form_keys = None  #: keys of the form's node pairs (this rank's rows; pattern.py), at the first couple
        self._pattern_keys = None  #: ... and of the matrix's
        self._coupled_keys = None  #: ... of the pairs the matrix couples beyond the form's (None: the form's matrix)
        self.pattern_rebuilds = 0  #: how often :meth:`couple` built a new matrix
        self._lag = 1  #: the Jacobian is rebuilt at every _lag-th iteration of a solve (set by :meth:`solve`)
        self._install(self._problem.A)

    @property
    def x(self) -> PETSc.Vec:
        """The solver's work vector of the unknowns."""
        return self._problem.x

    @property
    def b(self) -> PETSc.Vec:
        """The solver's residual vector."""
        return self._problem.b

    @property
    def ksp(self) -> PETSc.KSP:
        """The linear solver of the Newton updates."""
        return self.snes.getKSP()

    def add_contribution(self, name: str, contribution: Contribution) -> None:
        """Add ``contribution`` to every residual and Jacobian (timed as "<name> residual/jacobian")."""
        self.contributions.append((name, contribution))

    def couple(self, pairs: np.ndarray, reserve: Callable[[], np.ndarray] | None = None) -> bool:
        """Make the matrix's pattern hold the form's plus the global node ``pairs`` (K, 2); collective.

        The matrix is kept while its pattern already holds them on every rank: the same Mat with
        the same nonzero state, so PETSc's LU redoes only the numeric factorisation (MUMPS's
        analysis, the symbolic part, is reused).  Otherwise it is rebuilt from ``reserve()``
        (default: ``pairs``), a superset that makes the new pattern last for more steps.
        Returns whether the matrix was rebuilt."""
        index_map = self.u.function_space.dofmap.index_map
        if self._form_keys is None:
            self._form_keys = self._pattern_keys = form_pairs(self._problem.J)
        keys = owned_pair_keys(pairs, index_map)
        if index_map.comm.allreduce(contains(self._pattern_keys, keys), MPI.LAND):
            return False
        if reserve is not None:
            keys = np.union1d(keys, owned_pair_keys(reserve(), index_map))
        self._build(keys)
        self.pattern_rebuilds += 1
        log.debug("Jacobian pattern rebuilt: %d coupled node pairs", len(keys))
        return True

    def coupled_keys(self) -> np.ndarray | None:
        """Keys (pattern.py; this rank's rows) of the node pairs the matrix couples beyond the form's, or None
        while the matrix is the form's own: with :meth:`restore_pattern` the same matrix is made again."""
        return self._coupled_keys

    def restore_pattern(self, keys: np.ndarray | None) -> None:
        """Make the matrix :meth:`coupled_keys` described (None: the form's own); collective.  A resumed run
        then factorises what the uninterrupted one did: another pattern (explicit zeros) changes MUMPS's
        ordering, and with it the roundoff."""
        if keys is None:
            return
        if self._form_keys is None:
            self._form_keys = form_pairs(self._problem.J)
        self._build(np.asarray(keys, dtype=np.int64))

    def _build(self, keys: np.ndarray) -> None:
        """Replace the matrix by one of the form's pattern plus the node pairs ``keys``; collective."""
        index_map = self.u.function_space.dofmap.index_map
        self._coupled_keys = keys
        self._pattern_keys = np.union1d(self._form_keys, keys)
        A = jacobian_matrix(self._form_keys, keys, index_map, self._problem.A.getLGMap(),
                            self._problem.A.getOptionsPrefix())
        old = self.matrix
        self._install(A)
        if old is not None and old is not self._problem.A:
            old.destroy()

    def _install(self, A: PETSc.Mat) -> None:
        self.matrix = A
        if self.mass_terms is not None:
            self.mass_terms.new_pattern()
        self.snes.setJacobian(self._jacobian_callback, A, None)

    def _convergence_test(self, snes, it, norms):
        solution_norm, update_norm, residual = norms
        if it == 0:
            self._first_residual = residual
        update_max = snes.getSolutionUpdate().norm(PETSc.NormType.NORM_INFINITY) if it > 0 else math.inf
        name = self.rule.reason(it, self._first_residual, residual, update_max, update_norm, solution_norm)
        return PETSc.SNES.ConvergedReason.ITERATING if name is None else getattr(PETSc.SNES.ConvergedReason, name)

    def _residual_callback(self, snes, x, b):
        self.assemble_residual(x, b)

    def _jacobian_callback(self, snes, x, A, P):
        if snes.getIterationNumber() % self._lag == 0:  # else A is untouched: the PC keeps its LU (the chord)
            self.assemble_jacobian(x, A)

    def assemble_residual(self, x: PETSc.Vec, b: PETSc.Vec) -> None:
        """The residual at the unknowns x into b (u is set from x)."""
        with self.timings("assemble residual"):
            if self._meets_conditions(x):
                x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
                dolfinx.fem.petsc.assign(x, self.u)
                with b.localForm() as local:
                    local.set(0.0)
                dolfinx.fem.petsc.assemble_vector(b, self._problem.F)
                b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
                dolfinx.fem.petsc.set_bc(b, self.bcs, x0=x, alpha=-1.0)
                b.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
            else:
                dolfinx.fem.petsc.assemble_residual(self.snes, x, b, self.u, self._problem.F, self._problem.J,
                                                    self.bcs)
            if self.mass_terms is not None:
                self.mass_terms.add_residual(b)
        for name, contribution in self.contributions:
            with self.timings(f"{name} residual"):
                contribution.add_residual(b, self.bcs)

    def _meets_conditions(self, x: PETSc.Vec) -> bool:
        """Whether the conditions are homogeneous and the unknowns x are 0 at every Dirichlet dof, on every rank
        (then the lifting is 0)."""
        meets = self._homogeneous and not np.any(x.array_r[self._bc_dofs])
        comm = self.u.function_space.mesh.comm
        return meets if comm.size == 1 else comm.allreduce(meets, MPI.LAND)

    def assemble_jacobian(self, x: PETSc.Vec, A: PETSc.Mat | None = None, mass_terms: bool = True) -> PETSc.Mat:
        """The Jacobian at the unknowns x into A (default: the solver's matrix), which is returned; without the
        mass terms' (dw/du) M when ``mass_terms`` is False (the quasi-static tangent, stability.py)."""
        A = self.matrix if A is None else A
        with self.timings("assemble jacobian"):
            x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
            dolfinx.fem.petsc.assign(x, self.u)
            A.zeroEntries()
        for name, contribution in self.contributions:
            with self.timings(f"{name} jacobian"):
                contribution.add_jacobian(A, self.bcs)
        with self.timings("assemble jacobian"):
            dolfinx.fem.petsc.assemble_matrix(A, self._problem.J, self.bcs, diag=1.0)
            A.assemble()
            if self.mass_terms is not None and mass_terms:
                self.mass_terms.add_jacobian(A)
        return A

    def close(self) -> None:
        """Destroy the SNES (its LU with it) and the matrices and vectors; collective: every rank together.

        Needed to free a run: PETSc holds the SNES's callbacks (bound methods of this solver) where Python's
        garbage collector cannot see them, so the solver, its mesh and their MPI communicators (~20 a run;
        MPICH has ~2000) stay alive until the SNES is destroyed.  Destroying it when the collector happens to
        run instead (callbacks held weakly) would make MUMPS's collective clean-up hang under MPI."""
        for obj in (self.snes, self.matrix, self._problem.A, self._problem.b, self._problem.x):
            obj.destroy()
        database = PETSc.Options()  # options read only at the first factorisation (MUMPS's): a run stopped before
        for key in self._options:   # it would leave them for PETSc's "options you set that were not used" warning
            if database.hasName(solver_options.PREFIX + key):
                database.delValue(solver_options.PREFIX + key)

    def solve(self, lag: int) -> tuple[str, bool, int, list[float]]:
        """Newton from the current u with a Jacobian at every ``lag``-th iteration, the first included (1: full
        Newton): (SNES reason name, converged, iterations, residual norm per iteration)."""
        self._lag = lag
        self.rule = StoppingRule.of(self.snes, self.update_tolerance)
        self._problem.solve()
        reason = self.snes.getConvergedReason()
        residuals = list(self.snes.getConvergenceHistory()[0])
        return SNES_REASONS.get(reason, str(reason)), reason > 0, self.snes.getIterationNumber(), residuals
