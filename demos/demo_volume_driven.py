# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Driving the blastocyst by its volume: through the pressure maximum, pumped, and breathing
#
# The publication raises the cavity pressure at a fixed rate, so once the p-V
# curve has passed its maximum the blastocyst can only "pop" dynamically.  A
# blastocyst is really inflated by fluid pumped into its cavity, and observed
# blastocysts expand and collapse.  With `loading.mode` the implicit solver
# drives the cavity by what is actually controlled:
#
# * `"volume"`: V/V0 prescribed (`loading.vdot` or a CSV `loading.volume_table`);
#   the pressure is the Lagrange multiplier of V(u) = V(t), one global unknown of
#   Newton's method, so the falling branch of p(V) is followed quasi-statically;
# * `"influx"`: dV/dt = Q - L p, fluid pumped at Q against a leak L p.
#
# This demo runs published cases 1 and 4 under the published pressure rate and
# under a constant volume rate and overlays their p-V curves (the volume-driven
# one through the limit point and down its falling branch), runs case 1 pumped
# against a leak and reads its hatching time, and imposes an expand-collapse
# cycle of case 1 (a table in hours, as a time-lapse would give it) and draws
# the pressure it needs: viscous hysteresis.
#
# Run it as a script (the flags override the parameters below), or open it as a
# notebook (Jupyter with jupytext: each `# %%` is a cell) and edit the
# parameters' cell; `HATCHING_DEMO_QUICK=1` in the environment turns QUICK on
# (how the tests run the cells one by one).  The report is left in `REPORT`.
#
#     .venv/bin/python demos/demo_volume_driven.py            # published mesh, cases 1 and 4
#     .venv/bin/python demos/demo_volume_driven.py --quick    # case 1, coarse mesh, to V/V0 = 4 (the tests)
#     .venv/bin/mpiexec -n 2 .venv/bin/python demos/demo_volume_driven.py --quick

# %%
import argparse
import os
from pathlib import Path

import numpy as np
from mpi4py import MPI

from hatching_fenicsx import parameters as P
from hatching_fenicsx.notebook import show
from hatching_fenicsx.simulation.history import history_curve
from hatching_fenicsx.simulation.pictures import pv_picture
from hatching_fenicsx import run  # a run into its folder (simulation/job.py), overwriting the demo's last

# %% [markdown]
# ## Parameters
#
# The rates are in the code's units (docs/model.md §5: t_i = 20 min): VDOT = 0.05
# V0/t_i doubles the cavity in 20 t_i (~7 h), the volume growth of an expanding
# blastocyst over a few hours; INFLUX pumps at the same rate against a leak LEAK
# whose steady pressure Q/L = 0.02 E_i^a lies above the escape pressure.  These
# are illustrative values, not measured ones.  The driven cases keep the
# publication's numerical density: they need no inertia to pass the maximum,
# but while the blastocyst squeezes through the opening a quasi-static Newton
# (`numerics.rho = 0`) can cycle between two contact states and stall (case 1,
# 46 x 3 mesh, at V/V0 = 3.5); the density costs a brief inertial dip of the
# pressure where the volume starts to move.  The cycle, which stays below the
# escape, is quasi-static: with the density every kink of the prescribed
# history (a jump of its rate) would ring through the pressure.  QUICK is the tests' reduced
# model: case 1 only, on a coarse 24 x 2 mesh, each run stopped at V/V0 = 4
# (past the escape), and the cycle's first expansion and collapse on the same mesh.

# %%
QUICK = os.environ.get("HATCHING_DEMO_QUICK", "") not in ("", "0")
CASES = ["case1", "case4"]  # presets or TOML files, each under both drives
VOLUME_END = 10.0  # V/V0 at which every run stops (if it has not stopped before)
VDOT = 0.05  # volume rate of the volume-driven runs [V0 / t_i]
INFLUX, LEAK = 0.05, 2.5  # pumping Q [V0 / t_i] and leak L [V0 / (E_i^a t_i)] of the pumped run (case 1)
#: the expand-collapse cycle of case 1: (hours, V/V0) rows of a time-lapse-like volume history
CYCLE = [(0.0, 1.0), (3.0, 1.6), (4.0, 1.25), (7.0, 2.0), (8.0, 1.0)]
OUT = Path("results/demo_volume_driven")  # a folder per run; pv_<case>.png, cycle.png, cycle.csv

