"""One run from parameters to a results folder: the time loop around a Simulation (history rows, fields, snapshots,
checkpoints, interruption, summary and picture) and its termination.

Termination reasons (``summary.json`` ``termination``) and whether they are
physical stops (``status`` "finished") or numerical failures ("failed"):

* finished: "end time reached", "end pressure reached", "end volume reached", "end of volume table reached",
  "step limit reached", "tau1 limit in <body>" (tau_1 above ``tau1_limit`` x the
  shell's current E, where the publication's calculations failed), "escaped" (``run.stop_when_escaped``:
  the blastocyst separated from the zona, touching it at most at its rim: events.released)
* failed: "element folded (...)" (the worst element's quality at or below ``numerics.quality_limit``: the mesh no
  longer represents the body), "unphysical state at t = ...: <why>" (plausibility.py: the shells hold more
  energy than the pressure gave them, or the cavity shrank under a rising pressure), "time step below dt_min
  (<last reason>)", "stalled (...)" (``numerics.stall_steps`` steps advanced the time by less than the scheme's
  threshold: ``numerics.stall_time`` for the implicit scheme, 1 % of the reference mesh's stable step per step
  for the explicit one), "output error: ..." (the folder removed, the disk nearly full or full, a write refused;
  what was computed is kept where it can still be written, what could not be is named in one error line)
* interrupted: "interrupted" (SIGINT or SIGTERM; a checkpoint is written, ``--resume`` continues)
"""

from __future__ import annotations

import logging
import math
import signal
import threading
import time
import uuid
from dataclasses import asdict, dataclass
from dataclasses import field as dataclass_field
from pathlib import Path

from mpi4py import MPI

from .. import parameters as P
from ..errors import EXIT_INTERRUPTED, EXIT_NUMERICAL_FAILURE, OutputError, collectively
from ..mechanics import mesh as M
from . import checkpoint
from .events import detect
from .history import history_curve
from .output import Recorder
from .pictures import pv_picture
from .plausibility import Plausibility
from .progress import Progress
from .run_log import run_log
from .simulation import Simulation, StepFailure

log = logging.getLogger(__name__)

#: a meshed opening angle further than this from the requested one is warned about [degrees]
THETA0_TOLERANCE = 0.1
#: exit status of the command line for each status of a run (a physical stop is a success)
EXIT_STATUS = {"finished": 0, "failed": EXIT_NUMERICAL_FAILURE, "interrupted": EXIT_INTERRUPTED}


@dataclass
class RunResult:
    """A run's outcome: status, termination reason, the history rows and summary.json's content."""
    status: str  #: "finished", "failed" or "interrupted"
    termination: str
    history: list[dict]
    summary: dict

    @property
    def exit_status(self) -> int:
        """The command line's exit status of this outcome (0 finished, 3 failed, 4 interrupted)."""
        return EXIT_STATUS[self.status]


@dataclass
class LoopState:
    """The time loop's own state (checkpointed with the fields; the clock is the Simulation's)."""

    rejected_here: int = 0  #: rejected trials since the last history row
    last_row_time: float = 0.0
    next_output: float = 0.0
    pending_snapshots: list = dataclass_field(default_factory=list)  #: V/V0 values still to draw
    pending_snapshot_times: list = dataclass_field(default_factory=list)  #: times [t_i] still to draw (must-hit)
    wall_before: float = 0.0  #: wall seconds of the run's earlier sessions (before a resume)
    stall_window: tuple[int, float] = (0, 0.0)  #: (step, time [t_i]) where the stall detector's window began
    run_id: str = ""  #: identity of the run, kept across resumes (checkpoint.identity)


def _stalled(numerics: P.Numerics, loop: LoopState, sim: Simulation) -> str | None:
    """The stall detector: a failure reason once ``stall_steps`` accepted steps advanced the time by less
    than the scheme's ``stall_threshold`` (checked once per window of steps), else None."""
    step0, t0 = loop.stall_window
    if sim.steps - step0 < numerics.stall_steps:
        return None
    loop.stall_window = (sim.steps, sim.t)
    threshold, rule = sim.scheme.stall_threshold(numerics)
    if sim.t - t0 < threshold:
        return (f"stalled ({sim.steps - step0} steps advanced t by {sim.t - t0:.3g} t_i, less than "
                f"{threshold:.3g} t_i: {rule})")
    return None


