"""Pictures of the deformed shells at requested volume ratios (``hatching run --snapshots``)."""

from __future__ import annotations

from pathlib import Path

import dolfinx.fem as fem
import numpy as np

from . import mesh as M
from .observables import in_plane_principal
from .pictures import snapshot_picture


class SnapshotRenderer:
    def __init__(self, sim, out_dir: Path):
        self.sim, self.out_dir = sim, Path(out_dir)
        msh = sim.shell_mesh.mesh
        self.V2 = fem.functionspace(msh, ("Lagrange", 2, (2,)))
        self.u2 = fem.Function(self.V2)
        cells = np.arange(msh.topology.index_map(2).size_local + msh.topology.index_map(2).num_ghosts,
                          dtype=np.int32)
        # Q2 Lagrange dofs and the Q2 geometry nodes correspond cell by cell
        self.node_to_dof = np.zeros(len(msh.geometry.x), dtype=np.int64)
        self.node_to_dof[msh.geometry.dofmaps[0][cells].ravel()] = self.V2.dofmap.list[cells].ravel()
        self.reference = M.cell_outlines(sim.shell_mesh)
        self.count = 0

    def render(self, row: dict) -> Path | None:
        """Write snapshot_XXX.png of the committed state (rank 0) and return its path."""
        sim = self.sim
        self.u2.interpolate(sim.state.u_n)
        displacement = self.u2.x.array.reshape(-1, 2)[self.node_to_dof]
        current = M.cell_outlines(sim.shell_mesh, displacement)
        npts = sim.observables.npts
        tau = sim.state.tau_n.x.array.reshape(-1, npts, 4)
        values = {}
        for body, cells in sim.observables.owned_cells.items():
            local = in_plane_principal(tau[cells]).max(axis=-1).mean(axis=1) if len(cells) else np.zeros(0)
            gathered = sim.shell_mesh.comm.gather(local, root=0)
            values[body] = np.concatenate(gathered) / sim.params.blastocyst.E_a if gathered is not None else None
        for body in current:
            values.setdefault(body, np.zeros(0))
        path = self.out_dir / f"snapshot_{self.count:03d}.png"
        self.count += 1
        if sim.shell_mesh.comm.rank == 0:
            p = sim.params
            title = (f"{p.name} [{sim.scheme.name}]: t = {row['time']:.2f} t_i ({row['hours']:.1f} h), "
                     f"p = {row['pressure']:.4f} E_i^a, V/V0 = {row['volume_ratio']:.2f}")
            snapshot_picture(self.reference, current, values, title, path)
        return path
