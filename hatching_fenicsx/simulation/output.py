"""The results contract of a run folder.

* ``config.toml``: the fully resolved parameters (``hatching run config.toml`` repeats the run)
* ``history.csv``: one row per accepted step, appended and flushed as the run goes
* ``summary.json``: counts, timings, termination reason, final state (written atomically); with the leak valve
  (mechanics/valve.py) ``valve_cycles``, each opening's open/close times [t_i and hours], V/V0 and pressure
  [E_i^a], and the stress tau_1 [E_i^a] that opened it (null without a valve)
* ``fields.bp``: VTX/ADIOS2 for ParaView (docs/paraview.md), every field at the Q2 Lagrange nodes of the
  reference mesh, written once (the mesh never moves: the deformation is the ``displacement`` field):

  ============================  =====================================================================
  ``displacement``              (u_r, u_z) [R_i], interpolated
  ``tau_rr`` ``tau_zz``         Kirchhoff stress components [E_i^a], L2 projections of the stress points
  ``tau_thetatheta`` ``tau_rz``
  ``tau1``                      max principal Kirchhoff stress [E_i^a] (of the in-plane pair and the hoop value)
  ``eps1``                      max principal logarithmic strain [-]
  ``stiffened``                 the stiffening flag of the stress points (0/1), projected and clipped to [0, 1]
  ``body``                      0 blastocyst, 1 zona (exact: the shells share no node)
  ``contact_pressure``          the springs' pressure (K/delta_n) <-g> [E_i^a] on each shell's interface nodes
                                (that of the nearest spring point of the shell's own pass), 0 elsewhere
  ``element_quality``           the worst quality (element_quality.py: min/max det J over a cell) of the cells
                                sharing the node [-]
  ``stability_mode``            the tangent's lowest mode of the last analysis (schemes/stability.py; max
                                |phi| = 1; zero when not analysed) [-]
  ============================  =====================================================================

  When: with ``run.output_interval`` > 0 at the times the runner asks for; with 0 (the default) at a recorded
  step only if V/V0 changed by more than ``FIELD_VOLUME_CHANGE`` or the time by ``FIELD_TIME_CHANGE`` t_i since
  the last written state (``FieldSchedule``); always at t = 0, at every snapshot and at the last state.
"""

from __future__ import annotations

import csv
import ctypes
import io
import json
import re
from pathlib import Path

import dolfinx.fem as fem
import dolfinx.fem.petsc
import dolfinx.io
import numpy as np
import ufl
from petsc4py import PETSc

from .. import parameters as P
from ..errors import DISK_FULL, InputFileError, OutputError, collectively
from ..files import free_space, write_atomic
from .field_names import BODY_IDS, FIELD_NAMES, STRESS_NAMES
from .history import HISTORY_COLUMNS, format_row, read_rows
from ..mechanics.element_quality import ElementQuality
from ..mechanics.mesh import ShellMesh
from ..mechanics.state import MechanicsState

def _read_rows(path: Path, count: int) -> list[dict]:
    """The first ``count`` rows of a history.csv as dicts of numbers (empty cells: NaN); InputFileError if the
    file has fewer rows or cannot be read (the folder is damaged)."""
    try:
        rows = read_rows(path, count)
    except (OSError, ValueError, TypeError) as exc:
        raise InputFileError(f"{path.parent} cannot be resumed: {path.name} cannot be read ({exc})") from None
    if len(rows) < count:
        raise InputFileError(f"{path.parent} cannot be resumed: {path.name} has {len(rows)} rows, the checkpoint "
                             f"needs {count} (the folder is damaged: the checkpoint alone cannot rebuild the history)")
    return rows


def _one_line(exc: BaseException) -> str:
    """An OSError as "file: reason"; another error as one plain line (of ADIOS2's coloured lines, what went
    wrong: "couldn't write to file F : errno = 28: No space left on device")."""
    if isinstance(exc, OSError) and exc.strerror:
        return f"{exc.filename}: {exc.strerror}" if exc.filename else exc.strerror
    text = " ".join(re.sub(r"\x1b\[[0-9;]*m", "", str(exc)).split())
    return text.rpartition("> : ")[2].removesuffix(": iostream error").strip() if "ADIOS2" in text else text