class _Interruption:
    """SIGINT/SIGTERM set a flag; the loop stops after the current step (all ranks together).  Installed for
    the whole run, so that a signal during set-up or a second one during the final writes loses nothing."""

    def __init__(self, comm):
        self.comm, self.flag, self._previous = comm, False, {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame):
        if self.flag:
            log.warning("already stopping: the checkpoint, summary and pictures are being written")
        self.flag = True

    def requested(self) -> bool:
        return self.comm.allreduce(self.flag, MPI.LOR)

    def __exit__(self, *exc):
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


@dataclass
class _Options:
    """What ``run`` was asked besides the parameters (see its docstring)."""
    progress: bool | None = None
    on_step: object = None
    snapshots: tuple[float, ...] = ()
    snapshot_pressures: tuple[float, ...] = ()
    snapshot_last: bool = False
    resume: bool = False


def run(params: P.Parameters, out_dir: Path, comm: MPI.Comm = MPI.COMM_WORLD,
        progress: bool | None = None, sim: Simulation | None = None, on_step=None,
        snapshots: tuple[float, ...] = (), snapshot_pressures: tuple[float, ...] = (),
        snapshot_last: bool = False, resume: bool = False) -> RunResult:
    """Run to a stopping criterion, writing the results contract into ``out_dir``.

    ``sim``: a fresh :class:`Simulation` of ``params`` to use (it is left in the final state, open: close it,
    or use it in a ``with`` block, to free it); without, the run's own is closed at the end;
    ``on_step(sim, row)``: called after every recorded step; ``snapshots``: V/V0 values at which
    to draw snapshot_XXX.png and write the fields (the first recorded step at or beyond each);
    ``snapshot_pressures``: p values [E_i^a] at which to do the same (the stepper lands on them);
    ``snapshot_last``: draw the last accepted state as well (where the run ended);
    ``resume``: continue from the checkpoint in ``out_dir`` (see checkpoint.py).
    The package's log of the run goes to ``out_dir/run.log`` too (run_log.py).
    A run checkpoints every ``run.checkpoint_steps`` steps and ``run.checkpoint_minutes``
    minutes, and when it ends; SIGINT/SIGTERM end it after the current step ("interrupted").
    """
    options = _Options(progress, on_step, snapshots, snapshot_pressures, snapshot_last, resume)
    with _Interruption(comm) as interruption, run_log(out_dir, comm.rank, resume):
        job = _Run(params, Path(out_dir), comm, sim, options, interruption)
        result = job.to_the_end()
    if sim is None:  # the run's own Simulation is freed with it (Simulation.close, every rank together)
        job.sim.close()
    return result


