# ---
# jupytext: {text_representation: {format_name: percent}}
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
#     .venv/bin/python demos/demo_large_opening.py            # published mesh, ~15 min
#     .venv/bin/python demos/demo_large_opening.py --quick    # coarse mesh, early stop (the tests)
#     mpiexec -n 2 .venv/bin/python demos/demo_large_opening.py --quick

# %%
from pathlib import Path

from mpi4py import MPI

from hatching_fenicsx.report import overlay_and_table
from hatching_fenicsx.sweep import Case, published_cases_arguments, run_cases

CASES = ("case1", "case2", "case3", "case4")


def main(argv=None) -> list[dict]:
    args, overrides = published_cases_arguments(
        "published cases 1-4: p-V overlay, snapshots of case 4, table",
        quick_volume=1.5, default_out=Path("results/demo_large_opening"), cases=CASES, argv=argv)
    # snapshots of case 4: bulging through the opening, separation, the blastocyst outside
    snapshots = (1.2, 1.4) if args.quick else (1.5, 3.0, 10.0)

    # %% [markdown]
    # ## Run the four cases (each its own process; under mpiexec one after the other on all ranks)

    # %%
    run_cases([Case(case, case, args.out / case, overrides, snapshots=snapshots if case == "case4" else ())
               for case in CASES], jobs=args.jobs)

    # %% [markdown]
    # ## p-V overlay and the table

    # %%
    rows, table = overlay_and_table([args.out / case for case in CASES], args.out / "pv_cases_1-4.png",
                                    "large opening (theta0 = 47 deg): cases 1-4")
    if MPI.COMM_WORLD.rank == 0:
        print(table)
        print(f"wrote {args.out}/pv_cases_1-4.png; snapshots of case 4 in {args.out}/case4/snapshot_*.png")
    return rows


if __name__ == "__main__":
    main()
