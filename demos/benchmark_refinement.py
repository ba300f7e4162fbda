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
# # Benchmark: the cost of a run under mesh refinement, implicit against explicit
#
# For each refinement level (both element counts times 1, 2, 4 by default)
# one case runs twice, each run a process of its own, one after the other:
#
# * the implicit scheme from p = 0 to `T_END` t_i (default 30 t_i: case 1's
#   limit point, before the separation; `--t-end inf` for the whole run);
# * the explicit scheme for a short span, `EXPLICIT_SPAN / refine` t_i (about
#   the same number of steps at every level: its stable step shrinks with the
#   element size), whose cost per t_i is its wall time less the set-up over
#   the span.
#
# The table gives per level the dofs, the implicit run's steps, Newton
# iterations, milliseconds per iteration split into the form Jacobian, the
# form residual, the contact Jacobian and residual and the rest (LU, SNES),
# its wall time and cost per t_i, the explicit cost per t_i, their ratio, and
# the peak resident memory (the largest process so far: the levels run in
# ascending order), and draws both against the dofs (refinement_cost.png).
# So the growth of the implicit/explicit cost ratio with refinement is a
# measured figure.
#
# Not a test.  Timings mean something only on an otherwise idle machine (one
# core a run): say what else was running with the figures.  Run it as a script
# (the flags override the parameters below) or open it as a notebook (Jupyter
# with jupytext); `HATCHING_DEMO_QUICK=1` turns QUICK on (a coarse 24 x 2 mesh,
# levels 1 and 2, short spans: how the tests run it).  The rows are left in
# `ROWS` and written to benchmark.json.
#
#     .venv/bin/python demos/benchmark_refinement.py                      # levels 1, 2, 4 of case 1
#     .venv/bin/python demos/benchmark_refinement.py --levels 1 2 --t-end inf   # whole runs

# %%
import argparse
import json
import math
import os
import resource
from pathlib import Path

import matplotlib.pyplot as plt

from hatching_fenicsx import parameters as P
from hatching_fenicsx.notebook import show
from hatching_fenicsx.studies.engine import Case, run_cases
from hatching_fenicsx.timing import ITERATION_COLUMNS, iteration_columns, iteration_split

plt.switch_backend("Agg")  # the figure is written to a file (and shown inline in a notebook from it)

# %% [markdown]
# ## Parameters

# %%
QUICK = os.environ.get("HATCHING_DEMO_QUICK", "") not in ("", "0")
CASE = "case1"  # preset or TOML file
LEVELS = (1, 2, 4)  # mesh.refine of each level
T_END = 30.0  # end of the implicit runs [t_i] (inf: the whole run)
EXPLICIT_SPAN = 0.01  # span of the explicit run at refine 1 [t_i], divided by the level
OUT = Path("results/benchmark_refinement")  # a folder per run, benchmark.json
QUICK_OVERRIDES = ("mesh.n_meridian=24", "mesh.n_thickness=2")  # QUICK: the coarse mesh ...
QUICK_LEVELS, QUICK_T_END, QUICK_SPAN = (1, 2), 16.0, 0.002  # ... its levels, spans [t_i]

# %% [markdown]
# Run as a script, the command line overrides them; a notebook's kernel runs
# this cell too, and its own arguments (`-f kernel.json`) are ignored.

# %%
if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="implicit and explicit cost per level of mesh refinement",
                                     allow_abbrev=False)
    parser.add_argument("--quick", action="store_true", default=QUICK, help="coarse mesh, levels 1 and 2, "
                        "short spans (what the tests run)")
    parser.add_argument("--case", default=CASE, help="preset or TOML file")
    parser.add_argument("--levels", type=int, nargs="+", default=None, help="mesh.refine of each level")
    parser.add_argument("--t-end", type=float, default=None, help="end of the implicit runs [t_i] (inf: whole)")
    parser.add_argument("--explicit-span", type=float, default=None,
                        help="span of the explicit run at refine 1 [t_i] (divided by the level)")
    parser.add_argument("--out", type=Path, default=OUT)
    args, _ = parser.parse_known_args()
    QUICK, CASE, OUT = args.quick, args.case, args.out
    LEVELS = tuple(args.levels) if args.levels is not None else LEVELS
    T_END = args.t_end if args.t_end is not None else T_END
    EXPLICIT_SPAN = args.explicit_span if args.explicit_span is not None else EXPLICIT_SPAN
if QUICK:
    LEVELS, T_END, EXPLICIT_SPAN = QUICK_LEVELS, QUICK_T_END, QUICK_SPAN
BASE = QUICK_OVERRIDES if QUICK else ()
if not LEVELS or min(LEVELS) < 1 or not EXPLICIT_SPAN > 0 or not T_END > 0:
    raise SystemExit(f"levels {LEVELS}, t_end {T_END}, explicit span {EXPLICIT_SPAN}: give levels >= 1 and "
                     "positive spans")

# %% [markdown]
# ## The runs
#
# Every run's input is checked before the first one starts.

# %%
def level_cases(refine: int) -> tuple[Case, Case]:
    """(implicit, explicit) runs of one level."""
    common = (*BASE, f"mesh.refine={refine}")
    implicit = (*common, *([f"run.t_end={T_END}"] if math.isfinite(T_END) else []))
    explicit = (*common, f"run.t_end={EXPLICIT_SPAN / refine}")
    return (Case(f"implicit_{refine}", CASE, OUT / f"implicit_refine_{refine}", implicit),
            Case(f"explicit_{refine}", CASE, OUT / f"explicit_refine_{refine}", explicit, scheme="explicit"))


