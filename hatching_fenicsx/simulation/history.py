"""A run's history.csv read back, and the p-V curve's crossings of given levels.

Needs neither DOLFINx nor MPI, so the commands that only read results
(``hatching plot``) work without a solver installed.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

#: the columns of history.csv, one row per recorded step, the same for both schemes (units: docs/model.md §5;
#: missing values are empty cells; ``hours``, ``pressure_kPa``, ``cavity_volume_pL``, ``escaped_volume_pL``,
#: ``blastocyst_diameter_um`` (the diameter of a sphere of the blastocyst's volume, its cavity and its wall): the
#: run's ``units``, by default the publication's scale, R_i = 50 um assumed).  The energy account (schemes/energy.py, docs/numerical_method.md), in
#: E_i^a R_i^3, cumulative from t = 0 but for the two energies of the state:
#:   kinetic_energy         1/2 rho v . M v of the state (the explicit scheme: lumped M, half-step v)
#:   external_work          sum (p_n + p_{n+1})/2 (V_{n+1} - V_n): work done ON the shells by the cavity pressure
#:   stress_work            sum int (tau_n + tau_{n+1})/2 : D 2piR dA: work done BY the shells' deformation against
#:                          their stress (> 0 when stretched), = stored_energy + viscous_dissipation
#:   stored_energy          stress_work - viscous_dissipation: the stress work not dissipated (the law is
#:                          hypoelastic: no potential of the state)
#:   viscous_dissipation    sum dt <tau':tau'/mu> 2piR dA >= 0 [Eq. 9]
#:   medium_dissipation     sum c [u] . M <v>: work against the medium's drag [Eq. 3]
#:   spring_energy          1/2 (K/delta_n) int phi <-g>^2 dS of the state [Eqs. 4, 5], less its value at rest
#:   numerical_dissipation  the time scheme's: Newmark gamma > 1/2 (> 0 on vibrations, O(dt) of either sign on a
#:                          smooth accelerating motion); central differences and quasi-static: 0
#:   energy_error           external_work - (kinetic + stored + viscous + medium + spring + numerical)
#:   relative_energy_error  energy_error / external_work
#: Under loading.mode = "influx": leak_flow, the outflow L p [V0/t_i] with the leak L of the state; with the
#: leak valve (mechanics/valve.py) valve_open, 1 while it is open, 0 sealed.
ENERGY_COLUMNS = [
    "kinetic_energy", "external_work", "stress_work", "stored_energy", "viscous_dissipation", "medium_dissipation",
    "spring_energy", "numerical_dissipation", "energy_error", "relative_energy_error",
]
#: where the lowest mode of a step's stability analysis lives (schemes/stability.py ModeShape; empty at the steps
#: not analysed): the reference polar angle [deg] and radius [R_i] of its largest amplitude (radius < R_s: in the
#: blastocyst, > R_s: in the zona), its spread (the fraction of the nodes above 0.2 of it: ~1 global) and its
#: mesh scale ((k h)^2, its squared wavenumber in units of the element size: above 1 a mode localised on the
#: mesh's scale, the law's loss of ellipticity; 0.004-0.15 the smooth modes measured)
MODE_COLUMNS = ["mode_polar_angle", "mode_radius", "mode_spread", "mode_mesh_scale"]
#: the stress law's ellipticity margin per body, the least 1 - (tau_max - tau_min)/(2G) over its stress points
#: (simulation/ellipticity_margin.py): 1 at rest, <= 0 where the law has lost ellipticity [-]; body -> column
MARGIN_COLUMNS = {body: f"ellipticity_margin_{body}" for body in ("blastocyst", "zona")}
HISTORY_COLUMNS = [
    "step", "time", "hours", "dt", "pressure", "volume_ratio", "tau1_max", "newton_its", "rejected",
    "contact_fraction", "zona_contact_fraction", "zona_contact_depth", "max_penetration", "contact_force",
    "escaped_fraction", "stiffened_fraction",
    "tau1_blastocyst", "tau1_zona",
    "eps_max_blastocyst", "eps_max_zona", *ENERGY_COLUMNS,
    "membrane_stress", "element_quality", "smallest_angle", "surface_zigzag_blastocyst", "surface_zigzag_zona",
    *MARGIN_COLUMNS.values(), "lowest_eigenvalue", *MODE_COLUMNS,
    "pressure_kPa", "cavity_volume_pL", "escaped_volume_pL", "blastocyst_diameter_um",
    "leak_flow", "valve_open",
]
#: the columns that hold whole numbers
WHOLE_NUMBER_COLUMNS = ("step", "newton_its", "rejected", "valve_open")


def format_row(row: dict) -> list[str]:
    """A row's cells in HISTORY_COLUMNS order: floats by repr (read back exactly), missing or NaN empty."""
    def cell(value) -> str:
        if value is None or (isinstance(value, float) and math.isnan(value)):
            return ""
        return repr(value) if isinstance(value, float) else str(value)

    return [cell(row.get(k)) for k in HISTORY_COLUMNS]



