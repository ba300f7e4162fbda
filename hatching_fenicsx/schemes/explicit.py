"""The explicit reference scheme of the publication (docs/model.md §6): central differences.

Newmark beta = 0, gamma = 1/2 with a lumped mass M and the medium's drag
C = (c/rho) M lumped alike, on the same virtual-work forms, material update,
contact and observables as the implicit scheme:

    (M + dt/2 C) v_{n+1/2} = (M - dt/2 C) v_{n-1/2} - dt R(u_n, tau_n, p(t_n))
    u_{n+1} = u_n + dt v_{n+1/2},      tau_{n+1} = update(F_n -> F_{n+1}, tau_n)

R is the static residual (stress work with the committed stress, follower
pressure, interface springs).  One step costs one residual assembly, one stress
update (an Expression evaluation) and vector operations.

Lumping: the diagonal of the consistent (2 pi R-weighted, 3x3 Gauss) mass matrix,
scaled so that every component carries the total mass (HRZ-type, one global
factor).  Unlike row sums it is positive on the symmetry axis and for the
8-node serendipity element.

Pumped cavity (``loading.mode = "influx"``, dV/dt = Q - L p): the pressure of
the step is the one scalar for which the new velocity satisfies the law,
G . v_{n+1/2} = Q - L p with G = dV/du / V0 at u_n.  As v_{n+1/2} = w + p s
(w the update without pressure, s = -dt (M + dt/2 C)^{-1} g, g the load per
unit pressure), p = (Q - G.w) / (G.s + L): implicit in p, so the pressure adds
no stability limit.  A prescribed volume is refused (the implicit scheme does it).

Contact follows the lifecycle of contact/interface.py: the candidate facets are
fixed at u_n every ``RESTIMATE_EVERY`` steps (``begin_step``; within that many stable
steps a point slides far less than its window of facets); should a pairing have
left its window at a step's residual (``pairing_escaped``), the candidates are
re-fixed at u_n and the step's residual recomputed (an explicit step cannot be
rejected for accuracy, only recomputed); ``commit`` after every accepted step.

Stable step: dt = STABLE_STEP_FRACTION * 2 / omega_max with omega_max^2 bounded by the
Gershgorin row sums of M^{-1} K (K the current instantaneous tangent and the
contact springs' normal stiffness): safe
for any element and lumping; re-estimated every ``RESTIMATE_EVERY`` steps.
"""

from __future__ import annotations

import logging
import math

import dolfinx.fem as fem
import dolfinx.fem.petsc
import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

from ..mechanics.contact.interface import ContactInterface
from ..mechanics.forms import VirtualWork, axis_condition
from ..mechanics.observables import Observables
from ..mechanics.state import MechanicsState
from ..timing import Timings
from .cavity_terms import CavityTerms
from .scheme import StepOutcome, TimeScheme

log = logging.getLogger(__name__)

#: the stable step taken, as a fraction of the central differences' limit 2 / omega_max
STABLE_STEP_FRACTION = 0.5
RESTIMATE_EVERY = 200
#: the run has stalled once its stable step has fallen below this fraction of the reference mesh's (the
#: mesh has degenerated); a shrinking stable step is no stall by itself (case 1: 2.6e-5 t_i at rest,
#: ~1e-5 near the tau1 stop, as the blastocyst's wall thins)
STALLED_STABLE_FRACTION = 0.01
#: default spacing of history rows [t_i] when run.history_interval = 0
HISTORY_INTERVAL = 0.05


