"""Function spaces and fields of the mechanics: the unknown and the committed state.

* ``u``: displacement being solved for (trial state of the step)
* ``u_n, v_n, a_n``: displacement, velocity, acceleration of the last accepted step
* ``tau_n``: Kirchhoff stress (rr, zz, theta-theta, rz) at the stress quadrature points
* ``stiff_n``: 1 where the stiffened moduli apply (Eqs. 10-11), else 0, same points

The committed fields change only when a step is accepted (``commit``), so a
rejected step needs nothing but ``u`` restored.
"""

from __future__ import annotations

import basix.ufl
import dolfinx.fem as fem
import numpy as np

from .mesh import ShellMesh
from ..parameters import Parameters


class MechanicsState:
    """The unknowns and the committed state of a run: displacement, velocity, acceleration, stress points."""
    def __init__(self, shell_mesh: ShellMesh, params: Parameters):
        msh = shell_mesh.mesh
        self.shell_mesh = shell_mesh
        self.params = params
        family = "S" if params.numerics.element == "S" else "Lagrange"
        self.V = fem.functionspace(msh, (family, 2, (2,)))
        self.stress_degree = 2 * params.numerics.stress_points - 1
        cell = msh.basix_cell()
        self.Q = fem.functionspace(msh, basix.ufl.quadrature_element(
            cell, value_shape=(4,), scheme="default", degree=self.stress_degree))
        self.Q_scalar = fem.functionspace(msh, basix.ufl.quadrature_element(
            cell, value_shape=(), scheme="default", degree=self.stress_degree))
        self.u = fem.Function(self.V, name="displacement")
        self.u_n = fem.Function(self.V, name="u_n")
        self.v_n = fem.Function(self.V, name="velocity")
        self.a_n = fem.Function(self.V, name="acceleration")
        self.tau_n = fem.Function(self.Q, name="kirchhoff_stress")
        self.stiff_n = fem.Function(self.Q_scalar, name="stiffened")

    @property
    def committed(self) -> list[fem.Function]:
        """The committed fields (u_n, v_n, a_n, tau_n, stiffening flags), in checkpoint order."""
        return [self.u_n, self.v_n, self.a_n, self.tau_n, self.stiff_n]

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

    def quadrature_cells(self, cells: np.ndarray) -> np.ndarray:
        """Indices into a stress-point array (cells x points) for the given cells."""
        npts = self.Q.dofmap.dof_layout.num_dofs
        return (cells[:, None] * npts + np.arange(npts)[None, :]).ravel()