def _is_disk_full(exc: BaseException) -> bool:
    """Whether ``exc`` says the disk is full (an OSError's errno, or ADIOS2's "errno = 28" in its message)."""
    if isinstance(exc, OSError):
        return exc.errno in DISK_FULL
    return any(f"errno = {code}:" in str(exc) for code in DISK_FULL)


def _never_freed(obj) -> None:
    """Keep ``obj`` alive until the process ends: a VTX writer whose close failed would close again in its C++
    destructor, which throws there and aborts the process (std::terminate)."""
    ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))


#: free space [bytes] a run keeps on its disk for the final checkpoint, summary and pictures: fields are not
#: written below it (the run ends, "output error", before the disk is full)
FREE_SPACE_RESERVE = 200e6
#: free space [bytes] closing the fields file needs (ADIOS2 writes its metadata and profiling.json then); with
#: less it is left open: ADIOS2 would fail in C++, under MPI on one rank while the others wait in it for ever
FIELDS_CLOSE_ROOM = 1e6


def _all_ranks(comm, action) -> None:
    """Run ``action`` on this rank; if it fails on any rank, raise the same OutputError on every rank."""
    problem = None
    try:
        action()
    except (OSError, RuntimeError) as exc:
        problem = (_one_line(exc), getattr(exc, "disk_full", False) or _is_disk_full(exc))
    problems = [p for p in comm.allgather(problem) if p]
    if problems:
        raise OutputError(problems[0][0], disk_full=any(full for _, full in problems))


