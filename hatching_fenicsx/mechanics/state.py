"""Function spaces and fields of the mechanics: the unknown and the committed state.

* ``u``: displacement being solved for (trial state of the step) [R_i]
* ``u_n, v_n, a_n``: displacement, velocity, acceleration of the last accepted step [R_i, R_i/t_i, R_i/t_i^2]
* ``stress_points``: the state at the stress points (``tau_n``, the stiffening flags; stress_points.py)

The committed fields change only when a step is accepted (``commit``), so a
rejected step needs nothing but ``u`` restored.
"""

from __future__ import annotations

import dolfinx.fem as fem
import numpy as np

from .mesh import ShellMesh
from .stress_points import StressPoints
from ..parameters import Parameters


class MechanicsState:
    """The unknowns and the committed state of a run: displacement, velocity, acceleration, stress points."""
    def __init__(self, shell_mesh: ShellMesh, params: Parameters):
        msh = shell_mesh.mesh
        self.shell_mesh = shell_mesh
        self.params = params
        family = "S" if params.numerics.element == "S" else "Lagrange"
        self.V = fem.functionspace(msh, (family, 2, (2,)))
        self.u = fem.Function(self.V, name="displacement")
        self.u_n = fem.Function(self.V, name="u_n")
        self.v_n = fem.Function(self.V, name="velocity")
        self.a_n = fem.Function(self.V, name="acceleration")
        self.stress_points = StressPoints(shell_mesh, params, self.u, self.u_n)

    @property
    def committed(self) -> list[fem.Function]:
        """The committed fields (u_n, v_n, a_n, tau_n, stiffening flags), in checkpoint order."""
        return [self.u_n, self.v_n, self.a_n, *self.stress_points.committed]

    def snapshot(self) -> list[np.ndarray]:
        """Copies of every field's local values (the unknown first)."""
        return [f.x.array.copy() for f in [self.u, *self.committed]]

    def restore(self, snapshot: list[np.ndarray]) -> None:
        """Set the fields from :meth:`snapshot`'s arrays (ValueError if they are not of this mesh)."""
        fields = [self.u, *self.committed]
        if len(snapshot) != len(fields):
            raise ValueError(f"{len(snapshot)} arrays, expected {len(fields)}")
        for f, values in zip(fields, snapshot):
            f.x.array[:] = values

    def num_dofs(self) -> int:
        """Global number of displacement unknowns."""
        imap = self.V.dofmap.index_map
        return imap.size_global * self.V.dofmap.index_map_bs
