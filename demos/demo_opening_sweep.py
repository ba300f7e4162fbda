# ---
# jupytext: {text_representation: {format_name: percent}}
# ---
# %% [markdown]
# # Hatching time and pressure against the size of the opening
#
# The prediction the model exists for: how long does the blastocyst take to
# escape, and at what pressure, for a given opening of the zona?  Case 2's
# material (linear blastocyst, viscous medium) is run for several opening
# half-angles theta0 (each rounded to whole elements of the mesh: the run's
# summary gives the angle used), each in its own process (`--jobs` at a time).
# A case that fails or never escapes keeps its results and shows '-'.
#
# The hatching time is the `half_escaped` event (half of the blastocyst's
# volume outside the zona, see events.py: reached even when the calculation
# ends before the escape is complete, as with a viscous medium), in hours with
# t_i = 20 min; the pressure is p/E_i^a at that event.  The time of
# `escape_complete` (no contact left, 90 % outside) is shown where reached.
#
#     .venv/bin/python demos/demo_opening_sweep.py --jobs 2        # published mesh, 6 openings
#     .venv/bin/python demos/demo_opening_sweep.py --quick         # coarse mesh, 2 openings (the tests)

# %%
import argparse
import json
from pathlib import Path

from mpi4py import MPI

from hatching_fenicsx import parameters as P
from hatching_fenicsx.sweep import Case, is_writer, run_cases

OPENINGS = (25.0, 32.0, 40.0, 47.0, 55.0, 65.0)
QUICK_OPENINGS = (40.0, 60.0)
QUICK = ("mesh.n_meridian=24", "mesh.n_thickness=2")


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description="hatching time and pressure against the opening theta0")
    parser.add_argument("--case", default="case2", help="preset or TOML file whose theta0 is varied")
    parser.add_argument("--openings", type=float, nargs="+", default=None, metavar="DEG")
    parser.add_argument("--jobs", type=int, default=1, help="cases run at the same time")
    parser.add_argument("--ranks", type=int, default=1, help="MPI ranks of each case")
    parser.add_argument("--quick", action="store_true", help="coarse mesh, two openings (the tests)")
    parser.add_argument("--out", type=Path, default=Path("results/demo_opening_sweep"))
    args = parser.parse_args(argv)
    openings = args.openings or (QUICK_OPENINGS if args.quick else OPENINGS)
    overrides = list(QUICK) if args.quick else []
    for theta0 in openings:  # bad input is refused before anything runs
        P.load(args.case, [*overrides, f"geometry.theta0={theta0}"])
    cases = [Case(f"theta0={theta0:g}", args.case, args.out / f"theta0_{theta0:g}",
                  (*overrides, f"geometry.theta0={theta0}")) for theta0 in openings]
    results = run_cases(cases, jobs=args.jobs, ranks=args.ranks)

    # %% [markdown]
    # ## Table and plot

    # %%
    rows = []
    for theta0, result in zip(openings, results):
        s = result.summary or {}
        events = {e["name"]: e for e in s.get("events", [])}
        half, complete = events.get("half_escaped"), events.get("escape_complete")
        rows.append({"theta0_requested": theta0, "theta0": s.get("theta0_deg"), "exit_status": result.exit_status,
                     "termination": s.get("termination"),
                     "escape_hours": half["hours"] if half else None,
                     "escape_pressure": half["pressure"] if half else None,
                     "escape_complete_hours": complete["hours"] if complete else None})
    if is_writer():
        (args.out / "opening_sweep.json").write_text(json.dumps(rows, indent=2) + "\n")
        print(f"{'theta0 deg':>10s} {'half out h':>10s} {'p half out':>11s} {'all out h':>10s}  termination")
        for r in rows:
            cells = [f"{r[k]:{w}.{d}f}" if r[k] is not None else f"{'-':>{w}s}"
                     for k, w, d in (("escape_hours", 10, 2), ("escape_pressure", 11, 5), ("escape_complete_hours", 10, 2))]
            angle = r["theta0"] if r["theta0"] is not None else r["theta0_requested"]
            print(f"{angle:10.2f} " + " ".join(cells) + f"  {r['termination']} (exit {r['exit_status']})")
        _picture(rows, args.case, args.out / "opening_sweep.png")
        print(f"wrote {args.out}/opening_sweep.json, opening_sweep.png")
    MPI.COMM_WORLD.Barrier()  # the other ranks return once rank 0 has written the pictures
    return rows


def _picture(rows, case, path):
    from hatching_fenicsx.pictures import plt

    done = [r for r in rows if r["escape_hours"] is not None]
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    left.plot([r["theta0"] for r in done], [r["escape_hours"] for r in done], "o-")
    left.set_xlabel("opening half-angle theta0 [deg]")
    left.set_ylabel("hatching time (half escaped) [h], t_i = 20 min")
    right.plot([r["theta0"] for r in done], [r["escape_pressure"] for r in done], "s-")
    right.set_xlabel("opening half-angle theta0 [deg]")
    right.set_ylabel("pressure when half escaped p / E_i^a")
    for ax in (left, right):
        ax.grid(alpha=0.3)
    fig.suptitle(f"{case}: hatching against the opening ({len(done)} of {len(rows)} openings half escaped)")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


if __name__ == "__main__":
    main()