class ExplicitScheme(TimeScheme):
    """Central differences with a lumped mass (module docstring): the step limited by the stable dt."""
    name = "explicit"
    history_interval = HISTORY_INTERVAL

    def __init__(self, state: MechanicsState, forms: VirtualWork, observables: Observables,
                 interface: ContactInterface | None = None, timings: Timings | None = None):
        super().__init__(state, forms, observables, interface, timings)
        p = state.params  # run.scheme = "explicit" is validated with rho > 0 and no prescribed volume
        self.rho, self.c = p.numerics.rho, p.medium.c
        u = state.u
        committed = {b: state.stress_points.committed_stress for b in forms.bodies}
        self._residual = fem.form(forms.stress_work(committed, u) + forms.pressure_work(u))
        self.bcs = [axis_condition(state)]
        self._bc_dofs = self.bcs[0].dof_indices()[0]
        self.b = dolfinx.fem.petsc.create_vector(state.V)
        self.cavity = CavityTerms(forms, self.bcs)
        self._cavity_vector = dolfinx.fem.petsc.create_vector(state.V)
        self.mass = self._lumped_mass()
        static = forms.stress_work(state.stress_points.trial_stress, u) + forms.pressure_work(u)
        self._tangent = fem.form(ufl.derivative(static, u))
        self._dt_stable = self._estimate_stable_dt()
        self.reference_stable_dt = self._dt_stable  #: the stable step of the reference mesh [t_i]
        self._v_new = np.zeros_like(state.u.x.array)
        self._dissipation = 0.0  #: the medium's drag over the trial step [E_i^a R_i^3]
        self._pressures = (0.0, 0.0)  #: (p_n, p_{n+1}) of the trial step's external work [E_i^a]
        if interface is not None:
            interface.begin_step()
        log.info("explicit scheme: stable dt = %.3g t_i (safety %.2f)", self._dt_stable, STABLE_STEP_FRACTION)

    # ----------------------------------------------------------- set-up
    def _lumped_mass(self) -> np.ndarray:
        V, w = self.state.V, self.forms.w
        M = dolfinx.fem.petsc.assemble_matrix(fem.form(self.rho * self.forms.mass(ufl.TrialFunction(V))))
        M.assemble()
        diag = M.getDiagonal()
        M.destroy()
        total = self.state.shell_mesh.comm.allreduce(
            fem.assemble_scalar(fem.form(self.rho * w * self.forms.dx_mass)), MPI.SUM)
        values = diag.getArray().reshape(-1, 2)
        sums = self.state.shell_mesh.comm.allreduce(values.sum(axis=0), MPI.SUM)
        lumped = fem.Function(V)
        n_owned = V.dofmap.index_map.size_local
        lumped.x.array[: 2 * n_owned] = (values * (total / sums)[None, :]).ravel()
        lumped.x.scatter_forward()
        diag.destroy()
        return lumped.x.array.copy()

    def _estimate_stable_dt(self) -> float:
        """STABLE_STEP_FRACTION * 2 / omega_max, omega_max^2 bounded by the Gershgorin row sums of M^{-1} K.

        K is the tangent of the static residual at the current state (the stress
        update's instantaneous, elastic stiffness) plus the contact springs' normal
        stiffness with every slave point taken in contact; the bound holds for any
        element and lumping, and covers the stiffened moduli once a point has stiffened.
        Measured (case 2, t = 0): the springs raise the bound on omega^2 by 0.9 % (24 x 2
        mesh) and 1.4 % (published mesh) at the default penalty, 88 x at 10^4 times it.
        """
        self.forms.set_time_step(1e-12)
        K = dolfinx.fem.petsc.assemble_matrix(self._tangent, bcs=self.bcs, diag=1.0)
        K.assemble()
        n = 2 * self.state.V.dofmap.index_map.size_local
        start = K.getOwnershipRange()[0]
        row_sums = np.array([np.abs(K.getRow(start + i)[1]).sum() for i in range(n)])
        K.destroy()
        if self.interface is not None:  # the springs' stiffness, every slave point taken in contact
            row_sums += self.interface.stiffness_row_sums(self.bcs)
        free = np.ones(n, dtype=bool)
        free[self._bc_dofs[self._bc_dofs < n]] = False
        omega2 = (row_sums[free] / self.mass[:n][free]).max(initial=0.0)
        omega2 = self.state.shell_mesh.comm.allreduce(float(omega2), MPI.MAX)
        return STABLE_STEP_FRACTION * 2.0 / math.sqrt(omega2)

    # ------------------------------------------------------------- step
    _CHECKPOINTED = ("residual_assemblies", "_dt_stable", "cavity_pressure")

    def checkpoint_state(self) -> dict:
        """The counters, the stable step and the energy account a checkpoint keeps (JSON-serialisable)."""
        return {**{name: getattr(self, name) for name in self._CHECKPOINTED}, "energy": self.energy.state()}

    def restore_state(self, state: dict) -> None:
        """Continue from :meth:`checkpoint_state`."""
        for name in self._CHECKPOINTED:
            setattr(self, name, state[name])
        self.energy.restore(state["energy"])
        if self.interface is not None:
            self.interface.begin_step()

    def limit_dt(self, dt: float) -> float:
        """The step actually taken: never above the stable step."""
        return min(dt, self._dt_stable)

    def stall_threshold(self, numerics) -> tuple[float, str]:
        """Stalled once the stable step is below ``STALLED_STABLE_FRACTION`` of the reference mesh's
        (``numerics.stall_time`` = 0 still turns the check off)."""
        if numerics.stall_time == 0:
            return 0.0, "numerics.stall_time"
        return (numerics.stall_steps * STALLED_STABLE_FRACTION * self.reference_stable_dt,
                f"{STALLED_STABLE_FRACTION:g} of the reference mesh's stable step per step")

    def solve_step(self, t_new: float, dt: float) -> StepOutcome:
        """Advance u_n -> u_{n+1} (into ``u``) with the forces at t_n; the committed state is untouched."""
        s = self.state
        t_old = t_new - dt
        self.forms.set_time_step(dt)
        pumped = not self.drive.prescribed_pressure
        self.forms.pressure.value = 0.0 if pumped else self.drive.pressure(t_old)
        self._pressures = (self.drive.pressure(t_old), self.drive.pressure(t_new))
        s.u.x.array[:] = s.u_n.x.array
        R = self._static_residual()
        if self.interface is not None and self.interface.pairing_escaped:
            # a pairing left its candidate window: re-fix the candidates at u_n and recompute the forces
            self.interface.begin_step()
            R = self._static_residual()
            log.debug("explicit step to t = %.6g: contact candidates re-fixed, residual recomputed", t_new)
        M, half_C = self.mass, 0.5 * dt * (self.c / self.rho) * self.mass
        v_old = s.v_n.x.array
        v_new = ((M - half_C) * v_old - dt * R) / (M + half_C)
        if pumped:
            g = self._local_values(self.cavity.load)
            step = -dt * g / (M + half_C)
            pressure = self._influx_pressure(v_new, step)
            v_new += pressure * step
            self.forms.pressure.value = pressure
            self._pressures = (pressure, pressure)
        v_new[self._bc_dofs] = 0.0
        self._v_new = v_new
        s.u.x.array[:] = s.u_n.x.array + dt * v_new
        n = 2 * s.V.dofmap.index_map.size_local
        # the drag's work: dt C <v> . <v>, <v> = (v_{n-1/2} + v_{n+1/2})/2, exact in the central-difference balance
        v_mid = 0.5 * (v_old[:n] + v_new[:n])
        self._dissipation = s.shell_mesh.comm.allreduce(
            float(dt * (self.c / self.rho) * (M[:n] * v_mid**2).sum()), MPI.SUM)
        finite = s.shell_mesh.comm.allreduce(bool(np.isfinite(s.u.x.array).all()), MPI.LAND)
        if not finite:
            return StepOutcome(False, "NAN_IN_SOLUTION", 0)
        return StepOutcome(True, "EXPLICIT", 0, error=0.0)

    def _static_residual(self) -> np.ndarray:
        """R(u, tau_n, p) at the current u as local values (owned and ghosts), with the contact springs."""
        with self.timings("assemble residual"):
            with self.b.localForm() as local:
                local.set(0.0)
            dolfinx.fem.petsc.assemble_vector(self.b, self._residual)
            self.b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        if self.interface is not None:
            with self.timings("contact residual"):
                self.interface.add_residual(self.b, self.bcs)
        self.b.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        self.residual_assemblies += 1
        with self.b.localForm() as local:
            return local.array.copy()

    def _local_values(self, assemble) -> np.ndarray:
        """The vector ``assemble`` gives at the current u (= u_n) as local values (owned and ghosts)."""
        assemble(self._cavity_vector)
        with self._cavity_vector.localForm() as local:
            return local.array.copy()

    def _influx_pressure(self, w: np.ndarray, step: np.ndarray) -> float:
        """p with G . (w + p step) = Q - L p (module docstring) [E_i^a]."""
        n = 2 * self.state.V.dofmap.index_map.size_local
        G = self._local_values(self.cavity.volume_derivative)[:n] / self.forms.reference_cavity_volume()
        comm = self.state.shell_mesh.comm
        Gw, Gs = (comm.allreduce(float(G @ a[:n]), MPI.SUM) for a in (w, step))
        return self.drive.influx_pressure(Gw, Gs)

    def commit(self, dt: float, step: int) -> None:
        """Accept u_{n+1} as step ``step``: the step booked into the energy account (no numerical dissipation:
        central differences conserve the discrete energy), half-step velocity, acceleration, stress, stiffening
        flags; the stable step estimated again every ``RESTIMATE_EVERY`` steps."""
        s = self.state
        self.book_step(dt, self._pressures, self._dissipation, 0.0)
        self.cavity_pressure = float(self.forms.pressure.value)
        s.a_n.x.array[:] = (self._v_new - s.v_n.x.array) / dt
        s.v_n.x.array[:] = self._v_new
        s.stress_points.commit()
        s.u_n.x.array[:] = s.u.x.array
        if step % RESTIMATE_EVERY == 0:
            self._dt_stable = self._estimate_stable_dt()
        if self.interface is not None:
            self.interface.commit()
            if step % RESTIMATE_EVERY == 0:
                self.interface.begin_step()

    def kinetic_energy(self) -> float:
        """1/2 v M v with the lumped mass and the half-step velocity v_{n+1/2} [E_i^a R_i^3]."""
        n = 2 * self.state.V.dofmap.index_map.size_local
        v = self.state.v_n.x.array[:n]
        return self.state.shell_mesh.comm.allreduce(float(0.5 * (self.mass[:n] * v * v).sum()), MPI.SUM)