class Recorder:
    """The results contract of a run folder (module docstring): config.toml, history.csv, fields, summary.json."""
    def __init__(self, out_dir: Path, params: P.Parameters, state: MechanicsState,
                 resume_rows: int | None = None, first_step: int = 0, interface=None, mode=None):
        """``resume_rows``: continue a run whose checkpoint had that many history rows (later rows are dropped,
        history.csv is rewritten by write-and-rename); its fields then go to fields_from_step<first_step>.bp.
        ``interface``: the contact springs, whose pressure is written with the fields (None: no zona);
        ``mode``: the Function of the tangent's lowest mode (None: not analysed)."""
        self.out_dir = Path(out_dir)
        self.comm = state.shell_mesh.comm
        self.root = self.comm.rank == 0
        self.state = state
        self.rows: list[dict] = []
        if resume_rows is not None:
            self.rows = collectively(self.comm, lambda: _read_rows(self.out_dir / "history.csv", resume_rows))
        self._history_file = None
        _all_ranks(self.comm, lambda: self._open_history(params) if self.root else None)
        self.fields_name = "fields.bp" if resume_rows is None else f"fields_from_step{first_step}.bp"
        self._fields = _FieldOutput(state, self.out_dir / self.fields_name, interface, mode)
        self.schedule = FieldSchedule(params.run.output_interval)

    def _open_history(self, params: P.Parameters) -> None:
        """config.toml, then history.csv with the rows kept so far (written in full, renamed, reopened)."""
        self.out_dir.mkdir(parents=True, exist_ok=True)
        write_atomic(self.out_dir / "config.toml", P.to_toml(params))
        path = self.out_dir / "history.csv"
        text = io.StringIO(newline="")
        csv.writer(text).writerows([HISTORY_COLUMNS, *(format_row(row) for row in self.rows)])
        write_atomic(path, text.getvalue())
        self._history_file = open(path, "a", newline="")
        self._history = csv.writer(self._history_file)

    def _check_folder(self) -> None:
        """OutputError if the folder was removed or its disk is nearly full (checked before each write)."""
        if not self.out_dir.is_dir():
            raise OutputError(f"the output folder {self.out_dir} was removed")
        free = free_space(self.out_dir)
        if free < FREE_SPACE_RESERVE:
            raise OutputError(f"the disk of {self.out_dir} is nearly full ({free / 1e6:.0f} MB free, a run keeps "
                              f"{FREE_SPACE_RESERVE / 1e6:.0f} MB for its final writes)", disk_full=True)

    def append(self, row: dict) -> None:
        """Add a row to the history (flushed at once); OutputError on every rank if it cannot be written."""
        self.rows.append(row)

        def write():
            self._check_folder()
            self._history.writerow(format_row(row))
            self._history_file.flush()

        _all_ranks(self.comm, write if self.root else lambda: None)

    def write_fields(self, time: float, force: bool = False) -> bool:
        """Write the committed state at ``time`` to the fields file if the schedule says so (``force``, e.g. at
        a snapshot: unless that time is written already).  Returns whether it wrote.  All ranks decide alike:
        the rows are the same on every rank."""
        row = self.rows[-1] if self.rows and self.rows[-1]["time"] == time else None
        volume_ratio = row["volume_ratio"] if row is not None else None
        force = force or row is None
        if not self.schedule.due(time, volume_ratio, force):
            return False
        _all_ranks(self.comm, self._check_folder if self.root else lambda: None)
        _all_ranks(self.comm, lambda: self._fields.write(time))
        self.schedule.written(time, volume_ratio)
        return True

    def finish(self, summary: dict, failed_output: bool = False) -> dict[str, str]:
        """Write the last recorded state's fields if they are not written yet (not after an output error),
        close the files, write summary.json (with ``fields``: the file and how many states it holds) and, if
        the folder was removed or a write failed during the run, history.csv (every row) and config.toml again.
        Every write is tried (a full disk may refuse some); returns what could not be written and why, the same
        on every rank (empty: everything was)."""
        lost = {}
        if self.rows and not failed_output:
            try:
                self.write_fields(self.rows[-1]["time"], force=True)
            except OutputError as exc:
                lost["the last fields"] = str(exc)
        summary["fields"] = {"file": self.fields_name, "steps": len(self.schedule.times),
                             "policy": self.schedule.policy()}
        removed, room = collectively(self.comm, lambda: (not (self.out_dir / "history.csv").is_file(),
                                                         free_space(self.out_dir) >= FIELDS_CLOSE_ROOM))
        try:  # ADIOS2 writes its metadata into the folder on closing: it must exist (again)
            _all_ranks(self.comm, lambda: (self.out_dir / self.fields_name).mkdir(parents=True, exist_ok=True)
                       if self.root else None)
            _all_ranks(self.comm, lambda: self._fields.close(abandon=not room))
            if not room:
                raise OutputError(f"less than {FIELDS_CLOSE_ROOM / 1e6:g} MB free", disk_full=True)
        except OutputError as exc:
            lost[f"{self.fields_name} (not closed: its last states may be unreadable)"] = str(exc)
        if self.root:
            try:
                self._history_file.close()
                if removed or failed_output:  # the rows a failed write or a removed folder left out
                    self._open_history(self.state.params)
                    self._history_file.close()
            except OSError as exc:
                lost["the last rows of history.csv"] = _one_line(exc)
            try:
                write_atomic(self.out_dir / "summary.json", json.dumps(summary, indent=2, default=float) + "\n")
            except OSError as exc:
                lost["summary.json"] = _one_line(exc)
        return collectively(self.comm, lambda: lost)


#: with run.output_interval = 0: write the fields when V/V0 changed by more than this fraction since the last
#: written state ...
FIELD_VOLUME_CHANGE = 0.02
#: ... or when this much time [t_i] has passed
FIELD_TIME_CHANGE = 1.0


class FieldSchedule:
    """Which calls of ``Recorder.write_fields`` write.

    ``output_interval`` > 0: the runner calls at its output times, snapshots and the end, and every call
    writes.  0: the runner calls at every recorded step, and a call writes when V/V0 changed by more than
    ``volume_change`` (relative) or the time by at least ``time_change`` since the last written state, or
    when forced (t = 0, snapshots, the end).  Never twice at the same time.
    """

    def __init__(self, output_interval: float, volume_change: float = FIELD_VOLUME_CHANGE,
                 time_change: float = FIELD_TIME_CHANGE):
        self.every_call = output_interval > 0
        self.volume_change, self.time_change = volume_change, time_change
        self.times: list[float] = []  #: the times written
        self._last_volume: float | None = None

    def due(self, time: float, volume_ratio: float | None, force: bool = False) -> bool:
        """Whether the fields at ``time`` [t_i] (with V/V0 ``volume_ratio``) are to be written."""
        if self.times and time == self.times[-1]:
            return False
        if force or self.every_call or not self.times or volume_ratio is None or self._last_volume is None:
            return True
        changed = abs(volume_ratio / self._last_volume - 1.0) > self.volume_change
        return changed or time - self.times[-1] >= self.time_change * (1 - 1e-9)

    def written(self, time: float, volume_ratio: float | None) -> None:
        """Note that the fields at ``time`` were written."""
        self.times.append(time)
        self._last_volume = volume_ratio

    def policy(self) -> str:
        """The schedule in words, for summary.json."""
        if self.every_call:
            return "run.output_interval, snapshots, last state"
        return (f"V/V0 change > {100 * self.volume_change:g} % or time >= {self.time_change:g} t_i, "
                "t = 0, snapshots, last state")


