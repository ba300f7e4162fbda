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
# # Implicit against explicit on the same model
#
# The publication integrated the model with central differences (explicit,
# lumped mass, a time step below the dilatational wave's crossing time of the
# smallest element).  Our implicit scheme (Newton, Newmark, adaptive steps)
# solves the same forms, material update, contact and loading.  This demo (the
# benchmark of the two schemes) runs both on each case up to a volume ratio and
# prints wall time, steps, residual assemblies and the pressure at equal V/V0 —
# agreement validates the implicit solver, the ratios say what it buys.  Each
# case's `compare.png` overlays the p-V curves.  The explicit scheme needs
# ~3e-5 t_i steps on the published mesh (~1 h to V/V0 = 1.1), so the default
# stops early; `--full` runs both schemes to the physical stop (tau_1 reaching
# E: hours for the explicit one) and compares the whole p-V curve.  A full
# comparison continues where it was: interrupt it (Ctrl-C, or the end of a
# batch job: a checkpoint is written) and start the same command again; a
# scheme that finished is read back, not run again.
#
# Run it as a script (the flags override the parameters below), or open it as a
# notebook (Jupyter with jupytext: each `# %%` is a cell) and edit the
# parameters' cell; `HATCHING_DEMO_QUICK=1` in the environment turns QUICK on
# (how the tests run the cells one by one).  The reports are left in `REPORT`.
#
#     .venv/bin/python demos/demo_implicit_vs_explicit.py                        # cases 1 and 4, published mesh
#     .venv/bin/python demos/demo_implicit_vs_explicit.py --cases case4 --until-volume 1.05
#     .venv/bin/python demos/demo_implicit_vs_explicit.py --quick                # coarse, fast loading (the tests)
#     .venv/bin/python demos/demo_implicit_vs_explicit.py --full --cases case1   # to the physical stop (hours)
#     .venv/bin/mpiexec -n 2 .venv/bin/python demos/demo_implicit_vs_explicit.py --quick

# %%
import argparse
import os
from pathlib import Path

from mpi4py import MPI

from hatching_fenicsx import parameters as P
from hatching_fenicsx.errors import UserError
from hatching_fenicsx.notebook import show
from hatching_fenicsx.studies.compare import compare

# %% [markdown]
# ## Parameters
#
# QUICK is the tests' reduced model: case 2 on a coarse mesh, the loading 8x
# faster (fewer explicit steps), in place of CASES.

# %%
QUICK = os.environ.get("HATCHING_DEMO_QUICK", "") not in ("", "0")
CASES = ["case1", "case4"]  # presets or TOML files
UNTIL_VOLUME = 1.1  # V/V0 at which both schemes stop
FULL = False  # True: both schemes to the physical stop instead (UNTIL_VOLUME unused), continued where they were
OUT = Path("results/demo_implicit_vs_explicit")  # a folder per case: implicit/, explicit/, compare.json, compare.png

QUICK_CASES = ["case2"]
QUICK_OVERRIDES = ("mesh.n_meridian=16", "mesh.n_thickness=1", "loading.pdot=3e-3")

# %% [markdown]
# Run as a script, the command line overrides them (`--cases`, `--until-volume`, `--full`,
# `--quick`, `--out DIR`); a notebook's kernel runs this cell too, and its own
# arguments (`-f kernel.json`) are ignored.

# %%
if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="implicit vs explicit: timings, steps, p-V agreement",
                                     allow_abbrev=False)
    parser.add_argument("--cases", nargs="+", default=CASES, help="presets or TOML files")
    parser.add_argument("--until-volume", type=float, default=UNTIL_VOLUME,
                        help=f"V/V0 at which both stop (default {UNTIL_VOLUME})")
    parser.add_argument("--full", action="store_true", default=FULL,
                        help="both schemes to the physical stop, continuing an interrupted comparison")
    parser.add_argument("--quick", action="store_true", default=QUICK,
                        help="case 2, coarse mesh, fast loading (the tests)")
    parser.add_argument("--out", type=Path, default=OUT)
    args, _ = parser.parse_known_args()
    QUICK, CASES, UNTIL_VOLUME, OUT, FULL = args.quick, args.cases, args.until_volume, args.out, args.full

# %% [markdown]
# ## The models
#
# Every case's input is checked before the first (long) run starts.

# %%
cases, overrides = (QUICK_CASES, list(QUICK_OVERRIDES)) if QUICK else (CASES, [])
models = [P.load(case, overrides if FULL else [*overrides, f"run.volume_end={UNTIL_VOLUME}"]) for case in cases]

# %% [markdown]
# ## Both schemes on each case, and the table of each case

# %%
comm = MPI.COMM_WORLD
REPORT = {}
for params in models:
    out = OUT / params.name
    try:
        report = REPORT[params.name] = compare(params, out, comm, progress=False if QUICK else None, resume=FULL,
                                               overwrite=not FULL)
    except UserError as exc:  # e.g. a folder holding a run of other parameters, which is kept
        if comm.rank == 0:
            print(f"{params.name}: {exc}")
        raise SystemExit(2) from None
    except KeyboardInterrupt:  # SIGINT/SIGTERM: the running scheme wrote its checkpoint
        if comm.rank == 0:
            print(f"{params.name}: interrupted; the same command continues it" if FULL else f"{params.name}: interrupted")
        raise SystemExit(4) from None
    if comm.rank == 0:
        print(f"{params.name} to " + ("the physical stop:" if FULL else f"V/V0 = {params.run.volume_end}:"))
        print(f"{'scheme':9s} {'wall s':>9s} {'steps':>9s} {'residuals':>10s}  termination")
        for scheme, r in report["schemes"].items():
            print(f"{scheme:9s} {r['wall_seconds']:9.1f} {r['steps']:9d} {r['residual_assemblies']:10d}  "
                  f"{r['termination']}")
        ratios = report["ratios_explicit_over_implicit"]
        print(f"explicit/implicit: wall {ratios['wall_seconds']:.1f}x, steps {ratios['steps']:.0f}x, "
              f"residual assemblies {ratios['residual_assemblies']:.1f}x")
        print("relative pressure difference at equal V/V0: "
              + ", ".join(f"{v}: {d:.2e}" for v, d in report["relative_pressure_difference"].items()))
        whole = report["whole_curve"]
        if whole["max_relative_pressure_difference"] is not None:
            print(f"largest over the whole common curve (V/V0 {whole['volume_ratio_range'][0]:g} to "
                  f"{whole['volume_ratio_range'][1]:.3g}): {whole['max_relative_pressure_difference']:.2e} "
                  f"at V/V0 = {whole['at_volume_ratio']:.3g}")
        print(f"wrote {out}/compare.json, compare.png", flush=True)
        show(out / "compare.png")
    comm.Barrier()  # the other ranks go on once rank 0 has written the pictures
