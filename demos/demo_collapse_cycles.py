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
# # Expansion-collapse cycles: does a blastocyst that collapses now and then still hatch?
#
# Beyond the publication, as its authors proposed (docs/model.md section 9): the
# cavity is pumped (`loading.mode = "influx"`, dV/dt = Q - L p), and the
# blastocyst's own stress opens a leak: once its largest tau_1 rises through
# `loading.collapse_stress` [E_i^a] the leak conductance is `loading.leak_open`
# instead of `loading.leak`, until the cavity has collapsed to
# `loading.collapse_to` x its excess over the stress-free volume at the
# opening (V/V0 - 1 = collapse_to (V_open/V0 - 1)) or the wall has been open
# for `loading.open_time`, whichever comes first; then the wall seals and
# the cavity fills again.  Case 4 (the large opening, 47 deg) and case 6 (the
# small one, 21.5 deg), both stiffening in a viscous medium, are run without
# the valve (collapse_stress = inf) and with it at a few collapse stresses.
#
# The hatching time is the `half_escaped` event (half of the blastocyst's volume
# outside the zona, events.py) in hours (t_i = 20 min); a run that does not
# get there before its end time counts as prevented from hatching.
#
# Run it as a script (the flags override the parameters below), or open it as a
# notebook (Jupyter with jupytext: each `# %%` is a cell) and edit the
# parameters' cell; `HATCHING_DEMO_QUICK=1` in the environment turns QUICK on
# (how the tests run the cells one by one).  The table's rows are left in `ROWS`.
#
#     .venv/bin/python demos/demo_collapse_cycles.py            # published mesh, 8 runs of 3-15 min
#     .venv/bin/python demos/demo_collapse_cycles.py --jobs 2   # two runs at a time
#     .venv/bin/python demos/demo_collapse_cycles.py --resume   # continue an interrupted demo
#     .venv/bin/python demos/demo_collapse_cycles.py --quick    # coarse mesh, early end (the tests)
#     .venv/bin/mpiexec -n 2 .venv/bin/python demos/demo_collapse_cycles.py --quick

# %%
import argparse
import math
import os
from pathlib import Path

from mpi4py import MPI

from hatching_fenicsx.notebook import show
from hatching_fenicsx.simulation.history import history_rows
from hatching_fenicsx.studies.sweep import check_sweep, run_sweep
from hatching_fenicsx.studies.engine import is_writer

# %% [markdown]
# ## Parameters
#
# The pump and the leak are case 1's of demo_volume_driven.py (Q = 0.05
# V0/t_i, L = 2.5 V0/(E_i^a t_i)); the open wall leaks 100 times more
# (L_open = 250: at the bulging pressure p ~ 0.007 the outflow is 35 times the
# pump's) and seals once the cavity has lost half its excess volume, or after
# 1 t_i = 20 min open (the junctions reseal): the viscous wall relaxes within
# mu/E = 2/3 t_i, so once the cavity is large it is hardly pressurised, and the
# open leak only takes the pump's fluid instead of collapsing the cavity (without
# the time limit the valve then stays open for good).  QUICK is what the tests
# run: a coarse 24 x 2 mesh, the valve against none, to t = 12 t_i.

# %%
QUICK = os.environ.get("HATCHING_DEMO_QUICK", "") not in ("", "0")
CASES = ("case4", "case6")  # presets or TOML files, each without and with the valve
INFLUX, LEAK = 0.05, 2.5  # pumping Q [V0 / t_i] and the sealed wall's leak L [V0 / (E_i^a t_i)]
LEAK_OPEN = 250.0  # the open wall's leak [V0 / (E_i^a t_i)]
COLLAPSE_TO = 0.5  # the cavity collapses to this fraction of its excess volume V/V0 - 1 at the opening ...
OPEN_TIME = 1.0  # ... or the wall reseals after this time open [t_i]
STRESSES = (math.inf, 0.05, 0.1, 0.2)  # collapse stresses [E_i^a]; inf: no valve
T_END = 150.0  # end of every run [t_i] (50 h): not half out by then is "not hatched"
JOBS = 1  # runs at the same time (processes)
RESUME = False  # continue the runs checkpointed in OUT (interrupted), keep the finished ones
OUT = Path("results/demo_collapse_cycles")  # a folder per case (a sweep each), cycles.png, hatching.png

QUICK_STRESSES = (math.inf, 0.02)
QUICK_T_END = 12.0
QUICK_OVERRIDES = ("mesh.n_meridian=24", "mesh.n_thickness=2")

# %% [markdown]
# Run as a script, the command line overrides them (`--quick`, `--jobs N`,
# `--out DIR`); a notebook's kernel runs this cell too, and its own arguments
# (`-f kernel.json`) are ignored.

# %%
if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="cases 4 and 6 pumped, with and without the stress-triggered "
                                                 "leak valve", allow_abbrev=False)
    parser.add_argument("--quick", action="store_true", default=QUICK, help="coarse mesh, early end (the tests)")
    parser.add_argument("--jobs", type=int, default=JOBS, help="runs at the same time (processes)")
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--resume", action="store_true", default=RESUME,
                        help="continue the interrupted runs in --out, keep the finished ones")
    args, _ = parser.parse_known_args()
    QUICK, JOBS, OUT, RESUME = args.quick, args.jobs, args.out, args.resume