#: Gauss points per direction of the projection's mass matrix: on 9-node cells phi_i phi_j |J| is of degree
#: 2 + 2 + 3 per direction, which 4 points integrate exactly (the stress-point rule makes Q2's matrix singular)
MASS_POINTS = 4


class StressPointProjection:
    """L2 projection of values q at the stress points onto the Lagrange space S of ``target``:

        t in S:  int t s dA = int q s dA   for all s in S

    with dA = dR dZ, the meridian plane ParaView shows (with the 2 x 2 stress points it returns fields bilinear
    in R, Z exactly on rectangles; a weight 2 pi R would only return 1 and Z).  ``source``: the Function of q
    (a quadrature space of ``stress_points``^2 Gauss points per cell); the right side is integrated on those
    points, the mass matrix with ``MASS_POINTS``^2 and factorised once.  ``source`` and ``target`` may be
    equally long lists (several fields onto one space S: one matrix, one factorisation, a solve each).
    """

    def __init__(self, shell_mesh: ShellMesh, source, target, stress_points: int):
        self.sources = list(source) if isinstance(source, (list, tuple)) else [source]
        self.targets = list(target) if isinstance(target, (list, tuple)) else [target]
        if len(self.sources) != len(self.targets):
            raise ValueError(f"{len(self.sources)} sources for {len(self.targets)} targets")
        S = self.targets[0].function_space
        if any(t.function_space != S for t in self.targets):
            raise ValueError("every target of one projection must be on the same space")
        phi, s = ufl.TrialFunction(S), ufl.TestFunction(S)
        self.target = self.targets[0]
        self._mass = dolfinx.fem.petsc.assemble_matrix(fem.form(phi * s * shell_mesh.dx(None, MASS_POINTS)))
        self._mass.assemble()
        self._rhs_forms = [fem.form(q * s * shell_mesh.dx(None, stress_points)) for q in self.sources]
        self._rhs = dolfinx.fem.petsc.create_vector(S)
        self._ksp = PETSc.KSP().create(shell_mesh.comm)
        self._ksp.setOperators(self._mass)
        self._ksp.setType("preonly")
        self._ksp.getPC().setType("lu")
        self._ksp.getPC().setFactorSolverType("mumps")

    def __call__(self) -> None:
        """Update every target from the current values of its source."""
        for form, target in zip(self._rhs_forms, self.targets):
            with self._rhs.localForm() as local:
                local.set(0.0)
            dolfinx.fem.petsc.assemble_vector(self._rhs, form)
            self._rhs.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
            self._ksp.solve(self._rhs, target.x.petsc_vec)
            target.x.scatter_forward()

    def destroy(self) -> None:
        """Free the PETSc objects of the projection."""
        self._ksp.destroy()
        self._mass.destroy()
        self._rhs.destroy()


def _nearest_spring_points(state: MechanicsState, S, interface) -> dict:
    """Per shell: the dofs of the Q2 space S on its interface and, for each, the nearest of the shell's spring
    points (reference positions; the pressures of ``PenaltyInterface.contact_pressures`` are in that order)."""
    sm = state.shell_mesh
    X = S.tabulate_dof_coordinates()[:, :2]
    out = {}
    for body, tag in (("blastocyst", "interface_blastocyst"), ("zona", "interface_zona")):
        dofs = fem.locate_dofs_topological(S, 1, sm.facets(tag))
        points = interface.surfaces[body].points_X
        distance = np.linalg.norm(X[dofs, None, :] - points[None, :, :], axis=-1)
        out[body] = (dofs, distance.argmin(axis=1) if len(points) else np.zeros(0, int))
    return out


