"""Mesh-refinement study: one model at refine = 1, 2, 4 ..., observed order and Richardson extrapolation.

For a quantity Q (the pressure at which V/V0 reaches a level) computed on three
meshes refined by a constant ratio q (h, h/q, h/q^2):

    order    p     = ln(|Q_1 - Q_2| / |Q_2 - Q_3|) / ln q
    Richardson Q_ext = Q_3 + (Q_3 - Q_2) / (q^p - 1)

The order is reported only when the differences keep their sign (monotone
convergence); otherwise the levels are not in the asymptotic range yet.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from ..simulation.history import pressure_at_volumes, read_history
from ..files import write_atomic
from ..parameters import ParameterError
from .sweep import Case, is_writer, run_cases

#: V/V0 levels at which the pressure is compared between meshes
REFINE_VOLUME_LEVELS = (1.5, 2.0, 3.0)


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
    from .. import parameters as P

    params = [P.load(model, [*overrides, f"mesh.refine={r}"]) for r in levels]
    openings = [P.meshed_theta0(p) for p in params]
    if params[0].geometry.with_zona and max(openings) - min(openings) > 1e-9:
        raise ParameterError(
            f"refine: the levels {levels} mesh the opening at {', '.join(f'{t:.4g}' for t in openings)} deg "
            f"(geometry.theta0 = {params[0].geometry.theta0:g} in whole meridian elements): choose mesh.n_meridian "
            f"so that theta0 is the same whole number of elements on every level, i.e. theta0 = k x 180/n_meridian")


def observed_order(values: list[float], ratio: float) -> dict:
    """Order and Richardson value from three values on meshes refined by ``ratio`` each time."""
    d1, d2 = values[0] - values[1], values[1] - values[2]
    if d1 == 0 or d2 == 0 or (d1 > 0) != (d2 > 0) or abs(d2) >= abs(d1):
        return {"order": None, "richardson": None, "note": "not monotonically converging on these levels"}
    order = math.log(abs(d1) / abs(d2)) / math.log(ratio)
    return {"order": order, "richardson": values[2] - d2 / (ratio**order - 1), "note": ""}


def refinement_study(model: str, overrides: list[str], levels: list[int], out: Path, jobs: int = 1,
                     ranks: int = 1) -> dict:
    """Run the levels (``jobs`` at a time), write ``out/refine.json`` and ``out/refine.png``; return the report."""
    check_same_opening(model, overrides, levels)
    out = Path(out)
    cases = [Case(f"refine {r}", model, out / f"refine_{r}", (*overrides, f"mesh.refine={r}")) for r in levels]
    results = run_cases(cases, jobs=jobs, ranks=ranks)
    rows, curves = [], []
    for r, result in zip(levels, results):
        s = result.summary or {}
        history_file = result.case.out / "history.csv"
        history = read_history(history_file) if history_file.is_file() else {"pressure": [], "volume_ratio": []}
        hist_rows = [{"pressure": p, "volume_ratio": v} for p, v in zip(history["pressure"], history["volume_ratio"])]
        rows.append({"refine": r, "exit_status": result.exit_status, "termination": s.get("termination"),
                     "cells": sum(s.get("cells", {}).values()) or None, "dofs": s.get("dofs"),
                     "steps": s.get("steps"), "wall_seconds": s.get("wall_seconds"),
                     "pressure_at_volume": pressure_at_volumes(hist_rows, REFINE_VOLUME_LEVELS)})
        curves.append((r, history["pressure"], history["volume_ratio"]))
    reached = [set(row["pressure_at_volume"]) for row in rows]
    common = sorted(set.intersection(*reached), key=float) if reached else []
    convergence = {}
    if len(levels) >= 3:
        a, b, c = levels[-3:]
        if b * b == a * c:
            for level in common:
                convergence[level] = observed_order([rows[-3 + k]["pressure_at_volume"][level] for k in range(3)], b / a)
        else:
            convergence = {"note": f"levels {a}, {b}, {c} are not a geometric sequence: no order computed"}
    report = {"model": model, "overrides": list(overrides), "levels": rows, "volume_levels_common": common,
              "convergence": convergence}
    if is_writer():
        write_atomic(out / "refine.json", json.dumps(report, indent=2) + "\n")
        _picture(report, curves, out / "refine.png")
    return report


def _picture(report: dict, curves, path: Path) -> None:
    from ..simulation.pictures import plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.5))
    for r, p, V in curves:
        left.plot(p, V, lw=1.5, label=f"refine {r}")
    left.set_xlabel("pressure p / E_i^a")
    left.set_ylabel("cavity volume V / V0")
    left.set_title(f"{report['model']}: p-V on each mesh")
    left.grid(alpha=0.3)
    left.legend()
    plotted = False
    for level in report["volume_levels_common"]:
        conv = report["convergence"].get(level, {}) if isinstance(report["convergence"], dict) else {}
        reference = conv.get("richardson") if isinstance(conv, dict) else None
        if reference is None:
            continue
        pts = [(row["refine"], abs(row["pressure_at_volume"][level] - reference)) for row in report["levels"]]
        pts = [(r, e) for r, e in pts if e > 0]
        right.loglog([1 / r for r, _ in pts], [e for _, e in pts], "o-",
                     label=f"V/V0 = {level}: order {conv['order']:.2f}")
        plotted = True
    if plotted:
        right.set_xlabel("element size h / h_1 (1 / refine)")
        right.set_ylabel("|p - p_Richardson| / E_i^a")
        right.legend()
        right.grid(alpha=0.3, which="both")
    else:
        right.text(0.5, 0.5, "convergence order needs three levels\nrefined by a constant ratio, converging",
                   ha="center", va="center", transform=right.transAxes)
        right.set_axis_off()
    right.set_title("error against the Richardson value")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
