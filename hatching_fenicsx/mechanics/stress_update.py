"""The stress update of every shell: tau_{n+1}(u) in UFL, and its commit to the quadrature fields.

Shared by the implicit scheme (tau_{n+1}(u) inside the residual) and the explicit
one (evaluated after each position update).
"""

from __future__ import annotations

import math

import dolfinx.fem as fem
from mpi4py import MPI

from . import kinematics as kin
from .forms import VirtualWork, body_cells
from .observables import Observables
from .state import MechanicsState


class StressUpdate:
    """The Kirchhoff stress update of Eq. 9 at the stress points: trial stresses, their work, the commit."""
    def __init__(self, state: MechanicsState, forms: VirtualWork, observables: Observables):
        self.state, self.observables = state, observables
        u = state.u
        #: body -> tau_{n+1}(u), 3x3 UFL
        self.stresses = {b: forms.updated_stress(b, u) for b in forms.bodies}
        points = state.Q.element.interpolation_points
        self._expressions = {b: fem.Expression(kin.stress_components(self.stresses[b]), points)
                             for b in forms.bodies}
        self._cells = {b: body_cells(state, b) for b in forms.bodies}
        self._tau_new = fem.Function(state.Q)
        self._work = fem.form(forms.stress_power_increment(self.stresses, u))

    def work_increment(self) -> float:
        """Stress work of the trial step, int (tau_n + tau_{n+1})/2 : D 2piR dA (before ``commit``)."""
        return self.state.shell_mesh.comm.allreduce(fem.assemble_scalar(self._work), MPI.SUM)

    def commit(self) -> None:
        """tau_n <- tau_{n+1}(u); the stiffening flags from the strain of u (Eqs. 10-11, lagged)."""
        s = self.state
        for body, cells in self._cells.items():
            self._tau_new.interpolate(self._expressions[body], cells0=cells)
        s.tau_n.x.array[:] = self._tau_new.x.array
        flags = s.stiff_n.x.array.reshape(-1, self.observables.npts)
        for body, cells in self._cells.items():
            if len(cells) and math.isfinite(getattr(s.params, body).eps_s):
                flags[cells] = self.observables.stiffening_flags(body, cells)
