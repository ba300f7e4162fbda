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
# volume outside the zona, see events.py: reached even when the calculation
# ends before the escape is complete, as with a viscous medium), in hours with
# t_i = 20 min; the pressure is p/E_i^a at that event.  The time of
# `escape_complete` (no contact left, 90 % outside) is shown where reached.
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
import json
import os
from pathlib import Path

from mpi4py import MPI

from hatching_fenicsx import parameters as P
from hatching_fenicsx.sweep import Case, is_writer, run_cases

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
OUT = Path("results/demo_opening_sweep")  # a folder per opening, opening_sweep.json, opening_sweep.png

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
# ## The cases, one per opening
#
# Bad input is refused before anything runs.

# %%
openings = OPENINGS or (QUICK_OPENINGS if QUICK else PUBLISHED_OPENINGS)
overrides = list(QUICK_OVERRIDES) if QUICK else []
for theta0 in openings:
    P.load(CASE, [*overrides, f"geometry.theta0={theta0}"])
cases = [Case(f"theta0={theta0:g}", CASE, OUT / f"theta0_{theta0:g}", (*overrides, f"geometry.theta0={theta0}"))
         for theta0 in openings]
results = run_cases(cases, jobs=JOBS, ranks=RANKS)

# %% [markdown]
# ## The table

# %%
ROWS = []
for theta0, result in zip(openings, results):
    s = result.summary or {}
    events = {e["name"]: e for e in s.get("events", [])}
    half, complete = events.get("half_escaped"), events.get("escape_complete")
    ROWS.append({"theta0_requested": theta0, "theta0": s.get("theta0_deg"), "exit_status": result.exit_status,
                 "termination": s.get("termination"),
                 "escape_hours": half["hours"] if half else None,
                 "escape_pressure": half["pressure"] if half else None,
                 "escape_complete_hours": complete["hours"] if complete else None})
if is_writer():
    (OUT / "opening_sweep.json").write_text(json.dumps(ROWS, indent=2) + "\n")
    print(f"{'theta0 deg':>10s} {'half out h':>10s} {'p half out':>11s} {'all out h':>10s}  termination")
    for r in ROWS:
        cells = [f"{r[k]:{w}.{d}f}" if r[k] is not None else f"{'-':>{w}s}"
                 for k, w, d in (("escape_hours", 10, 2), ("escape_pressure", 11, 5), ("escape_complete_hours", 10, 2))]
        angle = r["theta0"] if r["theta0"] is not None else r["theta0_requested"]
        print(f"{angle:10.2f} " + " ".join(cells) + f"  {r['termination']} (exit {r['exit_status']})")

# %% [markdown]
# ## The plot: hatching time and pressure against theta0 (drawn by rank 0)

# %%
if is_writer():
    from hatching_fenicsx.pictures import plt

    done = [r for r in ROWS if r["escape_hours"] is not None]
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    left.plot([r["theta0"] for r in done], [r["escape_hours"] for r in done], "o-")
    left.set_xlabel("opening half-angle theta0 [deg]")
    left.set_ylabel("hatching time (half escaped) [h], t_i = 20 min")
    right.plot([r["theta0"] for r in done], [r["escape_pressure"] for r in done], "s-")
    right.set_xlabel("opening half-angle theta0 [deg]")
    right.set_ylabel("pressure when half escaped p / E_i^a")
    for ax in (left, right):
        ax.grid(alpha=0.3)
    fig.suptitle(f"{CASE}: hatching against the opening ({len(done)} of {len(ROWS)} openings half escaped)")
    fig.tight_layout()
    fig.savefig(OUT / "opening_sweep.png", dpi=130)
    plt.close(fig)
    print(f"wrote {OUT}/opening_sweep.json, opening_sweep.png")
MPI.COMM_WORLD.Barrier()  # the other ranks go on once rank 0 has written the pictures