class _Run:
    """One call of :func:`run`: the Simulation stepped by a loop that records, draws and checkpoints."""

    def __init__(self, params: P.Parameters, out_dir: Path, comm: MPI.Comm, sim: Simulation | None,
                 options: _Options, interruption: _Interruption):
        self.wall_start = time.perf_counter()
        self.params, self.out_dir, self.comm, self.options, self.interruption = \
            params, out_dir, comm, options, interruption
        self.title = f"{params.name} [{params.run.scheme}]"
        self.sim = sim = sim if sim is not None else Simulation(params, comm)
        self._log_mesh()
        drive, r = sim.drive, params.run
        snapshot_times = [drive.time_at_pressure(p) for p in options.snapshot_pressures]
        self.loop = LoopState(next_output=r.output_interval, pending_snapshots=sorted(options.snapshots),
                              pending_snapshot_times=sorted(t for t in snapshot_times if t is not None),
                              run_id=collectively(comm, lambda: uuid.uuid4().hex))
        previous_rows = None
        if options.resume:
            meta = sim.restore(out_dir)
            self.loop = LoopState(**{k: v for k, v in meta["loop"].items() if k in LoopState.__dataclass_fields__})
            previous_rows = meta["history_rows"]
        self.recorder = Recorder(out_dir, params, sim.state, resume_rows=previous_rows, first_step=sim.steps,
                                 interface=sim.interface,
                                 mode=sim.stability.mode if sim.stability is not None else None)
        self.history_interval = r.history_interval or sim.scheme.history_interval
        self.row = self._first_row()
        self.display = Progress(comm, self.title, options.progress, sim.end_time, params.run.volume_end, self.row)
        self.plausibility = Plausibility(params)
        self.renderer = None
        if self.loop.pending_snapshots or self.loop.pending_snapshot_times or options.snapshot_last:
            from .snapshots import SnapshotRenderer

            self.renderer = SnapshotRenderer(sim, out_dir)
        self.last_checkpoint = (sim.steps, time.perf_counter())

    def _log_mesh(self) -> None:
        sim, params = self.sim, self.params
        theta0 = sim.shell_mesh.theta0_deg
        if params.geometry.with_zona and abs(theta0 - params.geometry.theta0) > THETA0_TOLERANCE:
            log.warning("%s: the mesh opens the zona at theta0 = %.3f deg (a whole number of meridian elements), "
                        "not the requested geometry.theta0 = %g deg", params.name, theta0, params.geometry.theta0)
        softest = P.penalty_range(params)[0]
        if params.geometry.with_zona and params.contact.penalty < softest:
            log.warning("%s: contact.penalty = %g is below %.3g E_i^a/R_i, the zona's membrane stiffness "
                        "(E h / R_s^2): the shells overlap by more than the zona expands", params.name,
                        params.contact.penalty, softest)
        log.info("%s: %d cells, %d dofs, meshed theta0 = %.3f deg", self.title,
                 sim.shell_mesh.mesh.topology.index_map(2).size_global, sim.state.num_dofs(), theta0)

    def _first_row(self) -> dict:
        """The row the loop starts from: t = 0 (recorded, with its fields), or a resumed run's last row."""
        if self.options.resume:
            row = self.recorder.rows[-1]
            row["tau1_ratio"] = self.sim.observe()["tau1_ratio"]
            return row
        row = self.sim.observe()
        self.recorder.append(row)
        self.recorder.write_fields(0.0)
        return row

    def to_the_end(self) -> RunResult:
        """Step until an end criterion, a failure or an interruption; then the final writes."""
        status, output_failed, lost = "finished", False, {}
        try:
            status, termination = self._steps()
            self._final_outputs(status)
        except OutputError as exc:
            self.display.close()
            status, termination, output_failed = "failed", f"output error: {exc}", True
        try:
            self._checkpoint()
        except OutputError as exc:
            lost["the checkpoint"] = str(exc)
        return self._finish(status, termination, output_failed, lost)

    def _steps(self) -> tuple[str, str]:
        """(status, termination) of the time loop."""
        sim, loop, r = self.sim, self.loop, self.params.run
        while (termination := sim.stop_reason(self.row if sim.steps else None)) is None:
            if self.interruption.requested():
                return "interrupted", "interrupted"
            output_times = [loop.next_output] if r.output_interval > 0 else []
            try:
                step = sim.step(output_times + loop.pending_snapshot_times)
            except StepFailure as failure:
                loop.rejected_here += failure.rejected
                return "failed", str(failure)
            loop.rejected_here += step.rejected
            if (stall := _stalled(self.params.numerics, loop, sim)) is not None:
                return "failed", stall
            snapshot_time = bool(loop.pending_snapshot_times) and sim.t >= loop.pending_snapshot_times[0] * (1 - 1e-12)
            if (sim.t - loop.last_row_time >= self.history_interval * (1 - 1e-9) or snapshot_time
                    or step.valve_switched or sim.stop_reason() is not None):
                self._record(step.dt, step.newton_iterations)
                if (diagnosis := self.plausibility.check(self.row)) is not None:
                    return "failed", diagnosis
        return "finished", termination

    def _record(self, dt: float, newton_iterations: int) -> None:
        """The history row of the step just accepted, and the snapshot, fields and checkpoint that fall due."""
        sim, loop, r = self.sim, self.loop, self.params.run
        with sim.timings("observe"):
            self.row = row = sim.observe(dt, newton_iterations, loop.rejected_here)
        self.recorder.append(row)
        loop.rejected_here, loop.last_row_time = 0, sim.t
        self.display.update(row)
        if self.options.on_step is not None:
            self.options.on_step(sim, row)
        if _snapshot_due(loop, row):
            self.renderer.render(row)
            self.recorder.write_fields(sim.t, force=True)
        if r.output_interval == 0 or sim.t >= loop.next_output * (1 - 1e-9):
            self.recorder.write_fields(sim.t)
            while r.output_interval > 0 and loop.next_output <= sim.t * (1 + 1e-9):
                loop.next_output += r.output_interval
        steps_since, since = sim.steps - self.last_checkpoint[0], time.perf_counter() - self.last_checkpoint[1]
        # one decision for all ranks: their clocks differ; the first one early (a kill then leaves something
        # to resume)
        due = steps_since >= r.checkpoint_steps or since >= 60 * r.checkpoint_minutes
        if self.comm.allreduce(due or self.last_checkpoint[0] == 0, MPI.LOR):
            self._checkpoint()
            self.last_checkpoint = (sim.steps, time.perf_counter())

    def _final_outputs(self, status: str) -> None:
        """The last accepted state's row (if it has none yet), the last snapshot and the fields."""
        self.display.close()
        sim = self.sim
        if self.recorder.rows[-1]["step"] != sim.steps:
            self.recorder.append(sim.observe(0.0, 0, self.loop.rejected_here))
        if self.options.snapshot_last:
            self.renderer.render(self.recorder.rows[-1])
        if self.params.run.output_interval > 0 or status != "finished":
            self.recorder.write_fields(sim.t)

    def _checkpoint(self) -> None:
        """The fields, the simulation's and the loop's state, the run's identity and the history's length."""
        wall = self.loop.wall_before + time.perf_counter() - self.wall_start
        self.sim.checkpoint(self.out_dir, {**checkpoint.identity(self.params, self.loop.run_id),
                                           "loop": asdict(self.loop) | {"wall_before": wall},
                                           "history_rows": len(self.recorder.rows)})

    def _finish(self, status: str, termination: str, output_failed: bool, lost: dict[str, str]) -> RunResult:
        """summary.json (with the events and snapshots), pv.png and the closing log line; ``lost``: what could
        not be written so far and why (with what the final writes cannot write: one error line; a run that
        had finished then fails, "output error")."""
        status, termination = _lost_writes_fail(status, termination, lost)
        sim, params, rows = self.sim, self.params, self.recorder.rows
        wall = self.loop.wall_before + time.perf_counter() - self.wall_start
        summary = _summary(sim, params, status, termination, rows, wall)
        summary["run_id"] = self.loop.run_id
        summary["events"] = detect(rows)
        summary["snapshots"] = self.renderer.drawn if self.renderer is not None else []
        summary["valve_cycles"] = _valve_cycles(sim, params)
        lost |= self.recorder.finish(summary, output_failed)
        pdot = params.loading.pdot
        if self.comm.rank == 0 and not output_failed and not lost:
            try:
                pv_picture([history_curve(rows, self.title, summary["events"])], self.out_dir / "pv.png",
                           f"{self.title}: {termination}",
                           hours_per_pressure=P.hours(1.0, params.units) / pdot
                           if pdot > 0 and sim.drive.prescribed_pressure else None)
            except OSError as exc:
                lost["pv.png"] = exc.strerror
        status, termination = _lost_writes_fail(status, termination, lost)
        summary.update(status=status, termination=termination)  # (summary.json, if written, may say finished)
        if output_failed or lost:
            log.error("%s: %s%s", params.name, termination, f"; not written: {', '.join(lost)}" if lost else "")
        log.info("%s: %s after %d steps (%d rejected), t = %.4g, p = %.5g, V/V0 = %.4f, %.1f s", self.title,
                 termination, sim.steps, sim.controller.rejected, sim.t, rows[-1]["pressure"],
                 rows[-1]["volume_ratio"], summary["wall_seconds"])
        return RunResult(status, termination, rows, summary)


