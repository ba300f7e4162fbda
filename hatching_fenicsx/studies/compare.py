"""Implicit against explicit on the same model: timings, step counts and p-V agreement."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

from mpi4py import MPI

from .. import parameters as P
from ..files import write_atomic
from ..simulation.history import pressure_at_volumes
from ..simulation.runner import run

def compare(params: P.Parameters, out_dir: Path, comm: MPI.Comm = MPI.COMM_WORLD, progress=None) -> dict:
    """Run both schemes into out_dir/implicit and out_dir/explicit; write compare.json and compare.png."""
    out_dir = Path(out_dir)
    results, curves = {}, {}
    for scheme in ("implicit", "explicit"):
        result = run(replace(params, run=replace(params.run, scheme=scheme)), out_dir / scheme, comm,
                     progress=progress)
        s = result.summary
        results[scheme] = {k: s[k] for k in ("wall_seconds", "steps", "newton_iterations", "residual_assemblies",
                                            "termination", "status")}
        results[scheme]["pressure_at_volume"] = pressure_at_volumes(result.history)
        curves[scheme] = ([r["pressure"] for r in result.history], [r["volume_ratio"] for r in result.history])
    common = sorted(set(results["implicit"]["pressure_at_volume"]) & set(results["explicit"]["pressure_at_volume"]),
                    key=float)
    differences = {v: abs(results["implicit"]["pressure_at_volume"][v] / results["explicit"]["pressure_at_volume"][v]
                          - 1) for v in common}
    report = {
        "case": params.name,
        "schemes": results,
        "ratios_explicit_over_implicit": {
            "wall_seconds": results["explicit"]["wall_seconds"] / results["implicit"]["wall_seconds"],
            "steps": results["explicit"]["steps"] / max(results["implicit"]["steps"], 1),
            "residual_assemblies": results["explicit"]["residual_assemblies"]
            / max(results["implicit"]["residual_assemblies"], 1),
        },
        "relative_pressure_difference": differences,
        "max_relative_pressure_difference": max(differences.values()) if differences else None,
    }
    if comm.rank == 0:
        write_atomic(out_dir / "compare.json", json.dumps(report, indent=2) + "\n")
        _picture(params, curves, results, out_dir / "compare.png")
    return report


def _picture(params, curves, results, path: Path) -> None:
    from ..simulation.pictures import plt

    fig, ax = plt.subplots(figsize=(7, 5))
    for scheme, style in (("explicit", "-"), ("implicit", "--")):
        p, V = curves[scheme]
        r = results[scheme]
        ax.plot(p, V, style, lw=2 if scheme == "explicit" else 1.5,
                label=f"{scheme}: {r['steps']} steps, {r['wall_seconds']:.1f} s")
    ax.set_xlabel("pressure p / E_i^a")
    ax.set_ylabel("cavity volume V / V0")
    ax.set_title(f"{params.name}: implicit vs explicit")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
