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
# # The small opening: published cases 5 and 6 (theta0 = 21.5 deg)
#
# A narrower opening and a zona 32 times more viscous than the blastocyst
# (mu_o^a/mu_i^a = 32), stiffer springs (K R_i/(delta_n E_i) = 6), medium
# viscosity c_N = 0.0343.  Case 5 keeps the blastocyst linear; case 6 lets it
# stiffen (E^b/E^a = 3, mu^b/mu^a = 32 past eps_s = 0.9).  The blastocyst has
# to squeeze through the opening, so the pressure climbs much higher than with
# the large opening before it escapes (if it escapes before tau_1 reaches E).
#
# The demo draws both cases at V/V0 = 1.5, 3, 10 and at their last state
# (coloured by tau_1/E_i^a: where the inner shell is about to fail), overlays
# the p-V curves and prints the table.
#
# Run it as a script (the flags override the parameters below), or open it as a
# notebook (Jupyter with jupytext: each `# %%` is a cell) and edit the
# parameters' cell; `HATCHING_DEMO_QUICK=1` in the environment turns QUICK on
# (how the tests run the cells one by one).  The table's rows are left in `ROWS`.
#
#     .venv/bin/python demos/demo_small_opening.py            # published mesh
#     .venv/bin/python demos/demo_small_opening.py --jobs 2   # both cases at a time
#     .venv/bin/python demos/demo_small_opening.py --quick    # coarse mesh, early stop (the tests)
#     .venv/bin/mpiexec -n 2 .venv/bin/python demos/demo_small_opening.py --quick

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
# V/V0 = 1.3.  Each case is a process of its own, JOBS of them at a time
# (under mpiexec they run one after the other, each on all the ranks).

# %%
QUICK = os.environ.get("HATCHING_DEMO_QUICK", "") not in ("", "0")
JOBS = 1  # cases run at the same time (processes)
OUT = Path("results/demo_small_opening")  # a folder per case, pv_cases_5-6.png

CASES = ("case5", "case6")
QUICK_VOLUME = 1.3  # V/V0 at which QUICK stops each case

# %% [markdown]
# Run as a script, the command line overrides them (`--quick`, `--jobs N`,
# `--out DIR`); a notebook's kernel runs this cell too, and its own arguments
# (`-f kernel.json`) are ignored.

# %%
if __name__ == "__main__":
    QUICK, JOBS, OUT = published_cases_options("published cases 5-6: p-V, snapshots, tau_1 at the last state",
                                               QUICK, JOBS, OUT, QUICK_VOLUME)

# %% [markdown]
# ## The cases
#
# Every case's parameters are checked (bad input refused) before anything runs.

# %%
overrides = checked_overrides(CASES, QUICK, QUICK_VOLUME)
snapshots = (1.1, 1.2) if QUICK else (1.5, 3.0, 10.0)

# %% [markdown]
# ## Run both cases; draw the last state as well (where tau_1 is about to end the calculation)

# %%
results = run_cases([Case(case, case, OUT / case, overrides, snapshots=snapshots, snapshot_last=True)
                     for case in CASES], jobs=JOBS)

# %% [markdown]
# ## p-V of both cases and the table

# %%
ROWS, table = overlay_and_table([OUT / case for case in CASES], OUT / "pv_cases_5-6.png",
                                "small opening (theta0 = 21.5 deg): cases 5-6")
if MPI.COMM_WORLD.rank == 0:
    for result in results:
        final = (result.summary or {}).get("final", {})
        print(f"{result.case.label}: exit {result.exit_status}, last state p = {final.get('pressure', float('nan')):.5f}"
              f" E_i^a, V/V0 = {final.get('volume_ratio', float('nan')):.3f}, "
              f"tau_1 max = {final.get('tau1_max', float('nan')):.3f} E_i^a")
    print(table)
    print(f"wrote {OUT}/pv_cases_5-6.png and each case's snapshot_*.png (the last one: the last state)")
    last_states = [shot for case in CASES for shot in sorted((OUT / case).glob("snapshot_*.png"))[-1:]]
    show(OUT / "pv_cases_5-6.png", *last_states)
