"""The implicit scheme: one Newton (PETSc SNES) solve of the virtual-work equation per step.

Time discretisation of the rates in the residual:

* dynamic (rho > 0): Newmark with (beta, gamma), default gamma = 0.6,
  beta = (gamma + 1/2)^2/4: unconditionally stable with numerical damping of
  the high frequencies that contact switching excites (first order in dt, the
  local error control keeps it accurate; gamma = 1/2, beta = 1/4 is the
  undamped second-order average acceleration, which here needed ~3x more steps)
      a_{n+1} = (u - u_n - dt v_n) / (beta dt^2) - (1/(2 beta) - 1) a_n
      v_{n+1} = v_n + dt ((1 - gamma) a_n + gamma a_{n+1})
* quasi-static (rho = 0): v_{n+1} = (u - u_n)/dt (backward Euler) in the
  viscous medium force; no inertia.  With c = 0 as well, the shells' rigid
  motion along z would be free (singular Jacobian): a tiny drag
  ``numerics.drag_regularisation`` * v is then applied instead of c.

The stress in the residual is the update tau_{n+1}(u) of material.py, so the
Jacobian from ``ufl.derivative`` is the consistent tangent of the discrete
update.  Nothing is committed inside the residual (the line search may
evaluate trial states); ``commit`` runs after a step is accepted.  The one
state a residual evaluation writes is the contact's facet hysteresis, reset at
each step's ``begin_step`` (contact/interface.py states the contact lifecycle).
The SNES, its callbacks and the Jacobian matrix belong to newton.py.

Under ``loading.mode`` "volume" or "influx" the pressure is an unknown of the
step too: the Newton loop of bordered.py replaces SNES's on the same residual,
Jacobian and LU.
"""

from __future__ import annotations

import logging
import math

import dolfinx.fem as fem
import numpy as np
from mpi4py import MPI

from .bordered import BorderedNewton
from .cavity_terms import CavityTerms
from .mass_terms import MassTerms
from .newton import NewtonSolver
from ..mechanics.contact.interface import PATTERN_MARGIN, ContactInterface
from ..mechanics.forms import VirtualWork, axis_condition
from ..mechanics.observables import Observables
from ..mechanics.state import MechanicsState
from ..timing import Timings
from .scheme import StepOutcome, TimeScheme

log = logging.getLogger(__name__)

#: a step converged on the update norm must also have its residual below this fraction of the first
SMALL_UPDATE_RESIDUAL_DROP = 1e-6