for refine in sorted(LEVELS):
    for case in level_cases(refine):
        P.load(CASE, [*case.overrides, f"run.scheme={case.scheme}"])
RESULTS = {}
for refine in sorted(LEVELS):
    implicit, explicit = (run_cases([case])[0] for case in level_cases(refine))
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024  # [MiB] (Linux: KiB)
    RESULTS[refine] = (implicit, explicit, peak)

# %% [markdown]
# ## Per level
#
# The cost per t_i of a run is its wall time less the set-up (mesh, forms)
# over the span it ran.

# %%
def cost_per_time(summary: dict) -> float:
    """Wall seconds per t_i of a run after its set-up."""
    setup = summary["timings"].get("setup", {}).get("seconds", 0.0)
    return (summary["wall_seconds"] - setup) / max(summary["final"]["time"], 1e-300)


def level_row(refine: int, implicit, explicit, peak_mib: float) -> dict:
    """One level's figures (None where a run wrote no summary)."""
    row = {"refine": refine, "exit_status": [implicit.exit_status, explicit.exit_status], "peak_mib": peak_mib}
    if implicit.summary is None or explicit.summary is None:
        return row
    s, e = implicit.summary, explicit.summary
    ms = iteration_split(s["timings"], s["newton_iterations"])
    row.update(dofs=s["dofs"], steps=s["steps"], rejected=s["rejected_steps"], newton_iterations=s["newton_iterations"],
               ms_per_iteration=ms, wall_seconds=s["wall_seconds"], t_end=s["final"]["time"],
               termination=s["termination"], implicit_s_per_t=cost_per_time(s),
               explicit_steps=e["steps"], explicit_span=e["final"]["time"], explicit_s_per_t=cost_per_time(e))
    row["implicit_over_explicit"] = row["implicit_s_per_t"] / row["explicit_s_per_t"]
    return row


ROWS = [level_row(refine, *RESULTS[refine]) for refine in sorted(RESULTS)]
print(f"{CASE}{' (QUICK)' if QUICK else ''}: implicit to t = {T_END:g} t_i, explicit for {EXPLICIT_SPAN:g}/refine t_i")
print(f"{'refine':>6s} {'dofs':>7s} {'steps':>6s} {'its':>6s}  ms/it: " + iteration_columns()
      + f" {'total':>7s} {'wall s':>7s} {'impl s/t':>9s} {'expl s/t':>9s} {'ratio':>7s} {'MiB':>6s}")
for row in ROWS:
    if "dofs" not in row:
        print(f"{row['refine']:6d} no summary (exit {row['exit_status']})")
        continue
    ms = row["ms_per_iteration"]
    print(f"{row['refine']:6d} {row['dofs']:7d} {row['steps']:6d} {row['newton_iterations']:6d}         "
          + iteration_columns(ms) + f" {ms['total']:7.2f} {row['wall_seconds']:7.1f} "
          f"{row['implicit_s_per_t']:9.3g} {row['explicit_s_per_t']:9.3g} {row['implicit_over_explicit']:7.3g} "
          f"{row['peak_mib']:6.0f}")

# %% [markdown]
# ## Growth with refinement
#
# Each level against the first: the dofs, the implicit run's wall time, its
# cost per Newton iteration and the implicit/explicit cost ratio.

# %%
GROWTH = []
done = [row for row in ROWS if "dofs" in row]
for row in done[1:]:
    base = done[0]
    GROWTH.append({"refine": row["refine"], "dofs": row["dofs"] / base["dofs"],
                   "wall": row["wall_seconds"] / base["wall_seconds"],
                   "ms_per_iteration": row["ms_per_iteration"]["total"] / base["ms_per_iteration"]["total"],
                   "ratio": row["implicit_over_explicit"] / base["implicit_over_explicit"]})
    g = GROWTH[-1]
    print(f"refine {row['refine']} / {base['refine']}: dofs x{g['dofs']:.2f}, implicit wall x{g['wall']:.2f}, "
          f"ms per iteration x{g['ms_per_iteration']:.2f}, implicit/explicit cost ratio x{g['ratio']:.2f}")

# %% [markdown]
# ## The figure
#
# Left: milliseconds per Newton iteration by part against the dofs; right:
# the cost per t_i of both schemes (log-log).

# %%
OUT.mkdir(parents=True, exist_ok=True)
if done:
    dofs = [row["dofs"] for row in done]
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    for name in [*ITERATION_COLUMNS, "total"]:
        left.loglog(dofs, [row["ms_per_iteration"][name] for row in done], "o-", label=name)
    left.set(xlabel="dofs", ylabel="ms per Newton iteration", title=f"{CASE}: an implicit iteration")
    left.legend(fontsize=8)
    right.loglog(dofs, [row["implicit_s_per_t"] for row in done], "o-", label="implicit")
    right.loglog(dofs, [row["explicit_s_per_t"] for row in done], "s-", label="explicit")
    right.set(xlabel="dofs", ylabel="wall seconds per t_i", title="cost per unit of time")
    right.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(OUT / "refinement_cost.png", dpi=100)
    plt.close(fig)
    show(OUT / "refinement_cost.png")
(OUT / "benchmark.json").write_text(json.dumps({"case": CASE, "quick": QUICK,
                                                "t_end": T_END if math.isfinite(T_END) else None,
                                                "explicit_span": EXPLICIT_SPAN, "rows": ROWS, "growth": GROWTH},
                                               indent=2) + "\n")
print(f"wrote {OUT / 'benchmark.json'}")