#: V/V0 levels at which pressures are compared (implicit against explicit)
VOLUME_LEVELS = (1.02, 1.05, 1.1, 1.25, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0)
#: p / E_i^a at which the published cases' volume ratios are tabulated
PRESSURE_LEVELS = (0.010, 0.0125, 0.0135, 0.015, 0.02, 0.03, 0.04)


def read_history(path: Path) -> dict[str, np.ndarray]:
    """history.csv as columns of floats (empty cells: NaN); ValueError naming the file (and the line) if it is
    not a header and at least one row of as many numbers or empty cells."""
    try:
        with open(path, newline="") as f:
            reader = csv.reader(f)
            lines = [(reader.line_num, line) for line in reader if line]  # (line number, cells), blank lines left out
    except (csv.Error, UnicodeDecodeError) as exc:  # a cell beyond csv's field size limit, a byte not UTF-8
        raise ValueError(f"{path} is not a CSV table ({exc})") from None
    if len(lines) < 2:
        raise ValueError(f"{path} holds no rows")
    header, values = lines[0][1], []
    for number, line in lines[1:]:
        try:
            if len(line) != len(header):
                raise ValueError(f"{len(line)} cells, the header has {len(header)}")
            values.append([float(cell) if cell != "" else np.nan for cell in line])
        except ValueError as exc:
            raise ValueError(f"{path}, line {number}: {exc}") from None
    return dict(zip(header, np.array(values).T))


def read_rows(path: Path, count: int | None = None) -> list[dict]:
    """The first ``count`` (all: None) rows of a history.csv (:func:`read_history`) as dicts of Python numbers,
    whole-number columns as int and empty cells as NaN (so that :func:`format_row` writes them back as they
    were); ValueError as :func:`read_history`."""
    h = read_history(path)
    rows = [dict(zip(h, values)) for values in zip(*h.values())][:count]
    return [{k: int(v) if k in WHOLE_NUMBER_COLUMNS and not math.isnan(v) else float(v) for k, v in r.items()}
            for r in rows]


def history_rows(folder: Path) -> list[dict]:
    """A run folder's history.csv as one dict per row (:func:`read_rows`)."""
    return read_rows(Path(folder) / "history.csv")


#: the columns of a p-V curve: normalised (p/E_i^a, V/V0) and, where the history has them, physical (kPa, pL)
CURVE_COLUMNS = ("pressure", "volume_ratio", "pressure_kPa", "cavity_volume_pL")


def history_curve(rows: list[dict], label: str, events: list[dict]) -> dict:
    """A run's p-V curve (``CURVE_COLUMNS`` as far as the history has them) and events in the form
    ``pictures.pv_picture`` takes."""
    columns = [key for key in CURVE_COLUMNS if key in rows[0]]
    return {"label": label, "events": events, **{key: [r[key] for r in rows] for key in columns}}


def first_crossing(x: np.ndarray, y: np.ndarray, level: float) -> float:
    """y where x first reaches ``level`` (linear interpolation between rows); NaN if it never does."""
    above = np.flatnonzero(x >= level)
    if len(above) == 0 or above[0] == 0:
        return float("nan")
    k = above[0]
    return float(y[k - 1] + (level - x[k - 1]) * (y[k] - y[k - 1]) / (x[k] - x[k - 1]))


def _crossings(x: np.ndarray, y: np.ndarray, levels) -> dict[str, float]:
    """``first_crossing`` at each level, for the levels reached."""
    values = {f"{level:g}": first_crossing(x, y, level) for level in levels}
    return {k: v for k, v in values.items() if not np.isnan(v)}


def _columns(history: list[dict]):
    return np.array([r["pressure"] for r in history]), np.array([r["volume_ratio"] for r in history])


def volume_at_pressures(history: list[dict], levels=PRESSURE_LEVELS) -> dict[str, float]:
    """V/V0 when p [E_i^a] first reaches each level, as far as reached."""
    p, V = _columns(history)
    return _crossings(p, V, levels)


def pressure_at_volumes(history: list[dict], levels=VOLUME_LEVELS) -> dict[str, float]:
    """Pressure [E_i^a] at which V/V0 first reaches each level, as far as reached."""
    p, V = _columns(history)
    return _crossings(V, p, levels)