QUICK_CASES = ["case1"]
QUICK_OVERRIDES = ("mesh.n_meridian=24", "mesh.n_thickness=2")
QUICK_VOLUME_END = 4.0
QUICK_CYCLE = CYCLE[:3]  # one expansion and one collapse

# %% [markdown]
# Run as a script, the command line overrides them (`--cases`, `--quick`,
# `--out DIR`); a notebook's kernel runs this cell too, and its own arguments
# (`-f kernel.json`) are ignored.

# %%
if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="volume- and influx-driven blastocysts against pressure-driven ones",
                                     allow_abbrev=False)
    parser.add_argument("--cases", nargs="+", default=CASES, help="presets or TOML files")
    parser.add_argument("--quick", action="store_true", default=QUICK,
                        help="case 1, coarse mesh, to V/V0 = 4 (the tests)")
    parser.add_argument("--out", type=Path, default=OUT)
    args, _ = parser.parse_known_args()
    QUICK, CASES, OUT = args.quick, args.cases, args.out

# %% [markdown]
# ## The models
#
# Every run's input is checked before the first (long) run starts; the cycle's
# table is written first, since the parameters check it too.

# %%
comm = MPI.COMM_WORLD
cases, mesh = (QUICK_CASES, list(QUICK_OVERRIDES)) if QUICK else (CASES, [])
volume_end = QUICK_VOLUME_END if QUICK else VOLUME_END
cycle_rows = QUICK_CYCLE if QUICK else CYCLE
OUT.mkdir(parents=True, exist_ok=True)
table = OUT / "cycle.csv"
if comm.rank == 0:
    table.write_text("t_hours,V/V0\n" + "".join(f"{t},{v}\n" for t, v in cycle_rows))
comm.Barrier()
stop = [*mesh, f"run.volume_end={volume_end}"]
QUASI_STATIC = "numerics.rho=0"
DRIVES = {"pressure": [], "volume": ['loading.mode="volume"', f"loading.vdot={VDOT}"],
          "influx": ['loading.mode="influx"', f"loading.influx={INFLUX}", f"loading.leak={LEAK}", "run.t_end=1000"]}
models = {(case, drive): P.load(case, [*stop, *DRIVES[drive]]) for case in cases for drive in ("pressure", "volume")}
models[(cases[0], "influx")] = P.load(cases[0], [*stop, *DRIVES["influx"]])
models[(cases[0], "cycle")] = P.load(cases[0], [*mesh, 'loading.mode="volume"', f'loading.volume_table="{table}"',
                                                QUASI_STATIC])

# %% [markdown]
# ## The runs
#
# Each run writes its own folder (history.csv, summary.json, pv.png, fields).
# The hatching time is the `half_escaped` event: half of the blastocyst's
# material beyond the zona's opening (docs/model.md §5.2).

# %%
RESULTS = {}
for (case, drive), params in models.items():
    RESULTS[(case, drive)] = run(params, OUT / f"{case}_{drive}", comm=comm, overwrite=True,
                                 progress=False if QUICK else None)


def event_hours(result, name: str) -> float:
    return next((e["hours"] for e in result.summary["events"] if e["name"] == name), float("nan"))


REPORT = {}
for (case, drive), result in RESULTS.items():
    s, history = result.summary, result.history
    k = int(np.argmax([r["pressure"] for r in history]))
    REPORT[f"{case} {drive}"] = {
        "termination": result.termination, "steps": s["steps"], "rejected": s["rejected_steps"],
        "newton_iterations": s["newton_iterations"], "wall_seconds": s["wall_seconds"],
        "peak_pressure": history[k]["pressure"], "volume_at_peak": history[k]["volume_ratio"],
        "final_pressure": history[-1]["pressure"], "final_volume": history[-1]["volume_ratio"],
        "hatching_hours": event_hours(result, "half_escaped")}

# %% [markdown]
# ## The table
#
# Under the rising pressure the run ends where tau_1 reaches the blastocyst's
# modulus, during the dynamic escape; under the driven volume the pressure
# passes its maximum and falls while the blastocyst squeezes out, at every
# step an equilibrium.