class ImplicitScheme(TimeScheme):
    """One Newton (SNES) solve of the virtual-work equation per step (module docstring)."""
    name = "implicit"

    def __init__(self, state: MechanicsState, forms: VirtualWork, observables: Observables,
                 interface: ContactInterface | None = None, timings: Timings | None = None):
        super().__init__(state, forms, observables, interface, timings)
        p = state.params
        n = p.numerics
        self.dynamic = n.rho > 0
        self.beta, self.gamma = n.newmark_beta, n.newmark_gamma
        u = state.u
        c = p.medium.c if (p.medium.c > 0 or self.dynamic) else n.drag_regularisation
        residual = forms.stress_work(state.stress_points.trial_stress, u) + forms.pressure_work(u)
        self.bcs = [axis_condition(state)]
        #: the medium's force and inertia, M (c v + rho a)
        self.mass_terms = MassTerms(state, forms, self.bcs, c, n.rho, self.rates)
        #: owns the SNES, its callbacks, matrix
        self.newton = NewtonSolver(residual, u, self.bcs, p, self.timings, self.mass_terms)
        if interface is not None:
            self.newton.add_contribution("contact", interface)
        n_owned = state.V.dofmap.index_map.size_local
        self._body_dofs = {}
        for b in forms.bodies:
            cells = state.shell_mesh.cells(b)
            nodes = np.unique(state.V.dofmap.list[cells]) if len(cells) else np.zeros(0, np.int32)
            self._body_dofs[b] = nodes[nodes < n_owned]
        self._predictor = fem.Function(state.V)
        #: per contact pass, the facet pairs whose node pairs the Jacobian's pattern holds (None: not known yet)
        self._pattern_facet_pairs: list[np.ndarray] | None = None
        self.bordered = None if self.drive.prescribed_pressure else BorderedNewton(
            self.newton, CavityTerms(forms, self.bcs), forms.pressure, observables.trial_volume_ratio,
            forms.reference_cavity_volume())
        self.pressure_rate = 0.0  #: dp/dt of the last accepted step [E_i^a / t_i] (the pressure predictor)
        self._trial_pressure = 0.0

    # ---------------------------------------------------------------- step
    def _couple_candidates(self) -> None:
        """Make the Jacobian's pattern hold the node pairs the step's contact candidates couple (newton.couple).

        Sorting the node pairs (~1e5 keys) costs a few ms a step, and in most steps the pattern holds them
        already (122 of 146 in case 1 to V/V0 = 3): the check is skipped when every facet pair of the step is one
        the pattern is known to hold (those of the reserve it was last built from, and those found in it
        since; the same on every rank, as the surfaces are)."""
        facet_pairs = self.interface.coupled_facet_pairs()
        held = self._pattern_facet_pairs
        if held is not None and all(np.isin(f, h).all() for f, h in zip(facet_pairs, held)):
            return
        if self.newton.couple(self.interface.coupled_node_pairs(),
                              lambda: self.interface.coupled_node_pairs(PATTERN_MARGIN)):
            held = self.interface.coupled_facet_pairs(PATTERN_MARGIN)
        self._pattern_facet_pairs = facet_pairs if held is None else [np.union1d(h, f)
                                                                      for h, f in zip(held, facet_pairs)]

    def prepare_tangent(self) -> None:
        """Fix the contact's candidates at the current state and make the Jacobian's pattern hold them, so that
        a Jacobian can be assembled between steps (stability.py); the next step fixes its own again."""
        if self.interface is not None:
            self.interface.begin_step()
            self._couple_candidates()

    def predict(self, dt: float) -> None:
        """Explicit predictor, used as Newton's initial guess and for the error indicator."""
        s = self.state
        pred = s.u_n.x.array + dt * s.v_n.x.array
        if self.dynamic:
            pred = pred + 0.5 * dt**2 * s.a_n.x.array
        self._predictor.x.array[:] = pred
        s.u.x.array[:] = pred

    def solve_step(self, t_new: float, dt: float) -> StepOutcome:
        """Try the step to t_new; on return ``u`` holds the trial solution (committed state untouched).

        A modified-Newton solve (``numerics.jacobian_lag`` > 1) that fails is tried again from the same
        predictor with full Newton before the step is cut: the chord's failure (an iterate with a NaN
        residual, or the iteration limit) does not mean the step is too long.  Both solves' iterations count."""
        p = self.state.params
        self.forms.set_time_step(dt)
        lag = p.numerics.jacobian_lag
        outcome = self._solve_with_lag(t_new, dt, lag)
        if not outcome.converged and lag > 1 and outcome.reason != "CONTACT_PAIRING_LEFT_WINDOW":
            self.full_newton_retries += 1
            log.debug("t = %g, dt = %g: %s with a Jacobian every %d iterations; again with full Newton", t_new, dt,
                      outcome.reason, lag)
            retry = self._solve_with_lag(t_new, dt, 1)
            retry.newton_iterations += outcome.newton_iterations
            outcome = retry
        if outcome.converged:
            outcome.error = self._deformation_error() / p.numerics.error_tolerance
        return outcome

    def _solve_with_lag(self, t_new: float, dt: float, lag: int) -> StepOutcome:
        """Newton from the predictor with a Jacobian every ``lag``-th iteration; the outcome's error is unset."""
        self.predict(dt)
        if self.interface is not None:
            self.interface.begin_step()
            self._couple_candidates()
        with np.errstate(all="ignore"), self.timings("newton (all)"):
            if self.bordered is None:
                pressure = self.drive.pressure(t_new)
                self.forms.pressure.value = pressure
                name, converged, its, residuals = self.newton.solve(lag)
            else:
                name, its, residuals, pressure = self.bordered.solve(
                    *self.drive.step_law(t_new, dt, self.observables.volume_ratio()),
                    self.cavity_pressure + dt * self.pressure_rate, lag)
                converged = name.startswith("CONVERGED")
        self._trial_pressure = pressure
        self.newton_iterations += its
        self.residual_assemblies += len(residuals)
        finite = self.state.shell_mesh.comm.allreduce(bool(np.isfinite(self.state.u.x.array).all()), MPI.LAND)
        if not converged or not finite:
            return StepOutcome(False, name if finite else "NAN_IN_SOLUTION", its, residuals=residuals)
        if name == "CONVERGED_SNORM_RELATIVE" and not self._residual_fell(residuals):
            return StepOutcome(False, "SMALL_UPDATE_LARGE_RESIDUAL", its, residuals=residuals)
        if self.interface is not None and self.interface.pairing_escaped:
            return StepOutcome(False, "CONTACT_PAIRING_LEFT_WINDOW", its, residuals=residuals)
        return StepOutcome(True, name, its, residuals=residuals)

    def _residual_fell(self, residuals: list) -> bool:
        """Whether a step that stopped on a small update (``newton_stol``) also has a small residual.

        The update stalls near roundoff at tiny dt (then the residual has fallen by
        orders of magnitude), but also when the residual jumps at a discontinuity of
        the contact (a point switching facets): such a state is not an equilibrium.
        """
        n = self.state.params.numerics
        return residuals[-1] <= max(SMALL_UPDATE_RESIDUAL_DROP * residuals[0], 1e3 * n.newton_atol)

    def close(self) -> None:
        """Destroy the Newton solver's PETSc objects (NewtonSolver.close; collective)."""
        self.newton.close()

    def checkpoint_state(self) -> dict:
        """The counters, the pressure state and the energy account a checkpoint keeps (JSON-serialisable)."""
        return {"newton_iterations": self.newton_iterations, "residual_assemblies": self.residual_assemblies,
                "full_newton_retries": self.full_newton_retries,
                "cavity_pressure": self.cavity_pressure, "pressure_rate": self.pressure_rate,
                "energy": self.energy.state()}

    def restore_state(self, state: dict) -> None:
        """Continue from :meth:`checkpoint_state`."""
        self.newton_iterations, self.residual_assemblies = state["newton_iterations"], state["residual_assemblies"]
        self.full_newton_retries = state["full_newton_retries"]
        self.cavity_pressure, self.pressure_rate = state["cavity_pressure"], state["pressure_rate"]
        self.energy.restore(state["energy"])

    def checkpoint_arrays(self) -> dict[str, np.ndarray]:
        """The node pairs the Jacobian couples beyond the form's (newton.coupled_keys), if it does."""
        keys = self.newton.coupled_keys()
        return {} if keys is None else {"jacobian_coupled_keys": keys}

    def restore_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        """The Jacobian of :meth:`checkpoint_arrays` made again (collective).  The facet pairs known to be in
        its pattern are not kept: they only let a step skip the check that :meth:`_couple_candidates` makes."""
        self.newton.restore_pattern(arrays.get("jacobian_coupled_keys"))

    def limit_dt(self, dt: float) -> float:
        """Any step is stable: the controller's proposal is taken as it is."""
        return dt

    def _deformation_error(self) -> float:
        """The norm ``numerics.error_norm`` over the nodes of |u - u_pred| once each body's mean z-translation
        error is removed [R_i]: the largest component ("max") or the root mean square of the nodes' vectors ("rms").

        The bodies' rigid motion along z is left to inertia and viscosity by the
        model (docs/model.md §2); its oscillation on the contact springs does not
        change the shapes, so it must not dictate the step.
        """
        comm = self.state.shell_mesh.comm
        diff = (self.state.u.x.array - self._predictor.x.array).reshape(-1, 2)
        rms = self.state.params.numerics.error_norm == "rms"
        worst, squares, nodes = 0.0, 0.0, 0
        for dofs in self._body_dofs.values():
            d = diff[dofs]
            count = comm.allreduce(len(d), MPI.SUM)
            mean_z = comm.allreduce(float(d[:, 1].sum()), MPI.SUM) / max(count, 1)
            d = d - np.array([0.0, mean_z])
            if rms:
                squares += comm.allreduce(float((d**2).sum()), MPI.SUM)
                nodes += count
            else:
                worst = max(worst, comm.allreduce(float(np.abs(d).max(initial=0.0)), MPI.MAX))
        return math.sqrt(squares / max(nodes, 1)) if rms else worst

    def rates(self, u, u_n, v_n, a_n, dt):
        """(v_{n+1}, a_{n+1}) of the time discretisation (module docstring); UFL or NumPy alike.

        Quasi-static: a is None (no inertia)."""
        if not self.dynamic:
            return (u - u_n) / dt, None
        a = (u - u_n - dt * v_n) / (self.beta * dt**2) - (1 / (2 * self.beta) - 1) * a_n
        return v_n + dt * ((1 - self.gamma) * a_n + self.gamma * a), a

    def kinetic_energy(self) -> float:
        """1/2 rho v_n . M v_n with the consistent mass [E_i^a R_i^3] (0 quasi-static)."""
        return self.observables.kinetic_energy()

    def _step_dissipation(self, dt: float, v_new: np.ndarray, a_new: np.ndarray | None) -> tuple[float, float]:
        """(medium, numerical) dissipation of the trial step to the rates (v_{n+1}, a_{n+1}) [E_i^a R_i^3].

        With the residual M (c v + rho a) + S - P + C = 0 at t_n and t_{n+1} (S, P, C the stress, pressure and
        springs' nodal forces) and the Newmark relations [u] = dt <v> + dt^2 (beta - gamma/2) [a],
        [v] = dt <a> + dt (gamma - 1/2) [a], exactly (energy.py's notation)

            [1/2 rho v.Mv] = [u].<P - S - C> - c [u].M<v> - D_num,
            D_num = rho dt^2 (beta - gamma/2) [a].M<a> - rho dt (gamma - 1/2) <v>.M[a]

        (0 for gamma = 1/2, beta = 1/4).  Quasi-static (backward Euler v = [u]/dt): the same with rho = 0."""
        s, m = self.state, self.mass_terms
        u, u_n, v_n, a_n = s.u.x.array, s.u_n.x.array, s.v_n.x.array, s.a_n.x.array
        v_mean = 0.5 * (v_n + v_new)
        medium = m.c * m.inner(u - u_n, v_mean)
        if a_new is None:
            return medium, 0.0
        jump, mean = a_new - a_n, 0.5 * (a_n + a_new)
        numerical = m.rho * (dt**2 * (self.beta - 0.5 * self.gamma) * m.inner(jump, mean)
                             - dt * (self.gamma - 0.5) * m.inner(v_mean, jump))
        return medium, numerical

    def commit(self, dt: float, step: int) -> None:
        """Accept the trial state as step ``step``: its step booked into the energy account, rates, stress,
        stiffening flags, then u_n <- u."""
        s = self.state
        u, u_n, v_n, a_n = s.u.x.array, s.u_n.x.array, s.v_n.x.array, s.a_n.x.array
        v_new, a_new = self.rates(u, u_n, v_n, a_n, dt)
        self.book_step(dt, (self.cavity_pressure, self._trial_pressure), *self._step_dissipation(dt, v_new, a_new))
        if a_new is not None:
            a_n[:] = a_new
        v_n[:] = v_new
        s.stress_points.commit()
        u_n[:] = u
        self.pressure_rate = (self._trial_pressure - self.cavity_pressure) / dt
        self.cavity_pressure = self._trial_pressure
        if self.interface is not None:
            self.interface.commit()
