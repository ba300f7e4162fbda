"""Pictures of the deformed shells at requested states (``hatching run --snapshots``), and a movie of them.

In the run's physical units (``units.*``: lengths in um, stresses in kPa; the title gives the state in both).
Each shell is coloured by its cell mean of tau_1 [kPa] on its own colour scale, fixed for the whole run so
that the frames of a movie compare: 0 .. ``numerics.tau1_limit`` (1 if none) x the shell's larger modulus max(E_a, E_b)
(the publication's run stopped when tau_1 reached the current E, so the top of the scale is the most a shell
carried there), drawn on a square-root scale (``pictures.SNAPSHOT_GAMMA``) so that the early, small stresses show.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import dolfinx.fem as fem
import numpy as np

from .. import parameters as P
from ..errors import collectively
from ..mechanics import mesh as M
from .pictures import snapshot_picture, write_gif

log = logging.getLogger(__name__)

#: V/V0 of the frames of ``hatching run --movie`` when no snapshots are requested: 60 in geometric progression
#: (6.8 % apart) from 1.02 to 50, 3 significant digits: a run to V/V0 = 5.7 (case 1's escape) gets 27, to 12: 38
DEFAULT_MOVIE_VOLUMES = tuple(float(f"{v:.3g}") for v in np.geomspace(1.02, 50.0, 60))


class SnapshotRenderer:
    """Draws snapshot_XXX.png of the deformed shells coloured by tau_1 at requested states of a run."""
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
        self.um = sim.params.units.R_i_um  #: um per R_i (the pictures' lengths)
        self.reference = self._in_um(M.cell_outlines(sim.shell_mesh))
        # a resumed run goes on numbering; rank 0 writes the files, so it counts them
        self.count = collectively(sim.shell_mesh.comm, lambda: len(list(self.out_dir.glob("snapshot_*.png"))))
        self.drawn: list[dict] = []  #: file, step, time [t_i], pressure [E_i^a], V/V0 of each picture drawn
        self.ranges = colour_ranges(sim.params)  #: body -> (low, high) tau_1 colour range [kPa] of every frame

    def _in_um(self, outlines: dict) -> dict:
        """Cell outlines [R_i] in um (a body without cells on this rank: None, kept)."""
        return {body: polys * self.um if polys is not None else None for body, polys in outlines.items()}

    def render(self, row: dict) -> Path | None:
        """Write snapshot_XXX.png of the committed state (rank 0) and return its path."""
        sim = self.sim
        self.u2.interpolate(sim.state.u_n)
        displacement = self.u2.x.array.reshape(-1, 2)[self.node_to_dof]
        current = self._in_um(M.cell_outlines(sim.shell_mesh, displacement))
        stress_points = sim.state.stress_points
        values = {}
        for body, cells in stress_points.owned_cells.items():
            local = stress_points.tau1(cells).mean(axis=1) if len(cells) else np.zeros(0)
            gathered = sim.shell_mesh.comm.gather(local, root=0)
            values[body] = P.kilopascals(np.concatenate(gathered) / sim.params.blastocyst.E_a, sim.params.units) \
                if gathered is not None else None
        for body in current:
            values.setdefault(body, np.zeros(0))
        path = self.out_dir / f"snapshot_{self.count:03d}_p{row['pressure']:.5f}_V{row['volume_ratio']:.3g}.png"
        self.count += 1
        self.drawn.append({"file": path.name, **{k: row[k] for k in ("step", "time", "pressure", "volume_ratio")}})
        if sim.shell_mesh.comm.rank == 0:
            p = sim.params
            title = (f"{p.name} [{sim.scheme.name}]\nt = {row['hours']:.2f} h ({row['time']:.2f} t_i), "
                     f"p = {P.kilopascals(row['pressure'], p.units):.4g} kPa ({row['pressure']:.4f} E_i^a), "
                     f"V/V0 = {row['volume_ratio']:.2f}")
            snapshot_picture(self.reference, current, values, title, path, ranges=self.ranges,
                             label="tau_1 [kPa]", lengths="um")
        return path


def colour_ranges(params) -> dict[str, tuple[float, float]]:
    """The fixed tau_1 colour range [kPa] of each shell: 0 .. L x max(E_a, E_b) of that shell, L the
    ``numerics.tau1_limit`` (1, the publication's tau_1 = E, when there is none: values above saturate)."""
    unit = params.blastocyst.E_a
    limit = params.numerics.tau1_limit if math.isfinite(params.numerics.tau1_limit) else 1.0
    return {body: (0.0, P.kilopascals(limit * max(getattr(params, body).E_a, getattr(params, body).E_b) / unit,
                                      params.units)) for body in ("blastocyst", "zona")}


def write_movie(out_dir: Path, seconds_per_frame: float = 0.6) -> Path | None:
    """``movie.gif`` from the run's snapshot_XXX.png (Pillow, which matplotlib brings); None if < 2 frames."""
    frames = sorted(Path(out_dir).glob("snapshot_*.png"))
    if len(frames) < 2:
        log.warning("no movie: %d snapshot(s) in %s, a movie needs at least 2", len(frames), out_dir)
        return None
    return write_gif(frames, Path(out_dir) / "movie.gif", seconds_per_frame)
