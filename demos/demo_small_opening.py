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
import argparse
from pathlib import Path

from mpi4py import MPI

from hatching_fenicsx import parameters as P
from hatching_fenicsx.report import overlay_and_table
from hatching_fenicsx.runner import Simulation, run
from hatching_fenicsx.snapshots import SnapshotRenderer

CASES = ("case5", "case6")
QUICK = ("mesh.n_meridian=24", "mesh.n_thickness=2", "run.volume_end=1.3")


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description="published cases 5-6: p-V, snapshots, tau_1 at the last state")
    parser.add_argument("--quick", action="store_true", help="coarse mesh, stop at V/V0 = 1.3 (what the tests run)")
    parser.add_argument("--out", type=Path, default=Path("results/demo_small_opening"))
    args = parser.parse_args(argv)
    comm = MPI.COMM_WORLD
    overrides = list(QUICK) if args.quick else []
    snapshots = (1.1, 1.2) if args.quick else (1.5, 3.0, 10.0)

    # %% [markdown]
    # ## Run both cases; draw the last state as well

    # %%
    for case in CASES:
        params = P.load(case, overrides)
        sim = Simulation(params, comm)
        result = run(params, args.out / case, comm, sim=sim, snapshots=snapshots,
                     progress=False if args.quick else None)
        last = SnapshotRenderer(sim, args.out / case).render(result.history[-1])
        if comm.rank == 0:
            final = result.summary["final"]
            print(f"{case}: {result.termination}; last state p = {final['pressure']:.5f} E_i^a, "
                  f"V/V0 = {final['volume_ratio']:.3f}, tau_1 max = {final['tau1_max']:.3f} E_i^a -> {last}")

    # %% [markdown]
    # ## p-V of both cases and the table

    # %%
    rows, table = overlay_and_table([args.out / case for case in CASES], args.out / "pv_cases_5-6.png",
                                    "small opening (theta0 = 21.5 deg): cases 5-6")
    if comm.rank == 0:
        print(table)
        print(f"wrote {args.out}/pv_cases_5-6.png and each case's snapshot_*.png")
    return rows


if __name__ == "__main__":
    main()
