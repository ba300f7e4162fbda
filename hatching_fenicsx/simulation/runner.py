"""One run from parameters to a results folder: mesh, scheme, adaptive time loop, stopping, outputs.

Termination reasons (``summary.json`` ``termination``) and whether they are
physical stops (``status`` "finished") or numerical failures ("failed"):

* finished: "end time reached", "end pressure reached", "end volume reached", "end of volume table reached",
  "step limit reached", "tau1 limit in <body>" (tau_1 above ``tau1_limit`` x the
  shell's current E, where the publication's calculations failed)
* failed: "time step below dt_min (<last reason>)", "stalled (...)" (``numerics.stall_steps`` steps advanced
  the time by less than ``numerics.stall_time``), "output error: ..." (the folder removed, the disk nearly
  full, a write refused; what was computed is kept where it can still be written)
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

from . import checkpoint
from ..mechanics import mesh as M
from .. import parameters as P
from ..schemes import solver_options
from ..mechanics.forms import VirtualWork
from .history import history_curve
from .events import detect
from ..schemes.explicit import ExplicitScheme
from ..schemes.implicit import ImplicitScheme
from ..mechanics.observables import Observables
from .output import OutputError, Recorder
from .pictures import pv_picture
from .progress import Progress
from ..mechanics.state import MechanicsState
from ..schemes.stepping import StepController
from ..timing import Timings

log = logging.getLogger(__name__)

SCHEMES = {"implicit": ImplicitScheme, "explicit": ExplicitScheme}
#: a step may pass run.volume_end by this fraction of it; beyond, it is redone shorter, aiming at half of it
#: past the end volume (secant in time), so that a run ends at or just above run.volume_end
VOLUME_TOLERANCE = 1e-4
#: a meshed opening angle further than this from the requested one is warned about [degrees]
THETA0_TOLERANCE = 0.1


@dataclass
class RunResult:
    """A run's outcome: status, termination reason, the history rows and summary.json's content."""
    status: str  #: "finished" or "failed"
    termination: str
    history: list[dict]
    summary: dict


class Simulation:
    """Everything a run needs, built once (forms compiled once per run)."""

    def __init__(self, params: P.Parameters, comm: MPI.Comm = MPI.COMM_WORLD):
        self.params = params
        self.timings = Timings()
        solver_options.check(params)
        with self.timings("setup"):
            self.shell_mesh = M.create(params, comm)
            self.state = MechanicsState(self.shell_mesh, params)
            self.forms = VirtualWork(self.state)
            self.observables = Observables(self.state, self.forms)
            self.interface = None
            if params.geometry.with_zona:
                from ..mechanics.contact import PenaltyInterface

                self.interface = PenaltyInterface(self.state, self.timings)
            self.scheme = SCHEMES[params.run.scheme](self.state, self.forms, self.observables, self.interface, self.timings)
        self.stress_work = 0.0
        self.drive = self.scheme.drive

    def pressure(self, t: float) -> float:
        """Cavity pressure of the committed state at time t [E_i^a]: prescribed, or the scheme's unknown."""
        return self.drive.pressure(t) if self.drive.prescribed_pressure else self.scheme.cavity_pressure

    def observe(self, step: int, t: float, dt: float, its: int, rejected: int) -> dict:
        """The history row of the committed state after ``step`` at time t [t_i] (dt, Newton iterations, rejections)."""
        p = self.params
        ob = self.observables
        row = {"step": step, "time": t, "hours": P.hours(t, p.units), "dt": dt,
               "pressure": self.pressure(t), "volume_ratio": ob.volume_ratio(),
               "newton_its": its, "rejected": rejected, "kinetic_energy": ob.kinetic_energy(),
               "stress_work": self.stress_work}
        extremes = {b: ob.extremes(b) for b in self.forms.bodies}
        for body in ("blastocyst", "zona"):
            e = extremes.get(body)
            row[f"tau1_{body}"] = e.tau1 if e else math.nan
            row[f"eps_max_{body}"] = e.eps_max if e else math.nan
        row["tau1_max"] = max(e.tau1 for e in extremes.values())
        row["tau1_at"] = {b: e.tau1_at for b, e in extremes.items()}
        row["tau1_ratio"] = {b: e.tau1_ratio for b, e in extremes.items()}
        if self.interface is not None:
            row.update(self.interface.observables())
            row["escaped_fraction"] = ob.escaped_fraction()
        row["stiffened_fraction"] = extremes["blastocyst"].stiffened_fraction
        if hasattr(self.scheme, "energies"):
            row.update(self.scheme.energies())
        return row