def _lost_writes_fail(status: str, termination: str, lost: dict[str, str]) -> tuple[str, str]:
    """(status, termination) once ``lost`` writes could not be made: a finished run has failed, "output error"."""
    if lost and status == "finished":
        return "failed", f"output error: {next(iter(lost.values()))}"
    return status, termination


def _snapshot_due(loop: LoopState, row: dict) -> bool:
    """Whether the recorded row reaches the next requested V/V0 or snapshot time (those are then done)."""
    due = False
    while loop.pending_snapshots and row["volume_ratio"] >= loop.pending_snapshots[0]:
        loop.pending_snapshots.pop(0)
        due = True
    while loop.pending_snapshot_times and row["time"] >= loop.pending_snapshot_times[0] * (1 - 1e-12):
        loop.pending_snapshot_times.pop(0)
        due = True
    return due


def _valve_cycles(sim: Simulation, params: P.Parameters) -> list[dict] | None:
    """The leak valve's cycles (mechanics/valve.py) with their times in hours too (None: no valve)."""
    if sim.drive.valve is None:
        return None
    return [{**asdict(c), "open_hours": P.hours(c.open_time, params.units),
             "close_hours": P.hours(c.close_time, params.units) if c.close_time is not None else None}
            for c in sim.drive.valve.cycles]


