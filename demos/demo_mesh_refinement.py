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
# # How much do the results depend on the mesh?
#
# One case on meshes refined by 2 each time (refine = 1, 2, 4 multiplies both
# element counts), each level a separate process (JOBS of them at a time;
# RANKS > 1 makes each an MPI run).  For the pressure at which V/V0 reaches
# 1.5, 2 and 3 the study reports the observed order of convergence from the
# three levels, the Richardson-extrapolated value and Roache's grid convergence index
# (see `hatching_fenicsx/studies/refine.py`) of every reported quantity (events, p at
# V/V0 levels, peak tau1, the end), in `refine.json` and `refine.png`.  The same
# study from the command line: `hatching refine case1 --levels 3 --until-volume 3`.
#
# The default base mesh is the published one halved (23 x 2 elements: the
# opening stays 6/23 of the meridian = 46.96 deg on every level), to V/V0 = 3.
#
# Run it as a script (the flags override the parameters below), or open it as a
# notebook (Jupyter with jupytext: each `# %%` is a cell) and edit the
# parameters' cell; `HATCHING_DEMO_QUICK=1` in the environment turns QUICK on
# (how the tests run the cells one by one).  The study's report is left in `REPORT`.
#
#     .venv/bin/python demos/demo_mesh_refinement.py                 # case 1, 23x2 / 46x4 / 92x8
#     .venv/bin/python demos/demo_mesh_refinement.py --case case4 --jobs 2
#     .venv/bin/python demos/demo_mesh_refinement.py --quick         # closed zona, tiny meshes (the tests)
#     .venv/bin/mpiexec -n 2 .venv/bin/python demos/demo_mesh_refinement.py --quick

# %%
import argparse
import os
from pathlib import Path

from mpi4py import MPI

from hatching_fenicsx.notebook import show
from hatching_fenicsx.studies.refine import refinement_study
from hatching_fenicsx.studies.engine import is_writer

# %% [markdown]
# ## Parameters
#
# QUICK is what the tests run: the closed zona on tiny meshes (8 x 1 elements at
# refine 1) to V/V0 = 1.5, in place of CASE and UNTIL_VOLUME.

# %%
QUICK = os.environ.get("HATCHING_DEMO_QUICK", "") not in ("", "0")
CASE = "case1"  # preset or TOML file
UNTIL_VOLUME = 3.0  # V/V0 at which every level stops
JOBS = 1  # levels run at the same time
RANKS = 1  # MPI ranks of each level
OUT = Path("results/demo_mesh_refinement")  # a folder per level, refine.json, refine.png

LEVELS = [1, 2, 4]
BASE_MESH = ("mesh.n_meridian=23", "mesh.n_thickness=2")
QUICK_MODEL = "closed"
QUICK_OVERRIDES = ("mesh.n_meridian=8", "mesh.n_thickness=1", "run.volume_end=1.5")

# %% [markdown]
# Run as a script, the command line overrides them (`--case`, `--until-volume`,
# `--jobs N`, `--ranks N`, `--quick`, `--out DIR`); a notebook's kernel runs this
# cell too, and its own arguments (`-f kernel.json`) are ignored.

# %%
if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="mesh-refinement study: observed order and Richardson values",
                                     allow_abbrev=False)
    parser.add_argument("--case", default=CASE, help=f"preset or TOML file (default {CASE})")
    parser.add_argument("--until-volume", type=float, default=UNTIL_VOLUME, help="V/V0 at which every level stops")
    parser.add_argument("--jobs", type=int, default=JOBS, help="levels run at the same time")
    parser.add_argument("--ranks", type=int, default=RANKS, help="MPI ranks of each level")
    parser.add_argument("--quick", action="store_true", default=QUICK, help="closed zona on tiny meshes (the tests)")
    parser.add_argument("--out", type=Path, default=OUT)
    args, _ = parser.parse_known_args()
    QUICK, CASE, UNTIL_VOLUME, JOBS, RANKS, OUT = (args.quick, args.case, args.until_volume, args.jobs,
                                                   args.ranks, args.out)

# %% [markdown]
# ## The study: the levels, each a process of its own

# %%
model, overrides = (QUICK_MODEL, list(QUICK_OVERRIDES)) if QUICK else \
    (CASE, [*BASE_MESH, f"run.volume_end={UNTIL_VOLUME}"])
REPORT = refinement_study(model, overrides, LEVELS, OUT, jobs=JOBS, ranks=RANKS)

# %% [markdown]
# ## The table

# %%
if is_writer():
    print(f"{model}: " + " ".join(overrides))
    print(f"{'refine':>6s} {'cells':>7s} {'dofs':>7s} {'steps':>6s} {'wall s':>8s}  termination")
    for row in REPORT["levels"]:
        print(f"{row['refine']:6d} {row['cells'] or 0:7d} {row['dofs'] or 0:7d} {row['steps'] or 0:6d} "
              f"{row['wall_seconds'] or 0:8.1f}  {row['termination']}")
    for q in REPORT["quantities"]:
        values = " ".join("-" if v is None else f"{v:.6g}" for v in q["values"])
        bar = f"GCI {100 * q['gci']:.2g} %, order {q['order']:.2f}" if q["order"] is not None else q["note"]
        print(f"{q['name']} [{q['unit']}]: {values}  ({bar})")
    print(f"wrote {OUT}/refine.json, refine.png")
    show(OUT / "refine.png")
MPI.COMM_WORLD.Barrier()  # the other ranks go on once rank 0 has written the pictures