def _stop_reason(params: P.Parameters, t: float, row: dict | None, step: int, drive) -> str | None:
    r = params.run
    eps = 1e-9
    if t >= r.t_end * (1 - eps):
        return "end time reached"
    if t >= drive.end_time() * (1 - eps):
        return "end of volume table reached"
    if drive.prescribed_pressure and drive.pressure(t) >= r.p_end * (1 - eps):
        return "end pressure reached"
    if step >= r.max_steps:
        return "step limit reached"
    if row is not None:
        if not drive.prescribed_pressure and row["pressure"] >= r.p_end:
            return "end pressure reached"
        if row["volume_ratio"] >= r.volume_end:
            return "end volume reached"
        for body, ratio in row["tau1_ratio"].items():
            if ratio >= params.numerics.tau1_limit:
                return f"tau1 limit in {body}"
    return None


@dataclass
class LoopState:
    """The time loop's own state (checkpointed with the fields)."""

    t: float = 0.0
    step: int = 0
    rejected_here: int = 0
    last_row_time: float = 0.0
    next_output: float = 0.0
    pending_snapshots: list = dataclass_field(default_factory=list)  #: V/V0 values still to draw
    pending_snapshot_times: list = dataclass_field(default_factory=list)  #: times [t_i] still to draw (must-hit)
    stress_work: float = 0.0
    wall_before: float = 0.0  #: wall seconds of the run's earlier sessions (before a resume)
    volume_landing: float | None = None  #: end time [t_i] of a step shortened to land on run.volume_end
    stall_window: tuple[int, float] = (0, 0.0)  #: (step, time [t_i]) where the stall detector's window began
    run_id: str = ""  #: identity of the run, kept across resumes (checkpoint.identity)


def _stalled(numerics: P.Numerics, loop: LoopState) -> str | None:
    """The stall detector: a failure reason once ``stall_steps`` accepted steps advanced the time by less
    than ``stall_time`` (checked once per window of steps), else None."""
    step0, t0 = loop.stall_window
    if loop.step - step0 < numerics.stall_steps:
        return None
    loop.stall_window = (loop.step, loop.t)
    if loop.t - t0 < numerics.stall_time:
        return (f"stalled ({loop.step - step0} steps advanced t by {loop.t - t0:.3g} t_i, less than "
                f"numerics.stall_time = {numerics.stall_time:g})")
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


def run(params: P.Parameters, out_dir: Path, comm: MPI.Comm = MPI.COMM_WORLD,
        progress: bool | None = None, sim: Simulation | None = None, on_step=None,
        snapshots: tuple[float, ...] = (), snapshot_pressures: tuple[float, ...] = (),
        snapshot_last: bool = False, resume: bool = False) -> RunResult:
    """Run to a stopping criterion, writing the results contract into ``out_dir``.

    ``sim``: a fresh :class:`Simulation` of ``params`` to use (it is left in the final state);
    ``on_step(sim, row)``: called after every accepted step; ``snapshots``: V/V0 values at which
    to draw snapshot_XXX.png and write the fields (the first recorded step at or beyond each);
    ``snapshot_pressures``: p values [E_i^a] at which to do the same (the stepper lands on them);
    ``snapshot_last``: draw the last accepted state as well (where the run ended);
    ``resume``: continue from the checkpoint in ``out_dir`` (see checkpoint.py).
    A run checkpoints every ``run.checkpoint_steps`` steps and ``run.checkpoint_minutes``
    minutes, and when it ends; SIGINT/SIGTERM end it after the current step ("interrupted").
    """
    with _Interruption(comm) as interruption:
        return _run(params, out_dir, comm, progress, sim, on_step, snapshots, snapshot_pressures,
                    snapshot_last, resume, interruption)


