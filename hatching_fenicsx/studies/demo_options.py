"""The options shared by the demos of published cases (demos/): ``--quick``, ``--jobs``, ``--out``, and their
overrides checked before anything runs."""

from __future__ import annotations

from pathlib import Path

from .. import parameters as P


def published_cases_options(description: str, quick: bool, jobs: int, out: Path, quick_volume: float):
    """(quick, jobs, out) of a demo of published cases from its optional flags ``--quick`` (coarse 24 x 2
    mesh, stop at V/V0 = ``quick_volume``), ``--jobs``, ``--out``, defaulting to the demo's constants;
    arguments it does not know (a Jupyter kernel's ``-f kernel.json``) are ignored."""
    import argparse

    parser = argparse.ArgumentParser(description=description, allow_abbrev=False)
    parser.add_argument("--quick", action="store_true", default=quick,
                        help=f"coarse mesh, stop at V/V0 = {quick_volume} (what the tests run)")
    parser.add_argument("--jobs", type=int, default=jobs, help="cases run at the same time (processes)")
    parser.add_argument("--out", type=Path, default=out)
    args, _ = parser.parse_known_args()
    return args.quick, args.jobs, args.out


def checked_overrides(cases, quick: bool, quick_volume: float) -> tuple[str, ...]:
    """The overrides of a published-case demo (none, or with ``quick`` the coarse 24 x 2 mesh, each case
    stopped at V/V0 = ``quick_volume``), every case's parameters checked with them before anything runs."""
    overrides = ("mesh.n_meridian=24", "mesh.n_thickness=2", f"run.volume_end={quick_volume}") if quick else ()
    for case in cases:
        P.load(case, list(overrides))
    return overrides
