# ---
# jupytext: {text_representation: {format_name: percent}}
# ---
# %% [markdown]
# # Benchmark: the free blastocyst on the published mesh (implicit scheme)
#
# The blastocyst shell alone (case-1 material, viscous medium) under the rising
# pressure, from rest through its pressure maximum to the tau_1 limit.  Prints
# steps, Newton iterations, wall seconds and where the time goes (assembly,
# linear solve, stress update).  Not a test: run it as
#
#     .venv/bin/python demos/benchmark_free_blastocyst.py [--refine N]

# %%
import argparse
import json
from pathlib import Path

from hatching_fenicsx import parameters as P
from hatching_fenicsx.runner import run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--refine", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("results/benchmark_free_blastocyst"))
    args = parser.parse_args()
    params = P.load("free-blastocyst", [f"mesh.refine={args.refine}"])
    result = run(params, args.out)
    s = result.summary
    t = s["timings"]
    seconds = lambda k: t.get(k, {}).get("seconds", 0.0)  # noqa: E731
    newton = seconds("newton (all)")
    assembly = seconds("assemble residual") + seconds("assemble jacobian")
    print(f"cells {sum(s['cells'].values())}, dofs {s['dofs']}, termination: {s['termination']}")
    print(f"steps {s['steps']}, rejected {s['rejected_steps']}, Newton iterations {s['newton_iterations']}, "
          f"residual assemblies {s['residual_assemblies']}")
    print(f"wall {s['wall_seconds']:.2f} s: setup {seconds('setup'):.2f} s, Newton {newton:.2f} s "
          f"(assembly {assembly:.2f} s = {assembly / newton:.0%}, linear solve and SNES {newton - assembly:.2f} s "
          f"= {(newton - assembly) / newton:.0%}), stress update/commit {seconds('commit'):.2f} s, "
          f"observables {seconds('observe'):.2f} s")
    print(f"per Newton iteration {1e3 * newton / max(s['newton_iterations'], 1):.1f} ms")
    print(json.dumps(s["final"]))


if __name__ == "__main__":
    main()