def _run(params, out_dir, comm, progress, sim, on_step, snapshots, snapshot_pressures, snapshot_last,
         resume, interruption) -> RunResult:
    wall_start = time.perf_counter()
    scheme = params.run.scheme
    if snapshot_pressures and params.loading.mode != "pressure":
        raise P.ParameterError(f"--snapshot-pressures with loading.mode = {params.loading.mode!r}: valid only with "
                               '"pressure" (the pressure is an output here: draw at volumes with --snapshots)')
    sim = sim if sim is not None else Simulation(params, comm)
    theta0 = sim.shell_mesh.theta0_deg
    if params.geometry.with_zona and abs(theta0 - params.geometry.theta0) > THETA0_TOLERANCE:
        log.warning("%s: the mesh opens the zona at theta0 = %.3f deg (a whole number of meridian elements), "
                    "not the requested geometry.theta0 = %g deg", params.name, theta0, params.geometry.theta0)
    log.info("%s [%s]: %d cells, %d dofs, meshed theta0 = %.3f deg", params.name, scheme,
             sim.shell_mesh.mesh.topology.index_map(2).size_global, sim.state.num_dofs(), theta0)
    controller = StepController(params.numerics)
    r = params.run
    pdot = params.loading.pdot
    drive = sim.drive
    snapshot_times = [drive.time_at_pressure(p) for p in snapshot_pressures]
    loop = LoopState(next_output=r.output_interval, pending_snapshots=sorted(snapshots),
                     pending_snapshot_times=sorted(t for t in snapshot_times if t is not None),
                     run_id=comm.bcast(uuid.uuid4().hex if comm.rank == 0 else None))
    previous_rows = None
    if resume:
        meta = checkpoint.load(out_dir, comm, sim.state)
        loop = LoopState(**meta["loop"])
        controller.restore(meta["controller"])
        sim.scheme.restore_state(meta["scheme"])
        sim.stress_work = loop.stress_work
        previous_rows = meta["history_rows"]
    recorder = Recorder(out_dir, params, sim.state, resume_rows=previous_rows, first_step=loop.step,
                        interface=sim.interface)
    targets = []
    if drive.time_at_pressure(r.p_end) is not None and math.isfinite(r.p_end):
        targets.append(drive.time_at_pressure(r.p_end))
    if math.isfinite(r.t_end):
        targets.append(r.t_end)
    display = Progress(comm, f"{params.name} [{scheme}]", progress, min(targets + [drive.end_time()]))
    targets += drive.must_hit_times()
    history_interval = r.history_interval or getattr(sim.scheme, "history_interval", 0.0)
    if resume:
        row = recorder.rows[-1]
        row["tau1_ratio"] = sim.observe(loop.step, loop.t, 0.0, 0, 0)["tau1_ratio"]
    else:
        row = sim.observe(0, 0.0, 0.0, 0, 0)
        recorder.append(row)
        recorder.write_fields(0.0)
    renderer = None
    if loop.pending_snapshots or loop.pending_snapshot_times or snapshot_last:
        from .snapshots import SnapshotRenderer

        renderer = SnapshotRenderer(sim, out_dir)
    status, termination = "finished", None
    last_checkpoint = (loop.step, time.perf_counter())

    def save_checkpoint():
        loop.stress_work = sim.stress_work
        meta = {**checkpoint.identity(params, loop.run_id),
                "loop": asdict(loop) | {"wall_before": loop.wall_before + time.perf_counter() - wall_start},
                "controller": controller.state(), "scheme": sim.scheme.checkpoint_state(),
                "history_rows": len(recorder.rows)}
        with sim.timings("checkpoint"):
            try:
                checkpoint.save(out_dir, comm, sim.state, meta)
            except OSError as exc:
                raise OutputError(f"the checkpoint cannot be written ({exc})") from None

    try:
        while (termination := _stop_reason(params, loop.t, row if loop.step else None, loop.step, drive)) is None:
            if interruption.requested():
                status, termination = "interrupted", "interrupted"
                break
            t = loop.t
            output_times = [loop.next_output] if r.output_interval > 0 else []
            landing = [loop.volume_landing] if loop.volume_landing is not None else []
            dt = sim.scheme.limit_dt(controller.step_to(t, targets + output_times + loop.pending_snapshot_times
                                                        + landing))
            with sim.timings("solve"):
                outcome = sim.scheme.solve_step(t + dt, dt)
            if not outcome.converged or outcome.error > 1.0:
                reason = outcome.reason if not outcome.converged else "error estimate"
                sim.scheme.reject()
                loop.rejected_here += 1
                log.debug("step %d rejected at t = %g, dt = %g: %s (error %.3g)", loop.step + 1, t, dt, reason,
                          outcome.error)
                if not controller.reject(reason, outcome.error if outcome.converged else None):
                    status, termination = "failed", f"time step below dt_min ({reason})"
                    break
                continue
            if math.isfinite(r.volume_end):
                loop.volume_landing = _volume_landing(sim, r.volume_end, t, dt)
                if loop.volume_landing is not None:  # redo the step shorter, to end on the volume
                    sim.scheme.reject()
                    continue
            with sim.timings("commit"):
                sim.stress_work += sim.scheme.stress_work_increment()
                sim.scheme.commit(dt)
            loop.t, loop.step = t + dt, loop.step + 1
            log.debug("step %d accepted: t = %g, dt = %g, %d Newton iterations, error %.3g", loop.step, loop.t, dt,
                      outcome.newton_iterations, outcome.error)
            controller.accept(outcome.error, outcome.newton_iterations)
            if (stall := _stalled(params.numerics, loop)) is not None:
                status, termination = "failed", stall
                break
            snapshot_time = bool(loop.pending_snapshot_times) and loop.t >= loop.pending_snapshot_times[0] * (1 - 1e-12)
            if (loop.t - loop.last_row_time >= history_interval * (1 - 1e-9) or snapshot_time
                    or _stop_reason(params, loop.t, None, loop.step, drive) is not None):
                with sim.timings("observe"):
                    row = sim.observe(loop.step, loop.t, dt, outcome.newton_iterations, loop.rejected_here)
                recorder.append(row)
                loop.rejected_here, loop.last_row_time = 0, loop.t
                display.update(row)
                if on_step is not None:
                    on_step(sim, row)
                if _snapshot_due(loop, row):
                    renderer.render(row)
                    recorder.write_fields(loop.t, force=True)
                if r.output_interval == 0 or loop.t >= loop.next_output * (1 - 1e-9):
                    recorder.write_fields(loop.t)
                    while r.output_interval > 0 and loop.next_output <= loop.t * (1 + 1e-9):
                        loop.next_output += r.output_interval
                steps_since, since = loop.step - last_checkpoint[0], time.perf_counter() - last_checkpoint[1]
                # one decision for all ranks: their clocks differ; the first one early (a kill then leaves
                # something to resume)
                due = steps_since >= r.checkpoint_steps or since >= 60 * r.checkpoint_minutes
                if comm.allreduce(due or last_checkpoint[0] == 0, MPI.LOR):
                    save_checkpoint()
                    last_checkpoint = (loop.step, time.perf_counter())
        display.close()
        if recorder.rows[-1]["step"] != loop.step:  # the last accepted step had no row yet
            row = sim.observe(loop.step, loop.t, 0.0, 0, loop.rejected_here)
            recorder.append(row)
        if snapshot_last:
            renderer.render(recorder.rows[-1])
        if r.output_interval > 0 or status != "finished":
            recorder.write_fields(loop.t)
    except OutputError as exc:
        display.close()
        status, termination, output_failed = "failed", f"output error: {exc}", True
        log.error("%s: %s; writing the checkpoint and summary", params.name, exc)
    else:
        output_failed = False
    try:
        save_checkpoint()
    except OutputError as exc:
        log.error("%s: %s", params.name, exc)
    wall = loop.wall_before + time.perf_counter() - wall_start
    summary = _summary(sim, params, scheme, status, termination, recorder.rows, controller, wall)
    summary["run_id"] = loop.run_id
    summary["events"] = detect(recorder.rows)
    summary["snapshots"] = renderer.drawn if renderer is not None else []
    recorder.finish(summary, output_failed)
    if comm.rank == 0 and not output_failed:
        pv_picture([history_curve(recorder.rows, f"{params.name} [{scheme}]", summary["events"])],
                   Path(out_dir) / "pv.png", f"{params.name} [{scheme}]: {termination}",
                   hours_per_pressure=P.hours(1.0, params.units) / pdot if pdot > 0 and drive.prescribed_pressure
                   else None)
    log.info("%s [%s]: %s after %d steps (%d rejected), t = %.4g, p = %.5g, V/V0 = %.4f, %.1f s",
             params.name, scheme, termination, loop.step, controller.rejected, loop.t,
             recorder.rows[-1]["pressure"], recorder.rows[-1]["volume_ratio"], summary["wall_seconds"])
    return RunResult(status, termination, recorder.rows, summary)