def _worst_element(rows: list[dict]) -> dict | None:
    """The recorded state of the lowest element quality (element_quality.py): where and when (None: no row
    measured it)."""
    measured = [r for r in rows if math.isfinite(r.get("element_quality", math.nan))]
    if not measured:
        return None
    row = min(measured, key=lambda r: r["element_quality"])
    body, polar = row.get("element_quality_at", (None, math.nan))
    return {"quality": row["element_quality"], "smallest_angle_deg": row["smallest_angle"], "body": body,
            "polar_angle_deg": polar, **{k: row[k] for k in ("step", "time", "hours", "pressure", "volume_ratio")}}


def provenance(comm: MPI.Comm) -> dict:
    """What produced a run: package, DOLFINx and PETSc versions, command line, date (UTC), host, MPI ranks."""
    import datetime
    import platform
    import sys

    import dolfinx
    from petsc4py import PETSc

    from ..version import __version__

    return {"hatching_fenicsx": __version__, "dolfinx": dolfinx.__version__,
            "petsc": ".".join(map(str, PETSc.Sys.getVersion())), "python": platform.python_version(),
            "command": " ".join(sys.argv), "date_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "host": platform.node(), "mpi_ranks": comm.size}


def _summary(sim: Simulation, params: P.Parameters, status: str, termination: str, rows: list[dict], wall: float) -> dict:
    """summary.json's content (module docstring of output.py) but for the events and snapshots."""
    info = M.summary(sim.shell_mesh)
    last = rows[-1]
    return {
        "case": params.name,
        "scheme": params.run.scheme,
        "provenance": provenance(sim.shell_mesh.comm),
        "status": status,
        "termination": termination,
        "cells": info["cells"],
        "theta0_deg": info["theta0_deg"],
        "theta0_requested_deg": params.geometry.theta0,
        "dofs": sim.state.num_dofs(),
        "mpi_ranks": sim.shell_mesh.comm.size,
        "steps": last["step"],
        "rejected_steps": sim.controller.rejected,
        "rejections": sim.controller.rejections,
        "newton_iterations": sim.scheme.newton_iterations,
        "full_newton_retries": sim.scheme.full_newton_retries,
        "residual_assemblies": sim.scheme.residual_assemblies,
        "wall_seconds": wall,
        "timings": sim.timings.as_dict(),
        "worst_element": _worst_element(rows),
        "final": {"time": last["time"], "hours": last["hours"], "pressure": last["pressure"],
                  "volume_ratio": last["volume_ratio"], "tau1_max": last["tau1_max"],
                  **{k: last[k] for k in ("pressure_kPa", "cavity_volume_pL", "blastocyst_diameter_um") if k in last},
                  # reference polar angle from +z [deg] of each body's tau_1 maximum (0: the north pole)
                  "tau1_at_deg": {b: math.degrees(math.atan2(R, Z)) for b, (R, Z) in last.get("tau1_at", {}).items()}},
    }
