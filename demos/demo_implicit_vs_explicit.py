# ---
# jupytext: {text_representation: {format_name: percent}}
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
# stops early.
#
#     .venv/bin/python demos/demo_implicit_vs_explicit.py                        # cases 1 and 4, published mesh
#     .venv/bin/python demos/demo_implicit_vs_explicit.py --cases case4 --until-volume 1.05
#     .venv/bin/python demos/demo_implicit_vs_explicit.py --quick                # coarse, fast loading (the tests)

# %%
import argparse
from pathlib import Path

from mpi4py import MPI

from hatching_fenicsx import parameters as P
from hatching_fenicsx.compare import compare

#: the tests' reduced model: coarse mesh, loading 8x faster (fewer explicit steps), viscous medium
QUICK = ("mesh.n_meridian=16", "mesh.n_thickness=1", "loading.pdot=3e-3")


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description="implicit vs explicit: timings, steps, p-V agreement")
    parser.add_argument("--cases", nargs="+", default=["case1", "case4"], help="presets or TOML files")
    parser.add_argument("--until-volume", type=float, default=1.1, help="V/V0 at which both stop (default 1.1)")
    parser.add_argument("--quick", action="store_true", help="case 2, coarse mesh, fast loading (the tests)")
    parser.add_argument("--out", type=Path, default=Path("results/demo_implicit_vs_explicit"))
    args = parser.parse_args(argv)
    cases, overrides = (["case2"], list(QUICK)) if args.quick else (args.cases, [])
    # every case's input is checked before the first (long) run starts
    models = [P.load(case, [*overrides, f"run.volume_end={args.until_volume}"]) for case in cases]
    return {params.name: compare_one(params, args.out / params.name, args.quick) for params in models}


def compare_one(params: P.Parameters, out: Path, quick: bool) -> dict:
    comm = MPI.COMM_WORLD
    report = compare(params, out, comm, progress=False if quick else None)

    # %% [markdown]
    # ## The table of one case

    # %%
    if comm.rank == 0:
        print(f"{params.name} to V/V0 = {params.run.volume_end}:")
        print(f"{'scheme':9s} {'wall s':>9s} {'steps':>9s} {'residuals':>10s}  termination")
        for scheme, r in report["schemes"].items():
            print(f"{scheme:9s} {r['wall_seconds']:9.1f} {r['steps']:9d} {r['residual_assemblies']:10d}  "
                  f"{r['termination']}")
        ratios = report["ratios_explicit_over_implicit"]
        print(f"explicit/implicit: wall {ratios['wall_seconds']:.1f}x, steps {ratios['steps']:.0f}x, "
              f"residual assemblies {ratios['residual_assemblies']:.1f}x")
        print("relative pressure difference at equal V/V0: "
              + ", ".join(f"{v}: {d:.2e}" for v, d in report["relative_pressure_difference"].items()))
        print(f"wrote {out}/compare.json, compare.png", flush=True)
    MPI.COMM_WORLD.Barrier()  # the other ranks return once rank 0 has written the pictures
    return report


if __name__ == "__main__":
    main()
