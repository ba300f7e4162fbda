"""Mesh-refinement study of everything a run reports: whole runs at refine = 1, 2, 4 ..., with error bars.

The quantities compared between the levels (``refine.json`` ``quantities``; null where a level did not
reach it):

* every event of summary.json (bulging onset, limit point, separation onset, half and nearly escaped, ...):
  its time [t_i] and pressure [E_i^a]; the hatching time [h] (``nearly_escaped``); the end (``termination``:
  time, pressure, V/V0, and each level's reason in ``levels``);
* the pressure [E_i^a] at which V/V0 first reaches each of ``REFINE_VOLUME_LEVELS``;
* the peak tau_1 [E_i^a] of each shell over the run.

For a quantity Q on meshes refined by a constant ratio r (levels h, h/r, h/r^2; f_1 the finest):

    order         p     = ln(|f_3 - f_2| / |f_2 - f_1|) / ln r        (only if the differences keep their sign
                                                                       and shrink: monotone convergence)
    Richardson    Q_ext = f_1 + (f_1 - f_2) / (r^p - 1)
    GCI (fine)    GCI   = F_s |(f_2 - f_1) / f_1| / (r^p - 1)       Roache's grid convergence index, F_s = 1.25

With two levels the order cannot be observed: the GCI then takes the formal order ``ASSUMED_ORDER`` with
Roache's safety factor for two grids, F_s = 3 (said so in the quantity's ``note``).

Time tolerance per level (``scale_time_tolerance``, default on): ``numerics.error_tolerance`` / refine, so that
the local time error allowed per step [R_i] stays a fixed fraction of the element size and the time error
does not hide the spatial one on the fine levels (one tolerance for all levels could make the levels
non-monotone).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from .. import parameters as P
from ..files import write_atomic
from ..parameters import ParameterError
from ..simulation.history import pressure_at_volumes, read_history
from .engine import Case, is_writer, run_cases

#: V/V0 levels at which the pressure is compared between meshes (those reached on every level)
REFINE_VOLUME_LEVELS = (1.5, 2.0, 3.0, 5.0, 10.0)
#: Roache's safety factors of the GCI: three levels (observed order), two levels (assumed order)
SAFETY_THREE, SAFETY_TWO = 1.25, 3.0
#: the order the GCI of two levels assumes (the S2 elements: second order or more; the closed zona's pressure
#: converges at order > 3, tests/test_studies.py)
ASSUMED_ORDER = 2.0
#: events whose time and pressure are compared (the termination is the "end")
EVENT_KEYS = ("time", "pressure")


def refine_levels(levels: list[int]) -> list[int]:
    """``[N]``: refine 1, 2, 4 ... (N levels); a longer list: those refine factors."""
    if len(levels) == 1:
        n = levels[0]
        if not 1 <= n <= 6:
            raise ParameterError(f"--levels {n}: give 1 to 6 levels, or the refine factors themselves (e.g. 1 2 3)")
        return [2**k for k in range(n)]
    if any(r < 1 for r in levels) or sorted(set(levels)) != levels:
        raise ParameterError(f"--levels {levels}: refine factors must be increasing whole numbers >= 1")
    return levels


def check_same_opening(model: str, overrides: list[str], levels: list[int]) -> None:
    """Refuse levels that mesh the zona's opening at different angles (a whole number of meridian elements
    each): their differences would mix the mesh error with a change of theta0."""
    params = [P.load(model, [*overrides, f"mesh.refine={r}"]) for r in levels]
    openings = [P.meshed_theta0(p) for p in params]
    if params[0].geometry.with_zona and max(openings) - min(openings) > 1e-9:
        raise ParameterError(
            f"refine: the levels {levels} mesh the opening at {', '.join(f'{t:.4g}' for t in openings)} deg "
            f"(geometry.theta0 = {params[0].geometry.theta0:g} in whole meridian elements): choose mesh.n_meridian "
            f"so that theta0 is the same whole number of elements on every level, i.e. theta0 = k x 180/n_meridian")


def level_overrides(model: str, overrides: list[str], refine: int, scale_time_tolerance: bool) -> list[str]:
    """A level's overrides: the study's, its refine factor and (scaled) its time tolerance [R_i]."""
    level = [*overrides, f"mesh.refine={refine}"]
    if scale_time_tolerance and refine > 1:
        base = P.load(model, overrides).numerics.error_tolerance
        level.append(f"numerics.error_tolerance={base / refine!r}")
    return level


def observed_order(values: list[float], ratio: float) -> dict:
    """Order, Richardson value and GCI (module docstring) from three values, coarse to fine, on meshes refined
    by ``ratio`` each time."""
    f3, f2, f1 = values
    d_coarse, d_fine = f2 - f3, f1 - f2
    if d_coarse == 0 or d_fine == 0 or (d_coarse > 0) != (d_fine > 0) or abs(d_fine) >= abs(d_coarse):
        return {"order": None, "richardson": None, "gci": None,
                "note": "not monotonically converging on these levels"}
    order = math.log(abs(d_coarse) / abs(d_fine)) / math.log(ratio)
    return {"order": order, "richardson": f1 + d_fine / (ratio**order - 1),
            "gci": _gci(f2, f1, ratio, order, SAFETY_THREE), "note": ""}


def _gci(coarse: float, fine: float, ratio: float, order: float, safety: float) -> float | None:
    """Roache's GCI of the finer value (a fraction of it); None if the finer value is 0."""
    if fine == 0:
        return None
    return safety * abs((coarse - fine) / fine) / (ratio**order - 1)