class _FieldOutput:
    """The fields of ``FIELD_NAMES`` at the Q2 Lagrange nodes (one space, one VTX writer, the mesh written once).

    The displacement is interpolated; every stress-point field (the four stress components, tau_1, the max
    principal log strain of u_n, the stiffening flag) is L2-projected by one ``StressPointProjection``."""

    def __init__(self, state: MechanicsState, path: Path, interface=None, mode=None):
        msh = state.shell_mesh.mesh
        self.state, self.interface, self.mode = state, interface, mode
        S = fem.functionspace(msh, ("Lagrange", 2))
        self.displacement = fem.Function(fem.functionspace(msh, ("Lagrange", 2, (2,))), name="displacement")
        self.stress = [fem.Function(S, name=name) for name in STRESS_NAMES]
        self.tau1 = fem.Function(S, name="tau1")
        self.eps1 = fem.Function(S, name="eps1")
        self.stiffened = fem.Function(S, name="stiffened")
        self.body = fem.Function(S, name="body")
        for body, value in BODY_IDS.items():
            cells = state.shell_mesh.cells(body)  # owned and ghost cells: their dofs, ghosts included
            self.body.x.array[S.dofmap.list[cells].ravel()] = value
        self.contact_pressure = fem.Function(S, name="contact_pressure")
        self._pressure_nodes = _nearest_spring_points(state, S, interface) if interface is not None else {}
        self.element_quality = fem.Function(S, name="element_quality")
        self._quality = ElementQuality(state)
        tdim = msh.topology.dim
        self._local_cells = np.arange(msh.topology.index_map(tdim).size_local + msh.topology.index_map(tdim).num_ghosts,
                                      dtype=np.int32)
        self._cell_dofs = S.dofmap.list[self._local_cells]
        self.stability_mode = fem.Function(self.displacement.function_space, name="stability_mode")
        self.functions = [self.displacement, *self.stress, self.tau1, self.eps1, self.stiffened, self.body,
                          self.contact_pressure, self.element_quality, self.stability_mode]
        assert tuple(f.name for f in self.functions) == FIELD_NAMES
        projected = [*self.stress, self.tau1, self.eps1, self.stiffened]
        self._points = [fem.Function(state.stress_points.Q_scalar) for _ in projected]
        self._project = StressPointProjection(state.shell_mesh, self._points, projected,
                                              state.params.numerics.stress_points)
        self._writer = dolfinx.io.VTXWriter(msh.comm, str(path), self.functions, engine="BP4",
                                            mesh_policy=dolfinx.io.VTXMeshPolicy.reuse)

    def update(self) -> None:
        """Every field from the committed state (``write`` calls it)."""
        s, sp = self.state, self.state.stress_points
        self.displacement.interpolate(s.u_n)
        tau = sp.stress_values()
        for k in range(4):
            self._points[k].x.array[:] = tau[..., k].ravel()
        self._points[4].x.array[:] = sp.tau1().ravel()
        self._points[5].x.array[:] = sp.max_log_strain().ravel()
        self._points[6].x.array[:] = sp.stiff_n.x.array
        self._project()
        np.clip(self.stiffened.x.array, 0.0, 1.0, out=self.stiffened.x.array)
        quality, _ = self._quality.cell_values(self._local_cells)
        self.element_quality.x.array[:] = np.inf
        np.minimum.at(self.element_quality.x.array, self._cell_dofs, quality[:, None])
        if self.mode is not None:
            self.stability_mode.interpolate(self.mode)
        if self._pressure_nodes:
            pressures = self.interface.contact_pressures()
            for body, (dofs, points) in self._pressure_nodes.items():
                if body in pressures:
                    self.contact_pressure.x.array[dofs] = pressures[body][1][points]

    def write(self, time: float) -> None:
        self.update()
        self._writer.write(time)

    def close(self, abandon: bool = False) -> None:
        """Close the VTX writer (ADIOS2 writes its metadata then) and free the projection's solver (collective).
        A writer that cannot be closed (a full disk) raises RuntimeError; ``abandon``: the writer is not closed
        (no room on the disk for it: every rank alike).  Either is never freed (``_never_freed``)."""
        try:
            if abandon:
                _never_freed(self._writer)
                return
            try:
                self._writer.close()
            except RuntimeError:
                _never_freed(self._writer)
                raise
        finally:
            self._project.destroy()
