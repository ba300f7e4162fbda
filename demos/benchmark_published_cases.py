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
# # Benchmark: the six published cases on the published mesh (implicit scheme)
#
# Each case runs from p = 0 to its physical stop (tau_1 reaching the shell's
# E) as a process of its own, JOBS at a time.  For each case the table gives
# the accepted steps, the rejected ones by reason, the failed modified-Newton
# solves retried with full Newton, the Newton iterations (per step), the wall
# time and the milliseconds per Newton iteration split into the form
# Jacobian, the form residual, the contact Jacobian, the contact residual and
# the rest (LU factorisation and solve, SNES), from the run's
# summary.json timings.  The goals of the step-control and cost work are
# printed beside: case 1 within 20 s, every case within 3 min, rejected steps
# at most 10 % of the accepted ones, at most 4 Newton iterations per step.
#
# Not a test.  Timings mean something only on an otherwise idle machine:
# run it with JOBS = 1 (one core per case and nothing else running) and say
# so with the figures.  Run it as a script (the flags override the
# parameters below), or open it as a notebook (Jupyter with jupytext: each
# `# %%` is a cell); `HATCHING_DEMO_QUICK=1` in the environment turns QUICK
# on (a coarse 24 x 2 mesh, each case stopped at V/V0 = 1.5: how the tests run
# it).  The table's rows are left in `ROWS`, and written to benchmark.json.
#
#     .venv/bin/python demos/benchmark_published_cases.py            # ~11 min on one core
#     .venv/bin/python demos/benchmark_published_cases.py --jobs 2   # two cases at a time (timings shared)

# %%
import json
import os
from pathlib import Path

from hatching_fenicsx.studies.demo_options import checked_overrides, published_cases_options
from hatching_fenicsx.studies.engine import Case, run_cases
from hatching_fenicsx.timing import iteration_columns, iteration_split

# %% [markdown]
# ## Parameters

# %%
QUICK = os.environ.get("HATCHING_DEMO_QUICK", "") not in ("", "0")
JOBS = 1  # cases run at the same time (processes)
OUT = Path("results/benchmark_published_cases")  # a folder per case, benchmark.json

CASES = ("case1", "case2", "case3", "case4", "case5", "case6")
QUICK_VOLUME = 1.5  # V/V0 at which QUICK stops each case
#: goals: wall seconds of case 1 and of any case, rejected per accepted step, Newton iterations per step
GOALS = {"case1_wall_s": 20.0, "any_wall_s": 180.0, "rejected_per_step": 0.10, "newton_per_step": 4.0}

# %% [markdown]
# Run as a script, the command line overrides them (`--quick`, `--jobs N`,
# `--out DIR`); a notebook's kernel runs this cell too, and its own arguments
# (`-f kernel.json`) are ignored.

# %%
if __name__ == "__main__":
    QUICK, JOBS, OUT = published_cases_options("the six published cases: steps, rejections, Newton iterations, "
                                               "cost per iteration", QUICK, JOBS, OUT, QUICK_VOLUME)

# %% [markdown]
# ## The runs
#
# Every case's input is checked before the first one starts; a case that
# fails is reported with its exit status and the others go on.

# %%
overrides = checked_overrides(CASES, QUICK, QUICK_VOLUME)
results = run_cases([Case(case, case, OUT / case, overrides) for case in CASES], jobs=JOBS)

# %% [markdown]
# ## Where the time goes
#
# The form Jacobian and residual are DOLFINx assemblies of the generated
# kernels; the contact terms are the springs' own NumPy code; "rest" is
# everything else inside the Newton solve (MUMPS factorisation and
# triangular solves, SNES and the line search).

# %%
def benchmark_row(result) -> dict:
    """One case's figures from its summary.json (None where the run wrote none)."""
    s = result.summary
    if s is None:
        return {"case": result.case.label, "exit_status": result.exit_status}
    ms = iteration_split(s["timings"], s["newton_iterations"])
    total = ms.pop("total")
    return {"case": result.case.label, "exit_status": result.exit_status, "termination": s["termination"],
            "steps": s["steps"], "rejected": s["rejected_steps"], "rejections": s["rejections"],
            "full_newton_retries": s["full_newton_retries"],
            "newton_iterations": s["newton_iterations"], "newton_per_step": s["newton_iterations"] / max(s["steps"], 1),
            "wall_seconds": s["wall_seconds"], "ms_per_iteration": ms,
            "ms_per_iteration_total": total}


ROWS = [benchmark_row(r) for r in results]
header = (f"{'case':6s} {'steps':>6s} {'rej':>5s} {'Newton':>7s} {'/step':>6s} {'wall s':>8s}  ms/it: "
          + iteration_columns() + "  termination")
print(header)
for row in ROWS:
    if "steps" not in row:
        print(f"{row['case']:6s} no summary (exit {row['exit_status']})")
        continue
    ms = row["ms_per_iteration"]
    print(f"{row['case']:6s} {row['steps']:6d} {row['rejected']:5d} {row['newton_iterations']:7d} "
          f"{row['newton_per_step']:6.2f} {row['wall_seconds']:8.1f}         "
          + iteration_columns(ms) + f"  {row['termination']}")
    reasons = ", ".join(f"{reason} {count}" for reason, count in sorted(row["rejections"].items()))
    print(f"{'':6s} rejected by reason: {reasons or 'none'}; failed modified-Newton solves retried with full "
          f"Newton: {row['full_newton_retries']}")

# %% [markdown]
# ## Against the goals

# %%
finished = [row for row in ROWS if "steps" in row]
case1 = next((row for row in finished if row["case"] == "case1"), None)
verdicts = {
    "case1_wall_s": case1 is not None and case1["wall_seconds"] <= GOALS["case1_wall_s"],
    "any_wall_s": all(row["wall_seconds"] <= GOALS["any_wall_s"] for row in finished),
    "rejected_per_step": all(row["rejected"] <= GOALS["rejected_per_step"] * row["steps"] for row in finished),
    "newton_per_step": all(row["newton_per_step"] <= GOALS["newton_per_step"] for row in finished),
}
for goal, met in verdicts.items():
    print(f"goal {goal} <= {GOALS[goal]:g}: {'met' if met else 'not met'}")
OUT.mkdir(parents=True, exist_ok=True)
(OUT / "benchmark.json").write_text(json.dumps({"quick": QUICK, "jobs": JOBS, "rows": ROWS, "goals": GOALS,
                                                "verdicts": verdicts}, indent=2) + "\n")
print(f"wrote {OUT / 'benchmark.json'}")