def convergence(values: list, refines: list[int]) -> dict:
    """Relative changes between successive levels and, where the levels allow, order, Richardson value and GCI
    of the finest level's value (``values`` coarse to fine, None where not reached)."""
    known = [(r, v) for r, v in zip(refines, values) if v is not None and math.isfinite(v)]
    changes = [None if a is None or b is None or b == 0 else (b - a) / b for a, b in zip(values, values[1:])]
    out = {"relative_changes": changes, "order": None, "richardson": None, "gci": None, "note": ""}
    if len(known) < 2 or known[-1][0] != refines[-1]:
        out["note"] = "not reached on the finest level" if len(known) >= 2 else "reached on fewer than two levels"
        return out
    if len(known) >= 3:
        (ra, a), (rb, b), (rc, c) = known[-3:]
        if rb * rb != ra * rc:
            out["note"] = f"levels {ra}, {rb}, {rc} are not a geometric sequence: no order"
            return out
        return {**out, **observed_order([a, b, c], rb / ra)}
    (ra, a), (rb, b) = known
    out["gci"] = _gci(a, b, rb / ra, ASSUMED_ORDER, SAFETY_TWO)
    out["note"] = f"two levels: GCI with the assumed order {ASSUMED_ORDER:g}, F_s = {SAFETY_TWO:g}"
    return out


def level_quantities(summary: dict | None, history: dict) -> dict[str, float]:
    """The quantities of one level (module docstring), by name; those it did not reach are absent."""
    out: dict[str, float] = {}
    for event in (summary or {}).get("events", []):
        name = "end" if event["name"] == "termination" else event["name"]
        for key in EVENT_KEYS + (("volume_ratio",) if name == "end" else ()):
            out[f"{name}.{key}"] = event[key]
        if name == "nearly_escaped":
            out["hatching_time_hours"] = event["hours"]
    rows = [{"pressure": p, "volume_ratio": v} for p, v in zip(history.get("pressure", []),
                                                             history.get("volume_ratio", []))]
    for level, p in pressure_at_volumes(rows, REFINE_VOLUME_LEVELS).items():
        out[f"pressure_at_volume.{level}"] = p
    for body in ("blastocyst", "zona"):
        column = history.get(f"tau1_{body}")
        if column is not None and len(column) and math.isfinite(max(column)):
            out[f"peak_tau1.{body}"] = float(max(column))
    return out


def unit_of(name: str) -> str:
    """The unit of a quantity by its name."""
    if name == "hatching_time_hours":
        return "h"
    if name.endswith(".time"):
        return "t_i"
    if name.endswith(".volume_ratio"):
        return "-"
    return "E_i^a"


def comparable(report: dict) -> list[dict]:
    """The quantities with values on at least two levels."""
    return [q for q in report["quantities"] if sum(v is not None for v in q["values"]) >= 2]


