# ---
# jupytext: {text_representation: {format_name: percent}}
# ---
# %% [markdown]
# # How much do the results depend on the mesh?
#
# One case on meshes refined by 2 each time (refine = 1, 2, 4 multiplies both
# element counts), each level a separate process (`--jobs` of them at a time;
# `--ranks N` makes each an MPI run).  For the pressure at which V/V0 reaches
# 1.5, 2 and 3 the study reports the observed order of convergence from the
# three levels and the Richardson-extrapolated value (see
# `hatching_fenicsx/refine.py`), in `refine.json` and `refine.png`.  The same
# study from the command line: `hatching refine case1 --levels 3 --until-volume 3`.
#
# The default base mesh is the published one halved (23 x 2 elements: the
# opening stays 6/23 of the meridian = 46.96 deg on every level), to V/V0 = 3.
#
#     .venv/bin/python demos/demo_mesh_refinement.py                 # case 1, 23x2 / 46x4 / 92x8
#     .venv/bin/python demos/demo_mesh_refinement.py --case case4 --jobs 2
#     .venv/bin/python demos/demo_mesh_refinement.py --quick         # closed zona, tiny meshes (the tests)

# %%
import argparse
from pathlib import Path

from mpi4py import MPI

from hatching_fenicsx.refine import refinement_study
from hatching_fenicsx.sweep import is_writer

BASE_MESH = ("mesh.n_meridian=23", "mesh.n_thickness=2")
QUICK = ("mesh.n_meridian=8", "mesh.n_thickness=1", "run.volume_end=1.5")


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description="mesh-refinement study: observed order and Richardson values")
    parser.add_argument("--case", default="case1", help="preset or TOML file (default case1)")
    parser.add_argument("--until-volume", type=float, default=3.0, help="V/V0 at which every level stops")
    parser.add_argument("--jobs", type=int, default=1, help="levels run at the same time")
    parser.add_argument("--ranks", type=int, default=1, help="MPI ranks of each level")
    parser.add_argument("--quick", action="store_true", help="closed zona on tiny meshes (the tests)")
    parser.add_argument("--out", type=Path, default=Path("results/demo_mesh_refinement"))
    args = parser.parse_args(argv)
    model, overrides = ("closed", list(QUICK)) if args.quick else \
        (args.case, [*BASE_MESH, f"run.volume_end={args.until_volume}"])
    report = refinement_study(model, overrides, [1, 2, 4], args.out, jobs=args.jobs, ranks=args.ranks)

    # %% [markdown]
    # ## The table

    # %%
    if is_writer():
        levels = report["volume_levels_common"]
        print(f"{model}: " + " ".join(overrides))
        print(f"{'refine':>6s} {'cells':>7s} {'dofs':>7s} {'steps':>6s} {'wall s':>8s} "
              + " ".join(f"{'p@V/V0=' + v:>12s}" for v in levels))
        for row in report["levels"]:
            print(f"{row['refine']:6d} {row['cells'] or 0:7d} {row['dofs'] or 0:7d} {row['steps'] or 0:6d} "
                  f"{row['wall_seconds'] or 0:8.1f} " + " ".join(f"{row['pressure_at_volume'][v]:12.6g}" for v in levels))
        for v in levels:
            conv = report["convergence"].get(v, {})
            if conv.get("order") is not None:
                print(f"V/V0 = {v}: observed order {conv['order']:.2f}, Richardson p = {conv['richardson']:.6g} E_i^a")
            else:
                print(f"V/V0 = {v}: {conv.get('note', 'no order')}")
        print(f"wrote {args.out}/refine.json, refine.png")
    MPI.COMM_WORLD.Barrier()  # the other ranks return once rank 0 has written the pictures
    return report


if __name__ == "__main__":
    main()