# %%
if comm.rank == 0:
    print(f"{'run':18s} {'steps':>6s} {'Newton':>7s} {'wall s':>7s} {'p max':>8s} {'V at p max':>10s} "
          f"{'p end':>9s} {'V end':>7s} {'hatch h':>8s}  termination")
    for name, r in REPORT.items():
        print(f"{name:18s} {r['steps']:6d} {r['newton_iterations']:7d} {r['wall_seconds']:7.1f} "
              f"{r['peak_pressure']:8.5f} {r['volume_at_peak']:10.3f} {r['final_pressure']:9.5f} "
              f"{r['final_volume']:7.3f} {r['hatching_hours']:8.2f}  {r['termination']}")

# %% [markdown]
# ## The p-V curves: pressure-driven against volume-driven (drawn by rank 0)

# %%
if comm.rank == 0:
    for case in cases:
        curves = [history_curve(RESULTS[(case, d)].history, f"{case}, {d}-driven", RESULTS[(case, d)].summary["events"])
                  for d in ("pressure", "volume") + (("influx",) if (case, "influx") in RESULTS else ())]
        pv_picture(curves, OUT / f"pv_{case}.png", f"{case}: the cavity driven by pressure, volume, influx")
        print(f"wrote {OUT}/pv_{case}.png")
        show(OUT / f"pv_{case}.png")

# %% [markdown]
# ## The expand-collapse cycle
#
# The prescribed V/V0 (table rows marked) and the pressure it takes.  The
# viscous shells resist the rate: the pressure is higher while expanding than
# while collapsing at the same volume (compared at the middle of the first
# collapse), and the work put in over the cycle, the integral of p dV, is what
# the viscosity dissipates plus the energy left stored.  A collapse faster than
# the shells relax needs suction (p < 0); a cavity that collapses by a leak
# alone is the influx mode with a small Q instead.

# %%
cycle = RESULTS[(cases[0], "cycle")].history
hours, V, p = (np.array([r[k] for r in cycle]) for k in ("hours", "volume_ratio", "pressure"))
V0 = models[(cases[0], "cycle")].geometry.R_i ** 3 * 4 * np.pi / 3
(t0, v0), (t1, v1), (t2, v2) = cycle_rows[:3]
middle = 0.5 * (v1 + v2)
expanding, collapsing = (hours <= t1), (hours >= t1) & (hours <= t2)
REPORT["cycle"] = {"work": float(np.sum(0.5 * (p[1:] + p[:-1]) * np.diff(V)) * V0),
                   "min_pressure": float(p.min()), "max_pressure": float(p.max()),
                   "table_error": float(np.abs(V - np.interp(hours, *np.array(cycle_rows).T)).max()),
                   "middle_volume": middle,
                   "pressure_expanding": float(np.interp(middle, V[expanding], p[expanding])),
                   "pressure_collapsing": float(np.interp(middle, V[collapsing][::-1], p[collapsing][::-1]))}
if comm.rank == 0:
    from hatching_fenicsx.simulation.pictures import plt

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    top.plot(hours, V, "k-", lw=1.8, label="V/V0 of the run")
    top.plot(*np.array(cycle_rows).T, "o", label="table rows")
    top.set_ylabel("V/V0")
    top.legend()
    top.grid(alpha=0.3)
    bottom.plot(hours, p, "C3-", lw=1.8)
    bottom.axhline(0.0, color="0.5", lw=0.8)
    bottom.set_xlabel("time [h]")
    bottom.set_ylabel("pressure p / E_i^a")
    bottom.grid(alpha=0.3)
    fig.suptitle(f"{cases[0]}: a prescribed expand-collapse cycle and the pressure it takes")
    fig.tight_layout()
    fig.savefig(OUT / "cycle.png", dpi=130)
    plt.close(fig)
    c = REPORT["cycle"]
    print(f"cycle: V/V0 held to {c['table_error']:.1e}, p from {c['min_pressure']:.5f} to {c['max_pressure']:.5f}, "
          f"work of p dV {c['work']:.4g} E_i^a R_i^3; at V/V0 = {middle:g} p = {c['pressure_expanding']:.5f} "
          f"expanding, {c['pressure_collapsing']:.5f} collapsing")
    print(f"wrote {OUT}/cycle.png")
    show(OUT / "cycle.png")
comm.Barrier()  # the other ranks go on once rank 0 has written the pictures
