"""Implicit against explicit on the same model: timings, step counts and p-V agreement."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
from mpi4py import MPI

from .. import parameters as P
from ..errors import FolderError, UserError
from ..files import read_json_object, write_atomic
from ..simulation import checkpoint, job
from ..simulation.folder import holds_finished_run_of, run_files
from ..simulation.history import VOLUME_LEVELS, history_rows, pressure_at_volumes


#: what the comparison takes of each scheme's summary.json
SUMMARY_KEYS = ("wall_seconds", "steps", "newton_iterations", "residual_assemblies", "termination", "status")
#: V/V0 points per decade at which the whole common p-V curve is compared (besides VOLUME_LEVELS)
CURVE_POINTS_PER_DECADE = 200


def compare(params: P.Parameters, out_dir: Path, comm: MPI.Comm = MPI.COMM_WORLD, progress=None,
            resume: bool = False, overwrite: bool = False) -> dict:
    """Run both schemes into out_dir/implicit and out_dir/explicit (both claimed first: job.claimed, a used
    folder refused unless ``overwrite`` or ``resume``); write compare.json and compare.png.

    ``resume``: a scheme's folder that holds a finished run of the same computation is read, not run again
    (the explicit run's ignores the implicit solver's parameters, ``P.computes_the_same``), one that holds a
    checkpoint of it is continued, and one that holds a run of other parameters is refused (FolderError) and
    kept; so a comparison that takes hours can be interrupted (SIGINT/SIGTERM: KeyboardInterrupt after the
    checkpoint) and called again, also with other Newton settings."""
    out_dir = Path(out_dir)
    runs = {scheme: replace(params, run=replace(params.run, scheme=scheme)) for scheme in P.SCHEMES}
    for scheme_params in runs.values():
        job.check(scheme_params, job.RunOptions(overwrite=overwrite, resume=resume))
    results, histories = {}, {}
    with job.claimed([out_dir / scheme for scheme in runs], comm, overwrite, resume):
        for scheme, scheme_params in runs.items():
            summary, histories[scheme] = _run_or_read(scheme_params, out_dir / scheme, comm, progress, resume)
            results[scheme] = {k: summary[k] for k in SUMMARY_KEYS}
            results[scheme]["pressure_at_volume"] = pressure_at_volumes(histories[scheme])
    curves = {scheme: ([r["pressure"] for r in h], [r["volume_ratio"] for r in h]) for scheme, h in histories.items()}
    differences = _relative_differences(results["implicit"]["pressure_at_volume"],
                                        results["explicit"]["pressure_at_volume"])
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
        "whole_curve": _largest_difference(histories),
    }
    if comm.rank == 0:
        write_atomic(out_dir / "compare.json", json.dumps(report, indent=2) + "\n")
        _picture(params, curves, results, out_dir / "compare.png")
    return report


def _run_or_read(params: P.Parameters, folder: Path, comm: MPI.Comm, progress, resume: bool):
    """(summary, history rows) of the run of ``params`` in ``folder``: read if finished there (``resume``),
    else run, continuing its checkpoint if there is one (``resume``)."""
    if resume and holds_finished_run_of(folder, params):
        try:
            summary = read_json_object(folder / "summary.json")
            missing = [key for key in SUMMARY_KEYS if key not in summary]
            if missing:
                raise ValueError(f"{folder / 'summary.json'} has no {missing[0]!r}")
            return summary, history_rows(folder)
        except ValueError as exc:
            raise FolderError(f"{folder} holds a finished run that is damaged ({exc}): it is kept; compare "
                              "into another folder, or remove it to run again") from None
    continuing = resume and checkpoint.holds_checkpoint_of(folder, params)
    if resume and not continuing and run_files(folder):
        raise FolderError(f"{folder} holds a run {_why_not_resumed(folder, params)}: it is kept; compare "
                          "into another folder, or remove it to run again")
    result = job.run_claimed(params, folder, comm, job.RunOptions(resume=continuing, progress=progress))
    if result.status == "interrupted":
        raise KeyboardInterrupt
    return result.summary, result.history


def _why_not_resumed(folder: Path, params: P.Parameters) -> str:
    """Why the run in ``folder`` is neither read back nor continued: the first parameter in which it (its
    config.toml) differs from ``params``, or what of it is damaged or missing."""
    try:
        found = P.differences(P.load_stored(str(folder / "config.toml")), params)
    except UserError as exc:
        return f"whose config.toml cannot be read ({exc})"
    if found:
        return f"of other parameters ({found[0]})"
    try:
        finished = f"its summary.json says {read_json_object(folder / 'summary.json').get('status')!r}"
    except OSError as exc:
        finished = f"summary.json: {exc.strerror}"
    except ValueError as exc:
        finished = str(exc)
    try:
        checkpoint.read_meta(folder)
        resumable = "the checkpoint's own parameters differ"
    except UserError as exc:
        resumable = str(exc).partition(": ")[2]  # without its "FOLDER cannot be resumed"
    return f"of these parameters, neither finished ({finished}) nor resumable ({resumable})"


def _relative_differences(implicit: dict[str, float], explicit: dict[str, float]) -> dict[str, float]:
    """|p_implicit / p_explicit - 1| at each V/V0 level both reached, in increasing V/V0."""
    return {v: abs(implicit[v] / explicit[v] - 1) for v in sorted(set(implicit) & set(explicit), key=float)}


def _largest_difference(histories: dict[str, list[dict]]) -> dict:
    """The largest |p_implicit / p_explicit - 1| at equal V/V0 over the common range of the two curves
    (CURVE_POINTS_PER_DECADE log-spaced levels from V/V0 = 1.02), and where it is."""
    top = min(max(r["volume_ratio"] for r in h) for h in histories.values())
    if top <= VOLUME_LEVELS[0]:
        return {"max_relative_pressure_difference": None, "at_volume_ratio": None, "volume_ratio_range": None}
    count = max(2, int(CURVE_POINTS_PER_DECADE * np.log10(top / VOLUME_LEVELS[0])))
    levels = np.geomspace(VOLUME_LEVELS[0], top, count)
    implicit, explicit = (pressure_at_volumes(histories[scheme], levels) for scheme in ("implicit", "explicit"))
    differences = _relative_differences(implicit, explicit)
    worst = max(differences, key=differences.get)
    return {"max_relative_pressure_difference": differences[worst], "at_volume_ratio": float(worst),
            "volume_ratio_range": [VOLUME_LEVELS[0], float(top)]}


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
