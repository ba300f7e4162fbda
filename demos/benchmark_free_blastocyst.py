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
# # Benchmark: the free blastocyst on the published mesh (implicit scheme)
#
# The blastocyst shell alone (case-1 material, viscous medium) under the rising
# pressure, from rest through its pressure maximum to the tau_1 limit.  Prints
# steps, Newton iterations, wall seconds and where the time goes (assembly,
# linear solve, stress update).  Not a test: run it as a script (the flags
# override the parameters below), or open it as a notebook (Jupyter with
# jupytext: each `# %%` is a cell) and edit the parameters' cell;
# `HATCHING_DEMO_QUICK=1` in the environment turns QUICK on (a coarse 16 x 1
# mesh: how the tests run the cells one by one).  The run's summary is left in
# `SUMMARY`.
#
#     .venv/bin/python demos/benchmark_free_blastocyst.py [--refine N]

# %%
import argparse
import json
import os
from pathlib import Path

from mpi4py import MPI

from hatching_fenicsx import parameters as P
from hatching_fenicsx.notebook import show
from hatching_fenicsx import run  # a run into its folder (simulation/job.py), overwriting the demo's last

# %% [markdown]
# ## Parameters

# %%
QUICK = os.environ.get("HATCHING_DEMO_QUICK", "") not in ("", "0")  # a coarse 16 x 1 mesh instead of 92 x 5
REFINE = 1  # multiplies both element counts of the mesh
OUT = Path("results/benchmark_free_blastocyst")

QUICK_OVERRIDES = ("mesh.n_meridian=16", "mesh.n_thickness=1")

# %% [markdown]
# Run as a script, the command line overrides them (`--refine N`, `--quick`,
# `--out DIR`); a notebook's kernel runs this cell too, and its own arguments
# (`-f kernel.json`) are ignored.

# %%
if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="benchmark: the free blastocyst, implicit scheme",
                                     allow_abbrev=False)
    parser.add_argument("--refine", type=int, default=REFINE)
    parser.add_argument("--quick", action="store_true", default=QUICK, help="a coarse 16 x 1 mesh")
    parser.add_argument("--out", type=Path, default=OUT)
    args, _ = parser.parse_known_args()
    QUICK, REFINE, OUT = args.quick, args.refine, args.out

# %% [markdown]
# ## The run

# %%
params = P.load("free-blastocyst", [*(QUICK_OVERRIDES if QUICK else ()), f"mesh.refine={REFINE}"])
result = run(params, OUT, overwrite=True)
SUMMARY = result.summary

# %% [markdown]
# ## Where the time goes

# %%
s = SUMMARY
t = s["timings"]


def seconds(key: str) -> float:
    return t.get(key, {}).get("seconds", 0.0)


newton = seconds("newton (all)")
assembly = seconds("assemble residual") + seconds("assemble jacobian")
if MPI.COMM_WORLD.rank == 0:
    print(f"cells {sum(s['cells'].values())}, dofs {s['dofs']}, termination: {s['termination']}")
    print(f"steps {s['steps']}, rejected {s['rejected_steps']}, Newton iterations {s['newton_iterations']}, "
          f"residual assemblies {s['residual_assemblies']}")
    print(f"wall {s['wall_seconds']:.2f} s: setup {seconds('setup'):.2f} s, Newton {newton:.2f} s "
          f"(assembly {assembly:.2f} s = {assembly / newton:.0%}, linear solve and SNES {newton - assembly:.2f} s "
          f"= {(newton - assembly) / newton:.0%}), stress update/commit {seconds('commit'):.2f} s, "
          f"observables {seconds('observe'):.2f} s")
    print(f"per Newton iteration {1e3 * newton / max(s['newton_iterations'], 1):.1f} ms")
    print(json.dumps(s["final"]))
    show(OUT / "pv.png")
