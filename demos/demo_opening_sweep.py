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
# # Hatching time and pressure against the size of the opening
#
# The prediction the model exists for: how long does the blastocyst take to
# escape, and at what pressure, for a given opening of the zona?  Case 2's
# material (linear blastocyst, viscous medium) is run for several opening
# half-angles theta0 (each rounded to whole elements of the mesh: the run's
# summary gives the angle used), each in its own process (JOBS at a time).
# A case that fails or never escapes keeps its results and shows '-'.
#
# The hatching time is the `half_escaped` event (half of the blastocyst's
# volume beyond the zona's opening, see events.py: reached even when the calculation
# ends before the escape is complete, as with a viscous medium), in hours with
# t_i = 20 min; the pressure is p/E_i^a at that event.  The time of
# `nearly_escaped` (the separation complete) is shown where reached.
#
# Run it as a script (the flags override the parameters below), or open it as a
# notebook (Jupyter with jupytext: each `# %%` is a cell) and edit the
# parameters' cell; `HATCHING_DEMO_QUICK=1` in the environment turns QUICK on
# (how the tests run the cells one by one).  The table's rows are left in `ROWS`.
#
#     .venv/bin/python demos/demo_opening_sweep.py --jobs 2        # published mesh, 6 openings
#     .venv/bin/python demos/demo_opening_sweep.py --quick         # coarse mesh, 2 openings (the tests)
#     .venv/bin/mpiexec -n 2 .venv/bin/python demos/demo_opening_sweep.py --quick

# %%
import argparse
import os
from pathlib import Path

from mpi4py import MPI

from hatching_fenicsx.notebook import show
from hatching_fenicsx.studies.sweep import run_sweep, summary_table
from hatching_fenicsx.studies.engine import is_writer

# %% [markdown]
# ## Parameters
#
# QUICK is what the tests run: a coarse 24 x 2 mesh and two openings.  OPENINGS
# = None takes PUBLISHED_OPENINGS (QUICK_OPENINGS with QUICK); a list of angles
# in degrees replaces them.

# %%
QUICK = os.environ.get("HATCHING_DEMO_QUICK", "") not in ("", "0")
CASE = "case2"  # preset or TOML file whose theta0 is varied
OPENINGS = None  # opening half-angles theta0 [deg]
JOBS = 1  # cases run at the same time
RANKS = 1  # MPI ranks of each case
OUT = Path("results/demo_opening_sweep")  # a folder per opening, sweep.csv, sweep.json, sweep.png

PUBLISHED_OPENINGS = (25.0, 32.0, 40.0, 47.0, 55.0, 65.0)
QUICK_OPENINGS = (40.0, 60.0)
QUICK_OVERRIDES = ("mesh.n_meridian=24", "mesh.n_thickness=2")

# %% [markdown]
# Run as a script, the command line overrides them (`--case`, `--openings DEG ...`,
# `--jobs N`, `--ranks N`, `--quick`, `--out DIR`); a notebook's kernel runs this
# cell too, and its own arguments (`-f kernel.json`) are ignored.

# %%
if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="hatching time and pressure against the opening theta0",
                                     allow_abbrev=False)
    parser.add_argument("--case", default=CASE, help="preset or TOML file whose theta0 is varied")
    parser.add_argument("--openings", type=float, nargs="+", default=OPENINGS, metavar="DEG")
    parser.add_argument("--jobs", type=int, default=JOBS, help="cases run at the same time")
    parser.add_argument("--ranks", type=int, default=RANKS, help="MPI ranks of each case")
    parser.add_argument("--quick", action="store_true", default=QUICK, help="coarse mesh, two openings (the tests)")
    parser.add_argument("--out", type=Path, default=OUT)
    args, _ = parser.parse_known_args()
    QUICK, CASE, OPENINGS, JOBS, RANKS, OUT = (args.quick, args.case, args.openings, args.jobs, args.ranks,
                                               args.out)

# %% [markdown]
# ## The runs, one per opening, and the table
#
# `sweep.run_sweep` is what `hatching sweep CASE --vary
# geometry.theta0=...` runs: bad input is refused before anything runs, each
# opening runs in its folder, and the rows (the hatching time and the pressure
# at it, the time of `nearly_escaped`, the peaks, the termination) go to
# sweep.csv and sweep.json, the pictures of the hatching time and the peak
# pressure against theta0 to sweep.png (drawn by rank 0).

# %%
overrides = list(QUICK_OVERRIDES) if QUICK else []
openings = tuple(OPENINGS or (QUICK_OPENINGS if QUICK else PUBLISHED_OPENINGS))
ROWS = run_sweep(CASE, overrides, {"geometry.theta0": openings}, OUT, jobs=JOBS, ranks=RANKS)
if is_writer():
    print(summary_table(ROWS, ["geometry.theta0", "theta0_meshed_deg", "nearly_escaped_hours"]))
    print(f"wrote {OUT}/sweep.csv, sweep.json, sweep.png")
    show(OUT / "sweep.png")
MPI.COMM_WORLD.Barrier()  # the other ranks go on once rank 0 has written the pictures
