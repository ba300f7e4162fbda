"""One run from parameters to a results folder: mesh, scheme, adaptive time loop, stopping, outputs.

Termination reasons (``summary.json`` ``termination``) and whether they are
physical stops (``status`` "finished") or numerical failures ("failed"):

* finished: "end time reached", "end pressure reached", "end volume reached",
  "step limit reached", "tau1 limit in <body>" (tau_1 above ``tau1_limit`` x the
  shell's current E, where the publication's calculations failed)
* failed: "time step below dt_min (<last reason>)"
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mpi4py import MPI

from . import mesh as M
from . import parameters as P
from .forms import VirtualWork
from .events import detect
from .explicit import ExplicitScheme
from .implicit import ImplicitScheme
from .observables import Observables
from .output import Recorder
from .pictures import pv_picture
from .progress import Progress
from .state import MechanicsState
from .stepping import StepController
from .timing import Timings

log = logging.getLogger(__name__)

SCHEMES = {"implicit": ImplicitScheme, "explicit": ExplicitScheme}


@dataclass
class RunResult:
    status: str  #: "finished" or "failed"
    termination: str
    history: list[dict]
    summary: dict


class Simulation:
    """Everything a run needs, built once (forms compiled once per run)."""

    def __init__(self, params: P.Parameters, comm: MPI.Comm = MPI.COMM_WORLD, scheme: str = "implicit"):
        self.params = params
        self.timings = Timings()
        with self.timings("setup"):
            self.shell_mesh = M.create(params, comm)
            self.state = MechanicsState(self.shell_mesh, params)
            self.forms = VirtualWork(self.state)
            self.observables = Observables(self.state, self.forms)
            self.interface = None
            if params.geometry.with_zona:
                from .contact import PenaltyInterface

                self.interface = PenaltyInterface(self.state, self.timings)
            if scheme not in SCHEMES:
                raise P.ParameterError(f"--scheme {scheme!r}: valid is {' or '.join(SCHEMES)}")
            self.scheme = SCHEMES[scheme](self.state, self.forms, self.observables, self.interface, self.timings)
        self.stress_work = 0.0

    def observe(self, step: int, t: float, dt: float, its: int, rejected: int) -> dict:
        p = self.params
        ob = self.observables
        row = {"step": step, "time": t, "hours": P.hours(t, p.units), "dt": dt,
               "pressure": p.loading.pdot * t, "volume_ratio": ob.volume_ratio(),
               "newton_its": its, "rejected": rejected, "kinetic_energy": ob.kinetic_energy(),
               "stress_work": self.stress_work}
        extremes = {b: ob.extremes(b) for b in self.forms.bodies}
        for body in ("blastocyst", "zona"):
            e = extremes.get(body)
            row[f"tau1_{body}"] = e.tau1 if e else math.nan
            row[f"eps_max_{body}"] = e.eps_max if e else math.nan
        row["tau1_max"] = max(e.tau1 for e in extremes.values())
        row["tau1_ratio"] = {b: e.tau1_ratio for b, e in extremes.items()}
        if self.interface is not None:
            row.update(self.interface.observables())
            row["escaped_fraction"] = ob.escaped_fraction()
        row["stiffened_fraction"] = extremes["blastocyst"].stiffened_fraction
        if hasattr(self.scheme, "energies"):
            row.update(self.scheme.energies())
        return row


def _stop_reason(params: P.Parameters, t: float, row: dict | None, step: int) -> str | None:
    r = params.run
    eps = 1e-9
    if t >= r.t_end * (1 - eps):
        return "end time reached"
    if params.loading.pdot * t >= r.p_end * (1 - eps):
        return "end pressure reached"
    if step >= r.max_steps:
        return "step limit reached"
    if row is not None:
        if row["volume_ratio"] >= r.volume_end:
            return "end volume reached"
        for body, ratio in row["tau1_ratio"].items():
            if ratio >= params.numerics.tau1_limit:
                return f"tau1 limit in {body}"
    return None


def run(params: P.Parameters, out_dir: Path, comm: MPI.Comm = MPI.COMM_WORLD, scheme: str = "implicit",
        progress: bool | None = None, sim: Simulation | None = None, on_step=None,
        snapshots: tuple[float, ...] = ()) -> RunResult:
    """Run to a stopping criterion, writing the results contract into ``out_dir``.

    ``sim``: a fresh :class:`Simulation` of ``params`` to use (it is left in the final state);
    ``on_step(sim, row)``: called after every accepted step; ``snapshots``: V/V0 values at which
    to draw snapshot_XXX.png and write the fields (the first recorded step at or beyond each).
    """
    wall_start = time.perf_counter()
    sim = sim if sim is not None else Simulation(params, comm, scheme)
    recorder = Recorder(out_dir, params, sim.state)
    controller = StepController(params.numerics)
    display = Progress(comm, f"{params.name} [{scheme}]", progress)
    r = params.run
    targets = []
    if params.loading.pdot > 0 and math.isfinite(r.p_end):
        targets.append(r.p_end / params.loading.pdot)
    if math.isfinite(r.t_end):
        targets.append(r.t_end)
    next_output = r.output_interval
    history_interval = r.history_interval or getattr(sim.scheme, "history_interval", 0.0)
    t, step, rejected_here, last_row_time = 0.0, 0, 0, 0.0
    row = sim.observe(0, 0.0, 0.0, 0, 0)
    recorder.append(row)
    recorder.write_fields(0.0)
    pending_snapshots = sorted(snapshots)
    renderer = None
    if pending_snapshots:
        from .snapshots import SnapshotRenderer

        renderer = SnapshotRenderer(sim, out_dir)
    status, termination = "finished", None
    while (termination := _stop_reason(params, t, row if step else None, step)) is None:
        output_times = [next_output] if r.output_interval > 0 else []
        dt = sim.scheme.limit_dt(controller.step_to(t, targets + output_times))
        with sim.timings("solve"):
            outcome = sim.scheme.solve_step(t + dt, dt)
        if not outcome.converged or outcome.error > 1.0:
            reason = outcome.reason if not outcome.converged else "error estimate"
            sim.scheme.reject()
            rejected_here += 1
            log.debug("step %d rejected at t = %g, dt = %g: %s (error %.3g)", step + 1, t, dt, reason, outcome.error)
            if not controller.reject(reason, outcome.error if outcome.converged else None):
                status, termination = "failed", f"time step below dt_min ({reason})"
                break
            continue
        with sim.timings("commit"):
            sim.stress_work += sim.scheme.stress_work_increment()
            sim.scheme.commit(dt)
        t += dt
        step += 1
        controller.accept(outcome.error, outcome.newton_iterations)
        if t - last_row_time < history_interval * (1 - 1e-9) and _stop_reason(params, t, None, step) is None:
            continue
        with sim.timings("observe"):
            row = sim.observe(step, t, dt, outcome.newton_iterations, rejected_here)
        recorder.append(row)
        rejected_here, last_row_time = 0, t
        display.update(row)
        if on_step is not None:
            on_step(sim, row)
        if pending_snapshots and row["volume_ratio"] >= pending_snapshots[0]:
            while pending_snapshots and row["volume_ratio"] >= pending_snapshots[0]:
                pending_snapshots.pop(0)
            renderer.render(row)
            if r.output_interval > 0:
                recorder.write_fields(t)
        if r.output_interval == 0 or t >= next_output * (1 - 1e-9):
            recorder.write_fields(t)
            while r.output_interval > 0 and next_output <= t * (1 + 1e-9):
                next_output += r.output_interval
    display.close()
    if r.output_interval > 0 and (step == 0 or recorder.rows[-1]["time"] > 0):
        recorder.write_fields(t)
    summary = _summary(sim, params, scheme, status, termination, recorder.rows, controller,
                       time.perf_counter() - wall_start)
    summary["events"] = detect(recorder.rows)
    recorder.finish(summary)
    if comm.rank == 0:
        pv_picture([history_curve(recorder.rows, f"{params.name} [{scheme}]", summary["events"])],
                   Path(out_dir) / "pv.png", f"{params.name} [{scheme}]: {termination}")
    log.info("%s [%s]: %s after %d steps (%d rejected), t = %.4g, p = %.5g, V/V0 = %.4f, %.1f s",
             params.name, scheme, termination, step, controller.rejected, t, params.loading.pdot * t,
             recorder.rows[-1]["volume_ratio"], summary["wall_seconds"])
    return RunResult(status, termination, recorder.rows, summary)


def _summary(sim: Simulation, params, scheme, status, termination, rows, controller, wall) -> dict:
    info = M.summary(sim.shell_mesh)
    last = rows[-1]
    return {
        "case": params.name,
        "scheme": scheme,
        "status": status,
        "termination": termination,
        "cells": info["cells"],
        "theta0_deg": info["theta0_deg"],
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
                  "volume_ratio": last["volume_ratio"], "tau1_max": last["tau1_max"]},
    }


def history_curve(rows: list[dict], label: str, events: list[dict]) -> dict:
    """A run's p-V curve and events in the form ``pictures.pv_picture`` takes."""
    return {"label": label, "pressure": [r["pressure"] for r in rows],
            "volume_ratio": [r["volume_ratio"] for r in rows], "events": events}


def read_history(path: Path) -> dict[str, np.ndarray]:
    """history.csv as columns of floats (empty cells: NaN)."""
    import csv

    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) if r[k] != "" else np.nan for r in rows]) for k in rows[0]}
