"""Implicit against explicit on the same model: timings, step counts and p-V agreement."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from mpi4py import MPI

from . import parameters as P
from .output import write_atomic
from .runner import run

VOLUME_LEVELS = (1.02, 1.05, 1.1, 1.25, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0)
#: p / E_i^a at which the published cases' volume ratios are tabulated
PRESSURE_LEVELS = (0.010, 0.0125, 0.0135, 0.015, 0.02, 0.03, 0.04)


def first_crossing(x: np.ndarray, y: np.ndarray, level: float) -> float:
    """y where x first reaches ``level`` (linear interpolation between rows); NaN if it never does."""
    above = np.flatnonzero(x >= level)
    if len(above) == 0 or above[0] == 0:
        return float("nan")
    k = above[0]
    return float(y[k - 1] + (level - x[k - 1]) * (y[k] - y[k - 1]) / (x[k] - x[k - 1]))


def _first_crossing(x: np.ndarray, y: np.ndarray, levels) -> dict[str, float]:
    """``first_crossing`` at each level, for the levels reached."""
    values = {f"{level:g}": first_crossing(x, y, level) for level in levels}
    return {k: v for k, v in values.items() if not np.isnan(v)}


def _columns(history: list[dict]):
    return np.array([r["pressure"] for r in history]), np.array([r["volume_ratio"] for r in history])


def volume_at_pressures(history: list[dict], levels=PRESSURE_LEVELS) -> dict[str, float]:
    """V/V0 when p [E_i^a] first reaches each level, as far as reached."""
    p, V = _columns(history)
    return _first_crossing(p, V, levels)


def pressure_at_volumes(history: list[dict], levels=VOLUME_LEVELS) -> dict[str, float]:
    """Pressure [E_i^a] at which V/V0 first reaches each level, as far as reached."""
    p, V = _columns(history)
    return _first_crossing(V, p, levels)


def compare(params: P.Parameters, out_dir: Path, comm: MPI.Comm = MPI.COMM_WORLD, progress=None) -> dict:
    """Run both schemes into out_dir/implicit and out_dir/explicit; write compare.json and compare.png."""
    out_dir = Path(out_dir)
    results, curves = {}, {}
    for scheme in ("implicit", "explicit"):
        result = run(params, out_dir / scheme, comm, scheme=scheme, progress=progress)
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
    from .pictures import plt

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