def refinement_study(model: str, overrides: list[str], levels: list[int], out: Path, jobs: int = 1,
                     ranks: int = 1, scale_time_tolerance: bool = True, resume: bool = False) -> dict:
    """Run the levels (``jobs`` at a time; ``resume``: a level's checkpointed run in its folder is continued, a
    finished one kept), write ``out/refine.json`` and ``out/refine.png``; return the report."""
    check_same_opening(model, overrides, levels)
    out = Path(out)
    cases = [Case(f"refine {r}", model, out / f"refine_{r}",
                  tuple(level_overrides(model, overrides, r, scale_time_tolerance)), resume=resume) for r in levels]
    results = run_cases(cases, jobs=jobs, ranks=ranks)
    rows, curves, per_level = [], [], []
    for r, case, result in zip(levels, cases, results):
        s = result.summary or {}
        history_file = result.case.out / "history.csv"
        try:
            history = read_history(history_file) if history_file.is_file() else {}
        except (OSError, ValueError):
            history = {}
        rows.append({"refine": r, "exit_status": result.exit_status, "termination": s.get("termination"),
                     "cells": sum(s.get("cells", {}).values()) or None, "dofs": s.get("dofs"),
                     "steps": s.get("steps"), "rejected_steps": s.get("rejected_steps"),
                     "wall_seconds": s.get("wall_seconds"),
                     "error_tolerance": P.load(model, list(case.overrides)).numerics.error_tolerance})
        curves.append((r, history.get("pressure", []), history.get("volume_ratio", [])))
        per_level.append(level_quantities(s, history))
    names = sorted(set().union(*per_level)) if per_level else []
    quantities = []
    for name in names:
        values = [q.get(name) for q in per_level]
        quantities.append({"name": name, "unit": unit_of(name), "values": values, **convergence(values, levels)})
    report = {"model": model, "overrides": list(overrides), "levels": rows, "quantities": quantities,
              "time_tolerance": "numerics.error_tolerance / refine" if scale_time_tolerance else "the same on every level",
              "gci": f"Roache: F_s |(f_2 - f_1)/f_1| / (r^p - 1), F_s = {SAFETY_THREE:g} (three levels, observed p) "
                     f"or {SAFETY_TWO:g} (two levels, p = {ASSUMED_ORDER:g})"}
    if is_writer():
        write_atomic(out / "refine.json", json.dumps(report, indent=2) + "\n")
        _picture(report, curves, out / "refine.png")
    return report


def _picture(report: dict, curves, path: Path) -> None:
    """p-V on each level; each quantity's value on each level relative to the finest, with the GCI as bar."""
    from ..simulation.pictures import plt

    shown = [q for q in comparable(report) if q["values"][-1] not in (None, 0)]
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, max(4.5, 0.28 * len(shown) + 1.5)))
    for r, p, V in curves:
        left.plot(p, V, lw=1.5, label=f"refine {r}")
    left.set_xlabel("pressure p / E_i^a")
    left.set_ylabel("cavity volume V / V0")
    left.set_title(f"{report['model']}: p-V on each mesh")
    left.grid(alpha=0.3)
    left.legend()
    if shown:
        for k, q in enumerate(shown):
            finest = q["values"][-1]
            for level, v in zip(report["levels"], q["values"]):
                if v is not None:
                    right.plot(100 * (v / finest - 1), k, "o", ms=4, color=f"C{report['levels'].index(level)}")
            if q["gci"] is not None:
                right.errorbar(0, k, xerr=100 * q["gci"], color="k", capsize=3, lw=1)
        right.set_yticks(range(len(shown)), [q["name"] for q in shown], fontsize=7)
        right.axvline(0, color="k", lw=0.5)
        right.set_xlabel("value / finest level's - 1 [%]  (bar: GCI of the finest)")
        right.grid(alpha=0.3, axis="x")
        handles = [plt.Line2D([], [], marker="o", ls="", color=f"C{k}", label=f"refine {row['refine']}")
                   for k, row in enumerate(report["levels"])]
        right.legend(handles=handles, fontsize=7)
    else:
        right.text(0.5, 0.5, "no quantity reached on two levels", ha="center", va="center",
                   transform=right.transAxes)
        right.set_axis_off()
    right.set_title("every reported quantity against the finest level")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
