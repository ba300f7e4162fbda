# ---
# jupytext: {text_representation: {format_name: percent}}
# ---
# %% [markdown]
# # Benchmark: implicit against explicit on the published mesh
#
# Runs `hatching compare` for the published cases (default: 1 and 4) up to a
# volume ratio V/V0 (default 1.1: the explicit scheme needs ~3e-5 t_i steps on
# the published mesh, so a run through the escape takes hours), in one process
# one after the other, and prints wall time, steps and p-V agreement with the
# ratios explicit/implicit.  Not a test.
#
#     .venv/bin/python demos/benchmark_implicit_vs_explicit.py --cases case1 case4 --until-volume 1.1

# %%
import argparse
from pathlib import Path

from hatching_fenicsx import parameters as P
from hatching_fenicsx.compare import compare


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--cases", nargs="+", default=["case1", "case4"])
    parser.add_argument("--until-volume", type=float, default=1.1)
    parser.add_argument("--refine", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("results/benchmark_implicit_vs_explicit"))
    args = parser.parse_args()
    print(f"{'case':6s} {'scheme':9s} {'wall s':>9s} {'steps':>9s} {'residuals':>10s}")
    for case in args.cases:
        params = P.load(case, [f"run.volume_end={args.until_volume}", f"mesh.refine={args.refine}"])
        report = compare(params, args.out / case, progress=False)
        for scheme, r in report["schemes"].items():
            print(f"{case:6s} {scheme:9s} {r['wall_seconds']:9.1f} {r['steps']:9d} {r['residual_assemblies']:10d}")
        ratios = report["ratios_explicit_over_implicit"]
        print(f"{case}: explicit/implicit wall {ratios['wall_seconds']:.1f}x, steps {ratios['steps']:.0f}x, "
              f"residual assemblies {ratios['residual_assemblies']:.1f}x; relative p difference at equal V/V0: "
              + ", ".join(f"{v}: {d:.2e}" for v, d in report["relative_pressure_difference"].items()), flush=True)


if __name__ == "__main__":
    main()