def _volume_landing(sim: Simulation, volume_end: float, t: float, dt: float) -> float | None:
    """The end time of a shorter step if the trial step passes ``volume_end`` by more than
    ``VOLUME_TOLERANCE`` (secant in time from the committed volume), else None."""
    before, after = sim.observables.volume_ratio(), sim.observables.trial_volume_ratio()
    if before >= volume_end or after <= volume_end * (1 + VOLUME_TOLERANCE):
        return None
    aim = volume_end * (1 + 0.5 * VOLUME_TOLERANCE)
    return t + dt * (aim - before) / (after - before)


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


def provenance(comm: MPI.Comm) -> dict:
    """What produced a run: package, DOLFINx and PETSc versions, command line, date (UTC), host, MPI ranks."""
    import datetime
    import platform
    import sys

    import dolfinx
    from petsc4py import PETSc

    from .. import __version__

    return {"hatching_fenicsx": __version__, "dolfinx": dolfinx.__version__,
            "petsc": ".".join(map(str, PETSc.Sys.getVersion())), "python": platform.python_version(),
            "command": " ".join(sys.argv), "date_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "host": platform.node(), "mpi_ranks": comm.size}


def _summary(sim: Simulation, params, scheme, status, termination, rows, controller, wall) -> dict:
    info = M.summary(sim.shell_mesh)
    last = rows[-1]
    return {
        "case": params.name,
        "scheme": scheme,
        "provenance": provenance(sim.shell_mesh.comm),
        "status": status,
        "termination": termination,
        "cells": info["cells"],
        "theta0_deg": info["theta0_deg"],
        "theta0_requested_deg": params.geometry.theta0,
        "dofs": sim.state.num_dofs(),
        "mpi_ranks": sim.shell_mesh.comm.size,
        "steps": last["step"],
        "rejected_steps": controller.rejected,
        "rejections": controller.rejections,
        "newton_iterations": sim.scheme.newton_iterations,
        "residual_assemblies": sim.scheme.residual_assemblies,
        "wall_seconds": wall,
        "timings": sim.timings.as_dict(),
        "final": {"time": last["time"], "hours": last["hours"], "pressure": last["pressure"],
                  "volume_ratio": last["volume_ratio"], "tau1_max": last["tau1_max"],
                  # reference polar angle from +z [deg] of each body's tau_1 maximum (0: the north pole)
                  "tau1_at_deg": {b: math.degrees(math.atan2(R, Z)) for b, (R, Z) in last.get("tau1_at", {}).items()}},
    }
