"""The results contract of a run folder.

* ``config.toml``: the fully resolved parameters (``hatching run config.toml`` repeats the run)
* ``history.csv``: one row per accepted step, appended and flushed as the run goes
* ``summary.json``: counts, timings, termination reason, final state (written atomically)
* ``fields.bp``: VTX/ADIOS2 for ParaView: displacement and tau_1 (L2 projection of the stress-point
  values) on Q2 Lagrange, at the output times and at the last good state
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

import dolfinx.fem as fem
import dolfinx.fem.petsc
import dolfinx.io
import ufl
from petsc4py import PETSc

from . import parameters as P
from .mesh import ShellMesh
from .observables import in_plane_principal
from .state import MechanicsState

HISTORY_COLUMNS = [
    "step", "time", "hours", "dt", "pressure", "volume_ratio", "tau1_max", "newton_its", "rejected",
    "contact_fraction", "zona_contact_fraction", "max_penetration", "contact_force", "escaped_fraction",
    "stiffened_fraction",
    "tau1_blastocyst", "tau1_zona",
    "eps_max_blastocyst", "eps_max_zona", "kinetic_energy", "stress_work", "external_work", "energy_error",
]


def write_atomic(path: Path, text: str) -> None:
    """Write a file under a temporary name, then rename it (never half-written)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _read_rows(path: Path, count: int) -> list[dict]:
    """The first ``count`` rows of a history.csv as dicts of numbers (empty cells: NaN)."""
    with open(path) as f:
        rows = list(csv.DictReader(f))[:count]
    return [{k: (int(v) if k in ("step", "newton_its", "rejected") else float(v)) if v != "" else math.nan
             for k, v in r.items()} for r in rows]


def _cell(value) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, float):
        return repr(value)
    return str(value)


class Recorder:
    def __init__(self, out_dir: Path, params: P.Parameters, state: MechanicsState,
                 resume_rows: int | None = None, first_step: int = 0):
        """``resume_rows``: continue a run whose checkpoint had that many history rows (later rows are dropped);
        its fields then go to fields_from_step<first_step>.bp."""
        self.out_dir = Path(out_dir)
        self.comm = state.shell_mesh.comm
        self.root = self.comm.rank == 0
        self.state = state
        self.rows: list[dict] = []
        if resume_rows is not None:
            self.rows = self.comm.bcast(_read_rows(self.out_dir / "history.csv", resume_rows) if self.root else None)
        if self.root:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            write_atomic(self.out_dir / "config.toml", P.to_toml(params))
            self._history_file = open(self.out_dir / "history.csv", "w", newline="")
            self._history = csv.writer(self._history_file)
            self._history.writerow(HISTORY_COLUMNS)
            for row in self.rows:
                self._history.writerow([_cell(row.get(k)) for k in HISTORY_COLUMNS])
            self._history_file.flush()
        name = "fields.bp" if resume_rows is None else f"fields_from_step{first_step}.bp"
        self._fields = _FieldOutput(state, self.out_dir / name)

    def append(self, row: dict) -> None:
        self.rows.append(row)
        if self.root:
            self._history.writerow([_cell(row.get(k)) for k in HISTORY_COLUMNS])
            self._history_file.flush()

    def write_fields(self, time: float) -> None:
        self._fields.write(time)

    def finish(self, summary: dict) -> None:
        self._fields.close()
        if self.root:
            self._history_file.close()
            write_atomic(self.out_dir / "summary.json", json.dumps(summary, indent=2, default=float) + "\n")


#: Gauss points per direction of the projection's mass matrix: on 9-node cells phi_i phi_j |J| is of degree
#: 2 + 2 + 3 per direction, which 4 points integrate exactly (the stress-point rule makes Q2's matrix singular)
MASS_POINTS = 4


class StressPointProjection:
    """L2 projection of values q at the stress points onto the Lagrange space S of ``target``:

        t in S:  int t s dA = int q s dA   for all s in S

    with dA = dR dZ, the meridian plane ParaView shows (with the 2 x 2 stress points it returns fields bilinear
    in R, Z exactly on rectangles; a weight 2 pi R would only return 1 and Z).  ``source``: the Function of q
    (a quadrature space of ``stress_points``^2 Gauss points per cell); the right side is integrated on those
    points, the mass matrix with ``MASS_POINTS``^2 and factorised once.
    """

    def __init__(self, shell_mesh: ShellMesh, source: fem.Function, target: fem.Function, stress_points: int):
        S = target.function_space
        phi, s = ufl.TrialFunction(S), ufl.TestFunction(S)
        self.target = target
        self._mass = dolfinx.fem.petsc.assemble_matrix(fem.form(phi * s * shell_mesh.dx(None, MASS_POINTS)))
        self._mass.assemble()
        self._rhs_form = fem.form(source * s * shell_mesh.dx(None, stress_points))
        self._rhs = dolfinx.fem.petsc.create_vector(S)
        self._ksp = PETSc.KSP().create(shell_mesh.comm)
        self._ksp.setOperators(self._mass)
        self._ksp.setType("preonly")
        self._ksp.getPC().setType("lu")
        self._ksp.getPC().setFactorSolverType("mumps")

    def __call__(self) -> None:
        """Update ``target`` from the current values of ``source``."""
        with self._rhs.localForm() as local:
            local.set(0.0)
        dolfinx.fem.petsc.assemble_vector(self._rhs, self._rhs_form)
        self._rhs.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        self._ksp.solve(self._rhs, self.target.x.petsc_vec)
        self.target.x.scatter_forward()

    def destroy(self) -> None:
        self._ksp.destroy()
        self._mass.destroy()
        self._rhs.destroy()


class _FieldOutput:
    """Displacement interpolated and tau_1 projected onto Q2 Lagrange for VTX."""

    def __init__(self, state: MechanicsState, path: Path):
        msh = state.shell_mesh.mesh
        self.state = state
        self.displacement = fem.Function(fem.functionspace(msh, ("Lagrange", 2, (2,))), name="displacement")
        self.tau1 = fem.Function(fem.functionspace(msh, ("Lagrange", 2)), name="tau1")
        self._tau1_points = fem.Function(state.Q_scalar)
        self._project = StressPointProjection(state.shell_mesh, self._tau1_points, self.tau1,
                                              state.params.numerics.stress_points)
        self._writer = dolfinx.io.VTXWriter(msh.comm, str(path), [self.displacement, self.tau1], engine="BP4")

    def write(self, time: float) -> None:
        s = self.state
        self.displacement.interpolate(s.u_n)
        npts = s.Q_scalar.dofmap.dof_layout.num_dofs
        tau = s.tau_n.x.array.reshape(-1, npts, 4)
        self._tau1_points.x.array[:] = in_plane_principal(tau).max(axis=-1).ravel()
        self._project()
        self._writer.write(time)

    def close(self) -> None:
        self._writer.close()
        self._project.destroy()
