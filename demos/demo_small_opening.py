# ---
# jupytext: {text_representation: {format_name: percent}}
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
#     .venv/bin/python demos/demo_small_opening.py            # published mesh
#     .venv/bin/python demos/demo_small_opening.py --quick    # coarse mesh, early stop (the tests)

# %%
from pathlib import Path

from mpi4py import MPI

from hatching_fenicsx.report import overlay_and_table
from hatching_fenicsx.sweep import Case, published_cases_arguments, run_cases

CASES = ("case5", "case6")


def main(argv=None) -> list[dict]:
    args, overrides = published_cases_arguments(
        "published cases 5-6: p-V, snapshots, tau_1 at the last state",
        quick_volume=1.3, default_out=Path("results/demo_small_opening"), cases=CASES, argv=argv)
    snapshots = (1.1, 1.2) if args.quick else (1.5, 3.0, 10.0)

    # %% [markdown]
    # ## Run both cases; draw the last state as well (where tau_1 is about to end the calculation)

    # %%
    results = run_cases([Case(case, case, args.out / case, overrides, snapshots=snapshots, snapshot_last=True)
                         for case in CASES], jobs=args.jobs)

    # %% [markdown]
    # ## p-V of both cases and the table

    # %%
    rows, table = overlay_and_table([args.out / case for case in CASES], args.out / "pv_cases_5-6.png",
                                    "small opening (theta0 = 21.5 deg): cases 5-6")
    if MPI.COMM_WORLD.rank == 0:
        for result in results:
            final = (result.summary or {}).get("final", {})
            print(f"{result.case.label}: exit {result.exit_status}, last state p = {final.get('pressure', float('nan')):.5f}"
                  f" E_i^a, V/V0 = {final.get('volume_ratio', float('nan')):.3f}, "
                  f"tau_1 max = {final.get('tau1_max', float('nan')):.3f} E_i^a")
        print(table)
        print(f"wrote {args.out}/pv_cases_5-6.png and each case's snapshot_*.png (the last one: the last state)")
    return rows


if __name__ == "__main__":
    main()