# %% [markdown]
# ## The sweeps: every case's runs checked, then run
#
# `sweep.run_sweep` is what `hatching sweep CASE --set ... --vary
# loading.collapse_stress=inf,0.05,0.1,0.2` runs: every run's parameters are
# checked before any starts, each runs in its folder, sweep.csv and
# sweep.json hold the hatching time, the peaks and the valve's openings.

# %%
stresses = QUICK_STRESSES if QUICK else STRESSES
overrides = ['loading.mode="influx"', f"loading.influx={INFLUX!r}", f"loading.leak={LEAK!r}",
             f"loading.leak_open={LEAK_OPEN!r}", f"loading.collapse_to={COLLAPSE_TO!r}",
             f"loading.open_time={OPEN_TIME!r}",
             f"run.t_end={QUICK_T_END if QUICK else T_END!r}", *(QUICK_OVERRIDES if QUICK else ())]
vary = {"loading.collapse_stress": stresses}
for case in CASES:
    check_sweep(case, overrides, vary)
sweeps = {case: run_sweep(case, overrides, vary, OUT / case, jobs=JOBS, resume=RESUME) for case in CASES}

# %% [markdown]
# ## The table: how much later each case hatches, and whether at all

# %%
ROWS = []
for case, rows in sweeps.items():
    without = next(r for r in rows if math.isinf(r["loading.collapse_stress"]))
    for r in rows:
        hatched = r["hatching_hours"] is not None
        ROWS.append({"case": case, "collapse_stress": r["loading.collapse_stress"],
                     "openings": r["valve_openings"] or 0, "hatched": hatched,
                     "hatching_hours": r["hatching_hours"], "nearly_escaped_hours": r["nearly_escaped_hours"],
                     "delay_hours": r["hatching_hours"] - without["hatching_hours"]
                     if hatched and without["hatching_hours"] is not None else None,
                     "final_hours": r["final_hours"], "termination": r["termination"], "folder": r["folder"]})


def hours(value) -> str:
    return f"{value:8.2f}" if value is not None else f"{'-':>8s}"


TABLE = "\n".join(
    [f"{'case':6s} {'collapse':>9s} {'openings':>8s} {'hatching':>8s} {'delay':>8s} {'90 % out':>8s} {'end':>8s}"
     "  termination", f"{'':6s} {'E_i^a':>9s} {'':8s} {'h':>8s} {'h':>8s} {'h':>8s} {'h':>8s}"]
    + [f"{r['case']:6s} {r['collapse_stress']:9g} {r['openings']:8d} {hours(r['hatching_hours'])} "
       f"{hours(r['delay_hours'])} {hours(r['nearly_escaped_hours'])} {hours(r['final_hours'])}  "
       f"{r['termination'] if r['hatched'] else 'NOT HATCHED: ' + r['termination']}" for r in ROWS])

# %% [markdown]
# ## The pictures: V(t) with the cycles, the hatching time against the collapse stress

# %%
if is_writer():
    from hatching_fenicsx.simulation.pictures import plt

    fig, axes = plt.subplots(len(CASES), 1, figsize=(9, 3.6 * len(CASES)), squeeze=False)
    for ax, case in zip(axes[:, 0], CASES):
        for r in (r for r in ROWS if r["case"] == case):
            history = history_rows(r["folder"])
            label = "no valve" if math.isinf(r["collapse_stress"]) else f"collapse at tau_1 = {r['collapse_stress']:g}"
            ax.plot([h["hours"] for h in history], [h["volume_ratio"] for h in history], label=label)
            if r["hatching_hours"] is not None:
                ax.axvline(r["hatching_hours"], color=ax.lines[-1].get_color(), ls=":", lw=1)
        ax.set_xlabel("time [h]")
        ax.set_ylabel("V / V0")
        ax.set_title(f"{case}: cavity volume (dotted: half escaped)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(OUT / "cycles.png", dpi=100)
    plt.close(fig)
    show(OUT / "cycles.png")

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for case in CASES:
        rows = [r for r in ROWS if r["case"] == case]
        valve = [r for r in rows if math.isfinite(r["collapse_stress"])]
        points = [(r["collapse_stress"], r["hatching_hours"]) for r in valve if r["hatched"]]
        line, = ax.plot(*zip(*points), "o-", label=case) if points else ax.plot([], [], "o-", label=case)
        for r in valve:
            if not r["hatched"]:
                ax.plot(r["collapse_stress"], r["final_hours"], "x", ms=10, color=line.get_color())
        without = next(r for r in rows if math.isinf(r["collapse_stress"]))
        if without["hatched"]:
            ax.axhline(without["hatching_hours"], color=line.get_color(), ls="--", lw=1)
    ax.set_xlabel("collapse stress tau_1 / E_i^a")
    ax.set_ylabel("hatching time (half escaped) [h]")
    ax.set_title("dashed: without the valve; x: not hatched by the run's end")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(OUT / "hatching.png", dpi=100)
    plt.close(fig)
    show(OUT / "hatching.png")
    print(TABLE)
    print(f"wrote {OUT}/cycles.png, {OUT}/hatching.png and each case's sweep.csv, sweep.json")
MPI.COMM_WORLD.Barrier()  # the other ranks go on once rank 0 has written the pictures
