"""The cavity's linear forms that a scheme with the pressure as an unknown needs, compiled once:

* g(u) . du = int J F^{-T} N . du 2piR dS, the follower load per unit pressure (``pressure_work(u, 1)``);
* dV/du . du, the exact derivative of the discrete cavity volume (``cavity_volume_derivative``).

Used by the bordered Newton of the implicit scheme and by the explicit scheme's pumped cavity; the volume
V(u) itself is an observable (``Observables.trial_volume``).
"""

from __future__ import annotations

import dolfinx.fem as fem
import dolfinx.fem.petsc
from petsc4py import PETSc

from ..mechanics.forms import VirtualWork


class CavityTerms:
    """g(u) and dV/du at the current u (module docstring), assembled with zero rows on the Dirichlet dofs."""

    def __init__(self, forms: VirtualWork, bcs: list):
        u = forms.state.u
        self.bcs = bcs
        self._load = fem.form(forms.pressure_work(u, 1.0))
        self._volume_derivative = fem.form(forms.cavity_volume_derivative(u))

    def load(self, vec: PETSc.Vec) -> None:
        """g(u) into ``vec`` [E_i^a R_i^2 per unit pressure], ghosts updated."""
        self._assemble(self._load, vec)

    def volume_derivative(self, vec: PETSc.Vec) -> None:
        """dV/du into ``vec`` [R_i^2], ghosts updated."""
        self._assemble(self._volume_derivative, vec)

    def _assemble(self, form, vec: PETSc.Vec) -> None:
        with vec.localForm() as local:
            local.set(0.0)
        dolfinx.fem.petsc.assemble_vector(vec, form)
        vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        dolfinx.fem.petsc.set_bc(vec, self.bcs)
        vec.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
