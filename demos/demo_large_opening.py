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
# # The large opening: published cases 1-4 (theta0 = 47 deg)
#
# The zona's opening is as wide as in the publication's first series.  The four
# cases differ in the blastocyst's material (linear, or stiffening with
# E^b/E^a = 3, mu^b/mu^a = 32 past eps_s = 0.9) and in the viscosity of the
# medium (c_N = 0 or 0.0343):
#
# | case | blastocyst | medium |
# |---|---|---|
# | 1 | linear | c_N = 0 |
# | 2 | linear | c_N = 0.0343 |
# | 3 | stiffening | c_N = 0 |
# | 4 | stiffening | c_N = 0.0343 |
#
# Each case runs with the implicit scheme from p = 0 until the inner shell's
# tau_1 reaches its E (the publication's calculations fail there).  The demo
# overlays the four p-V curves with their events, draws case 4 while it bulges,
# separates and escapes, and prints V/V0 at the tabulated pressures and the
# event times in hours (t_i = 20 min).
#
# Run it as a script (the flags override the parameters below), or open it as a
# notebook (Jupyter with jupytext: each `# %%` is a cell) and edit the
# parameters' cell; `HATCHING_DEMO_QUICK=1` in the environment turns QUICK on
# (how the tests run the cells one by one).  The table's rows are left in `ROWS`.
#
#     .venv/bin/python demos/demo_large_opening.py            # published mesh, ~15 min
#     .venv/bin/python demos/demo_large_opening.py --jobs 2   # two cases at a time
#     .venv/bin/python demos/demo_large_opening.py --quick    # coarse mesh, early stop (the tests)
#     .venv/bin/mpiexec -n 2 .venv/bin/python demos/demo_large_opening.py --quick

# %%
import os
from pathlib import Path

from mpi4py import MPI

from hatching_fenicsx.notebook import show
from hatching_fenicsx.studies.report import overlay_and_table
from hatching_fenicsx.studies.demo_options import checked_overrides, published_cases_options
from hatching_fenicsx.studies.engine import Case, run_cases

# %% [markdown]
# ## Parameters
#
# QUICK is what the tests run: a coarse 24 x 2 mesh, each case stopped at
# V/V0 = 1.5.  Each case is a process of its own, JOBS of them at a time
# (under mpiexec they run one after the other, each on all the ranks).

# %%
QUICK = os.environ.get("HATCHING_DEMO_QUICK", "") not in ("", "0")
JOBS = 1  # cases run at the same time (processes)
OUT = Path("results/demo_large_opening")  # a folder per case, pv_cases_1-4.png

CASES = ("case1", "case2", "case3", "case4")
QUICK_VOLUME = 1.5  # V/V0 at which QUICK stops each case

# %% [markdown]
# Run as a script, the command line overrides them (`--quick`, `--jobs N`,
# `--out DIR`); a notebook's kernel runs this cell too, and its own arguments
# (`-f kernel.json`) are ignored.

# %%
if __name__ == "__main__":
    QUICK, JOBS, OUT = published_cases_options("published cases 1-4: p-V overlay, snapshots of case 4, table",
                                               QUICK, JOBS, OUT, QUICK_VOLUME)

# %% [markdown]
# ## The cases
#
# Every case's parameters are checked (bad input refused) before anything runs.
# Case 4 is drawn while it bulges through the opening, separates and is outside.

# %%
overrides = checked_overrides(CASES, QUICK, QUICK_VOLUME)
snapshots = (1.2, 1.4) if QUICK else (1.5, 3.0, 10.0)

# %% [markdown]
# ## Run the four cases (each its own process; under mpiexec one after the other on all ranks)

# %%
results = run_cases([Case(case, case, OUT / case, overrides, snapshots=snapshots if case == "case4" else ())
                     for case in CASES], jobs=JOBS)

# %% [markdown]
# ## p-V overlay and the table

# %%
ROWS, table = overlay_and_table([OUT / case for case in CASES], OUT / "pv_cases_1-4.png",
                                "large opening (theta0 = 47 deg): cases 1-4")
if MPI.COMM_WORLD.rank == 0:
    print(table)
    print(f"wrote {OUT}/pv_cases_1-4.png; snapshots of case 4 in {OUT}/case4/snapshot_*.png")
    show(OUT / "pv_cases_1-4.png", *sorted((OUT / "case4").glob("snapshot_*.png")))
