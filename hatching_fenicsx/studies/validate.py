"""``hatching validate``: the published cases against every statement of the publication's results.

Runs the six published cases and the free blastocyst (in parallel processes
with ``--jobs``, through :func:`engine.run_cases`), then writes

* ``validation.md`` / ``validation.json`` (into ``--report``, default the run
  folder): each statement of docs/model.md §5.3 with the publication's value,
  this solver's and their relative difference, how the solver's values are
  read (``NOTES``: times in t_i, pressures in E_i^a) and, with
  ``--sensitivity``, how much each modelling or numerical choice moves them;
* ``validation/pv_large_opening.png``, ``pv_small_opening.png``: p-V of cases
  1-4 and 5-6 on linear axes, as the publication's Figs. 3 and 8;
* ``validation/CASE_tT.png``: snapshots at the publication's figure times.

A run folder that already holds a finished run of the same parameters is
reused, not run again (``--rerun`` forces it).
"""

from __future__ import annotations

import json
import logging
import math
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import parameters as P
from ..mechanics.closed_forms import mean_membrane_stress, membrane_pressure
from ..simulation.events import detect
from ..simulation.folder import holds_complete_run, holds_finished_run_of
from ..simulation.history import first_crossing, read_history
from .refine import convergence
from .report import run_curve
from .engine import Case, run_cases

log = logging.getLogger(__name__)

#: field output every t_i (the published runs would otherwise write every step)
COMMON_OVERRIDES = ("run.output_interval=1.0",)


@dataclass(frozen=True)
class ValidationRun:
    """A preset run by ``hatching validate``, into the folder named ``label``."""

    label: str
    figure_times: tuple[float, ...] = ()  #: times [t_i] of the publication's snapshot figures
    minutes: float = 5.0  #: rough wall time on the published mesh, one core (the longest are started first)
    overrides: tuple[str, ...] = ()  #: the run's own parameter overrides


#: cases 1 and 3 run on past their escape to their mechanical end, as the publication's runs did: statements 3,
#: 4, 9 and 10 read them there (V/V0 = 12 and 16, p = 0.01382, the end)
PAST_THE_ESCAPE = ("run.stop_when_escaped=false",)
RUNS = (
    ValidationRun("case1", (33.3, 36.1), 2, PAST_THE_ESCAPE),
    ValidationRun("case2", (35.5, 38.0), 1),
    ValidationRun("case3", (27.7, 36.2), 3, PAST_THE_ESCAPE),
    ValidationRun("case4", (28.9, 35.5, 37.8, 44.4), 3),
    ValidationRun("case5", (43.7, 59.0), 5),
    ValidationRun("case6", (62.7, 99.0, 103.9, 107.6), 45),
    ValidationRun("free-blastocyst", (), 1),
)


def parameters_of(run: ValidationRun, extra: tuple[str, ...] = ()) -> P.Parameters:
    """The run's preset with the common, its own and the given overrides, validated."""
    return P.load(run.label, [*COMMON_OVERRIDES, *run.overrides, *extra])


#: the runs of the sensitivity study (those whose statements the choices below move)
SENSITIVITY_RUNS = ("case1", "case4")
#: the stiffening measure acts on the stiffening cases only
STIFFENING_RUNS = ("case3", "case4")
#: modelling and numerical choices varied by ``hatching validate --sensitivity``: (name, overrides[, runs])
SENSITIVITY = (
    ("nu = 0.495", ("blastocyst.nu=0.495", "zona.nu=0.495")),
    ("nu = 0.499", ("blastocyst.nu=0.499", "zona.nu=0.499")),
    ("K/delta_n x 1/2", ("contact.penalty=1.5",)),
    ("K/delta_n x 2", ("contact.penalty=6.0",)),
    ("springs on the reference area", ("contact.area=reference",)),
    ("straight master facets", ("contact.facet=segment",)),
    ("quadratic facet at the rim corner", ("contact.end_facet=quadratic",)),
    ("rim face in the contact surface", ("contact.rim=true",)),
    ("end rounding 0.5 facet", ("contact.end_rounding=0.5",)),
    ("rim rounded, radius 0.08 R_i", ("geometry.rim_radius=0.08",), ("case1", "case4", "case6")),
    ("stress work on 3 x 3 Gauss points", ("numerics.stress_points=3",), ("case1", "case4", "case6")),
    ("Newmark gamma = 1/2 (no damping)", ("numerics.newmark_gamma=0.5", "numerics.newmark_beta=0.25")),
    ("error tolerance / 3", ("numerics.error_tolerance=3.33e-4",)),
    ("stiffening in log strain", ("blastocyst.strain_measure=log",), STIFFENING_RUNS),
    ("stiffening in Green strain", ("blastocyst.strain_measure=green",), STIFFENING_RUNS),
    ("mesh refine 2", ("mesh.refine=2",)),
)


def sensitivity_variants() -> list[tuple[str, tuple[str, ...], tuple[str, ...]]]:
    """(name, overrides, runs) of every SENSITIVITY entry."""
    return [(e[0], e[1], e[2] if len(e) > 2 else SENSITIVITY_RUNS) for e in SENSITIVITY]


def sensitivity_runs() -> tuple[str, ...]:
    """Every run the sensitivity study needs at the defaults too."""
    return tuple(sorted({label for _, _, labels in sensitivity_variants() for label in labels}))


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in name).strip("-")


def pending(out: Path, extra: tuple[str, ...] = (), rerun: bool = False,
            labels: tuple[str, ...] | None = None, run: bool = True) -> tuple[dict[str, Path], list[Case]]:
    """Folders out/LABEL of the chosen runs and the cases still to run there (longest first; their folders
    are cleared); with ``run`` False, the folders only (nothing is touched)."""
    chosen = [r for r in RUNS if labels is None or r.label in labels]
    cases = []
    for r in sorted(chosen, key=lambda r: -r.minutes):
        params = parameters_of(r, extra)  # every input checked before anything runs
        folder = out / r.label
        if not run or not rerun and holds_finished_run_of(folder, params, complete=True):
            log.info("%s: reusing the complete run in %s", r.label, folder)
            continue
        if folder.exists():
            shutil.rmtree(folder)
        pressures = tuple(params.loading.pdot * t for t in r.figure_times)  # the run lands on each exactly
        cases.append(Case(f"{out.name}/{r.label}", r.label, folder, (*COMMON_OVERRIDES, *r.overrides, *extra),
                          snapshot_pressures=pressures))
    return {r.label: out / r.label for r in chosen}, cases


def run_all(out: Path, jobs: int = 1, extra: tuple[str, ...] = (), rerun: bool = False,
            labels: tuple[str, ...] | None = None, run: bool = True) -> dict[str, Path]:
    """Run (or reuse) every validation run into out/LABEL (``run`` False: neither); returns label -> folder."""
    folders, cases = pending(out, extra, rerun, labels, run)
    if cases:
        run_cases(cases, jobs=jobs)
    return folders


def sensitivity(out: Path, baseline: dict[str, Path], jobs: int = 1, rerun: bool = False,
                extra: tuple[str, ...] = (), run: bool = True) -> dict[str, list[dict] | None]:
    """Run each choice of SENSITIVITY (on top of ``extra``) into out/SLUG/, all in one pool of ``jobs``
    processes, the finer meshes first; returns choice -> the statements of its finished runs (None if none
    finished; the choice's name says which did not), "defaults" first (from the runs of ``baseline``)."""
    variants, cases = {}, []
    for name, overrides, labels in sensitivity_variants():
        folders, todo = pending(out / _slug(name), (*extra, *overrides), rerun, labels, run)
        variants[name] = folders
        cases += todo
    if cases:
        run_cases(sorted(cases, key=lambda c: not any(o.startswith("mesh.refine=") for o in c.overrides)),
                  jobs=jobs)
    tables = {"defaults": statements({k: f for k, f in baseline.items() if k in sensitivity_runs()})}
    for name, folders in variants.items():
        done = {k: f for k, f in folders.items() if holds_complete_run(f)}
        unfinished = sorted(set(folders) - set(done))
        tables[f"{name} ({', '.join(unfinished)} did not finish)" if unfinished else name] = \
            statements(done) if done else None
    return tables


def sensitivity_markdown(tables: dict[str, list[dict]]) -> str:
    """One row per statement, one column per choice: the solver's value (and its change from the defaults);
    '-' where the choice's runs do not include the statement's or did not finish."""
    base = tables["defaults"]
    names = list(tables)
    lines = ["| # | quantity | publication | " + " | ".join(names) + " |", "|---|---|---|" + "---|" * len(names)]
    for row in base:
        cells = []
        for name in names:
            match = [r for r in tables[name] or [] if r["quantity"] == row["quantity"]]
            value = match[0]["solver"] if match else math.nan
            change = value / row["solver"] - 1 if name != "defaults" and row["solver"] else math.nan
            cells.append(_cell(value) + (f" ({100 * change:+.1f} %)" if math.isfinite(change) else ""))
        lines.append(f"| {row['statement']} | {row['quantity']} | {_cell(row['publication'])} | "
                     + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------- statements

class _Run:
    """One finished run as the statements read it."""

    def __init__(self, folder: Path):
        self.folder = folder
        self.h = read_history(folder / "history.csv")
        self.summary = json.loads((folder / "summary.json").read_text())
        self.events = {e["name"]: e for e in detect([dict(zip(self.h, row)) for row in zip(*self.h.values())])}
        self.params = P.load_stored(str(folder / "config.toml"))

    def volume_at(self, p: float) -> float:
        """V/V0 when the pressure first reaches p (NaN if it never does)."""
        return first_crossing(self.h["pressure"], self.h["volume_ratio"], p)

    def at_time(self, key: str, t: float) -> float:
        """The history column ``key`` at time t [t_i] (linear between rows; NaN if the run ends before)."""
        return first_crossing(self.h["time"], self.h[key], t)

    def pressure_at_volume(self, v: float) -> float:
        """Pressure [E_i^a] when V/V0 first reaches v (NaN if it never does)."""
        return first_crossing(self.h["volume_ratio"], self.h["pressure"], v)

    def event(self, name: str, key: str = "time") -> float:
        """``key`` (time [t_i], hours, pressure [E_i^a], volume_ratio) of an event; NaN if it did not occur."""
        return self.events[name][key] if name in self.events else math.nan

    def membrane_stress(self, p: float) -> float:
        """sigma / E_i^a = p (V/V0) R_0 / (2 h_0) at the pressure p [Eq. 14, see NOTES]."""
        g = self.params.geometry
        return mean_membrane_stress(p, self.volume_at(p), g.R_i, g.R_s)

    def tau1_end_pressure(self) -> float:
        """The pressure [E_i^a] where tau_1 in the blastocyst first reaches its E (a blastocyst that does not
        stiffen: E = E_a everywhere); NaN if it never does (or its E varies)."""
        b = self.params.blastocyst
        if b.E_b != b.E_a and math.isfinite(b.eps_s):
            return math.nan
        return first_crossing(self.h["tau1_blastocyst"] / b.E_a, self.h["pressure"], 1.0)

    @property
    def final(self) -> dict:
        """The last accepted state (summary.json ``final``)."""
        return self.summary["final"]


def _membrane(params: P.Parameters) -> tuple[float, float]:
    """Mid-surface radius R_0 and thickness h_0 of the blastocyst [R_i]."""
    g = params.geometry
    return 0.5 * (g.R_i + g.R_s), g.R_s - g.R_i


def _agreement_limit(runs: list[_Run], tolerance: float = 0.02) -> float:
    """The pressure up to which the runs' V/V0 agree within ``tolerance`` (on a common pressure grid)."""
    top = min(r.h["pressure"].max() for r in runs)
    grid = np.linspace(1e-4, top, 2000)
    V = np.array([np.interp(grid, r.h["pressure"], r.h["volume_ratio"]) for r in runs])
    apart = np.flatnonzero(V.max(axis=0) / V.min(axis=0) - 1 > tolerance)
    return float(grid[apart[0]]) if len(apart) else float(top)


def _compare(kind: str, publication, solver: float) -> tuple[float | None, str]:
    """(relative difference, verdict) of a statement: a value ("value"), a bound the solver's value must
    stay above ("lower") or below ("upper"), or words ("words": no number to compare)."""
    if kind == "words" or not math.isfinite(solver):
        return None, "-"
    if publication == 0:
        return None, f"{solver - publication:+.3g} (absolute)"
    difference = solver / publication - 1
    if kind == "value":
        return difference, f"{100 * difference:+.1f} %"
    holds = solver >= publication if kind == "lower" else solver <= publication
    return difference, f"{'holds' if holds else 'violated'} ({100 * difference:+.1f} %)"


def _share(run: _Run) -> float:
    """Time from the start of separation to its completion (the zona's contact from 95 % to 5 %: the escape
    essentially complete, events.py), over the total time."""
    return (run.event("nearly_escaped") - run.event("separation_onset")) / run.event("nearly_escaped")


def _kinetic_share(run: _Run) -> float:
    """Largest kinetic energy over the stress work late in the run (p > 0.013) and up to the publication's end,
    where tau_1 first reaches E_a in the blastocyst (its dynamic runs stopped there; past it the pole that
    thins runs away, docs/instability.md)."""
    before_end = np.cumsum(run.h["tau1_blastocyst"] >= run.params.blastocyst.E_a) == 0
    late = (run.h["pressure"] > 0.013) & before_end
    if not late.any():
        return math.nan
    return float(np.max(run.h["kinetic_energy"][late] / np.abs(run.h["stress_work"][late])))


def _tau1_before_separation(run: _Run) -> float:
    """The blastocyst's largest tau_1 [E_i^a] up to the start of separation (the whole run if none)."""
    before = run.h["time"] <= run.event("separation_onset") if "separation_onset" in run.events else slice(None)
    return float(np.max(run.h["tau1_blastocyst"][before]))


def _elastic_membrane_maximum(run: _Run) -> float:
    """p_m = 4/(3e) (h_0/R_0) E [Eq. 17] of the run's blastocyst, R_0 the mid-surface radius."""
    R_0, h_0 = _membrane(run.params)
    return membrane_pressure(1.0 / 3.0, run.params.blastocyst.E_a, h_0 / R_0)


#: V/V0 at which statement 2's pressure shifts are compared (the medium's effect at equal volume)
SHIFT_VOLUMES = (2.0, 5.0)
#: statement 9's kinetic-energy share: the peak of a fluctuating quantity, left out of the largest changes
KINETIC_SHARE = ("case 1: largest kinetic energy over stress work late in the run (p > 0.013, until tau_1 = E: "
                 "the publication's end; up to 6 %)")
#: (statement, quantity, publication's value, kind (see _compare), runs needed, solver's value from them, unit)
STATEMENTS = (
    *((1, f"cases 1-4: p up to which V/V0 agree within {round(100 * tol)} % ('essentially the same'; "
          "the tolerance is ours)", 0.0125,
       "value", ("case1", "case2", "case3", "case4"), lambda *c, tol=tol: _agreement_limit(list(c), tol), "E_i^a")
      for tol in (0.02, 0.05)),
    *((1, f"case {k}: p at the start of separation (none before p ~ 0.0125)", 0.0125, "lower", (f"case{k}",),
       lambda c: c.event("separation_onset", "pressure"), "E_i^a") for k in (1, 2, 3, 4)),
    *((2, f"medium, no stiffening: p of case 2 over case 1 at equal V/V0 = {v:g} (small effect)", "small", "words",
       ("case1", "case2"), lambda c1, c2, v=v: c2.pressure_at_volume(v) / c1.pressure_at_volume(v), "")
      for v in SHIFT_VOLUMES),
    *((2, f"medium, stiffening: p of case 4 over case 3 at equal V/V0 = {v:g} (large effect)", "large", "words",
       ("case3", "case4"), lambda c3, c4, v=v: c4.pressure_at_volume(v) / c3.pressure_at_volume(v), "")
      for v in SHIFT_VOLUMES),
    (2, "medium, stiffening: hatching time of case 4 over case 3 (slow expansion)", "large", "words",
     ("case3", "case4"), lambda c3, c4: c4.event("nearly_escaped") / c3.event("nearly_escaped"), ""),
    (3, "case 1: p of the rapid volume growth (mean of p at V/V0 = 4 and 12)", 0.014, "value", ("case1",),
     lambda c: 0.5 * (c.pressure_at_volume(4.0) + c.pressure_at_volume(12.0)), "E_i^a"),
    (3, "case 1: p where hatching is essentially complete", 0.0135, "value", ("case1",),
     lambda c: c.event("nearly_escaped", "pressure"), "E_i^a"),
    (3, "case 1: average membrane stress sigma/E at p = 0.0135 [Eq. 14]", 0.24, "value", ("case1",),
     lambda c: c.membrane_stress(0.0135), ""),
    (3, "case 2: average membrane stress sigma/E at its figure time t = 38.0 (p = 0.01425) [Eq. 14]", 0.37,
     "value", ("case2",), lambda c: c.at_time("membrane_stress", 38.0), ""),
    (3, "case 2: p where tau_1 first reaches E in the blastocyst ('shortly after' 0.0143)", 0.0143, "lower", ("case2",),
     _Run.tau1_end_pressure, "E_i^a"),
    (3, "case 2: polar angle of the blastocyst's tau_1 maximum at the end (0: on the z-axis)", 0.0, "value",
     ("case2",), lambda c: c.final.get("tau1_at_deg", {}).get("blastocyst", math.nan), "deg"),
    (4, "V/V0 of case 1 at p = 0.01382", 12.2, "value", ("case1",), lambda c: c.volume_at(0.01382), ""),
    (4, "V/V0 of case 3 at p = 0.01382", 7.1, "value", ("case3",), lambda c: c.volume_at(0.01382), ""),
    (4, "stiffening's reduction of V/V0 at p = 0.01382: case 3 over case 1 (7.1 / 12.2)", 7.1 / 12.2, "value",
     ("case1", "case3"), lambda c1, c3: c3.volume_at(0.01382) / c1.volume_at(0.01382), ""),
    (5, "case 4: time where hatching is essentially complete", 44.4, "value", ("case4",),
     lambda c: c.event("nearly_escaped"), "t_i"),
    (5, "case 4: start of separation to complete, share of the total time", 0.18, "value", ("case4",), _share, ""),
    (6, "cases 1-4: highest pressure reached (below 0.02)", 0.02, "upper", ("case1", "case2", "case3", "case4"),
     lambda *c: max(x.h["pressure"].max() for x in c), "E_i^a"),
    (6, "case 5: time of the end of the run (numerical, early in the bulging)", "before separation", "words",
     ("case5",), lambda c: c.final["time"], "t_i"),
    (6, "case 5: time of the start of separation (none before the end)", "none", "words", ("case5",),
     lambda c: c.event("separation_onset"), "t_i"),
    (6, "case 6: time of the start of separation", 103.9, "value", ("case6",),
     lambda c: c.event("separation_onset"), "t_i"),
    (6, "case 6: time where the escape is nearly complete", 107.6, "value", ("case6",),
     lambda c: c.event("nearly_escaped"), "t_i"),
    (6, "case 6: start of separation to complete, share of the total time", 0.04, "value", ("case6",), _share, ""),
    (6, "case 6: time of the end of the run (the publication's ran to 107.6 at least)", 107.6, "lower", ("case6",),
     lambda c: c.final["time"], "t_i"),
    (6, "case 6: share of the blastocyst beyond the opening at the end of the run (nearly complete: 0.9)", 0.9,
     "lower",
     ("case6",), lambda c: c.h["escaped_fraction"][-1], ""),
    (7, "hatching time, 47 deg (case 4)", 14.8, "value", ("case4",), lambda c: c.event("nearly_escaped", "hours"),
     "h"),
    (7, "hatching time, 21.5 deg (case 6)", 35.8, "value", ("case6",), lambda c: c.event("nearly_escaped", "hours"),
     "h"),
    (8, "free blastocyst: p at the limit point (slope of p-V below 1 % of its initial value; the threshold is ours)",
     0.012, "value", ("free-blastocyst",), lambda c: c.event("limit_point", "pressure"), "E_i^a"),
    (8, "free blastocyst: p of the rapid volume growth, as statement 3 measures it (mean of p at V/V0 = 4 and 12)",
     0.012, "value", ("free-blastocyst",), lambda c: 0.5 * (c.pressure_at_volume(4.0) + c.pressure_at_volume(12.0)),
     "E_i^a"),
    (8, "free blastocyst: p where tau_1 first reaches E", 0.012, "value", ("free-blastocyst",),
     _Run.tau1_end_pressure, "E_i^a"),
    (8, "elastic membrane estimate of p_m [Eq. 17], R_0 = (R_i + R_s)/2 (closed form)", 0.09, "value",
     ("free-blastocyst",), _elastic_membrane_maximum, "E_i^a"),
    (9, "case 1 with inertia: p at V/V0 = 16 (the publication's reference run is not identified: case 1 assumed)",
     0.0136, "value", ("case1",), lambda c: c.pressure_at_volume(16.0), "E_i^a"),
    (10, "case 1: p at the end of the run (the publication: unstable shortly after 0.0135)", 0.0135, "lower",
     ("case1",), lambda c: c.final["pressure"], "E_i^a"),
    (10, "case 3: tau_1 / E_i^b in the blastocyst at the end of the run (its end: tau_1 >= E_i^b)", 1.0, "lower",
     ("case3",), lambda c: c.h["tau1_blastocyst"][-1] / c.params.blastocyst.E_b, ""),
    (10, "case 6: largest tau_1 / E_i^b in the blastocyst when the escape is nearly complete (the publication: "
         "of the order of 1 at t = 107.6)", 1.0, "value", ("case6",),
     lambda c: c.at_time("tau1_blastocyst", c.event("nearly_escaped")) / c.params.blastocyst.E_b, ""),
    (12, "medium, soft blastocyst: time of the start of separation, case 2 over case 1 (> 1: retarded)", 1.0,
     "lower", ("case1", "case2"), lambda c1, c2: c2.event("separation_onset") / c1.event("separation_onset"), ""),
    (12, "medium, soft blastocyst: largest tau_1 in the blastocyst up to separation, case 2 over case 1 (> 1)",
     1.0, "lower", ("case1", "case2"), lambda c1, c2: _tau1_before_separation(c2) / _tau1_before_separation(c1),
     ""),
    (12, "medium, stiffening: V/V0 at the start of separation, case 4 over case 3 (< 1: separation favoured)",
     1.0, "upper", ("case3", "case4"),
     lambda c3, c4: c4.event("separation_onset", "volume_ratio") / c3.event("separation_onset", "volume_ratio"), ""),
    (13, "V/V0 of case 2 at t = 35.5 over case 1 at t = 33.3 ('nearly the same' configuration)", 1.0, "value",
     ("case1", "case2"), lambda c1, c2: c2.at_time("volume_ratio", 35.5) / c1.at_time("volume_ratio", 33.3), ""),
    (14, "case 4: time of the start of separation ('shortly after' 35.5, about 37.8)", 37.8, "value", ("case4",),
     lambda c: c.event("separation_onset"), "t_i"),
    (15, "V/V0 of case 6 at t = 62.7 over case 5 at t = 59.0 ('deforms much like')", 1.0, "value",
     ("case5", "case6"), lambda c5, c6: c6.at_time("volume_ratio", 62.7) / c5.at_time("volume_ratio", 59.0), ""),
    (9, KINETIC_SHARE, 0.06, "upper", ("case1",), _kinetic_share, ""),
)


def refinement_levels(studies: Path) -> dict[str, dict[int, Path]]:
    """The finished levels of the refinement studies under ``studies`` (one per case, as ``hatching refine CASE
    --out STUDIES/CASE`` writes them): case label -> {refine factor: run folder}."""
    found: dict[str, dict[int, Path]] = {}
    for folder in sorted(Path(studies).glob("*/refine_*")):
        refine = folder.name.removeprefix("refine_")
        if refine.isdigit() and holds_complete_run(folder):
            found.setdefault(folder.parent.name, {})[int(refine)] = folder
    return found


def _value_on_levels(value, needed: tuple[str, ...], levels: dict[str, dict[int, Path]],
                     cache: dict[Path, _Run]) -> tuple[list[int], list[float | None]]:
    """A statement's value on each refinement level that every run it needs has (coarse to fine)."""
    common = sorted(set.intersection(*(set(levels.get(label, {})) for label in needed)))
    values = []
    for r in common:
        runs = [cache.setdefault(levels[label][r], _Run(levels[label][r])) for label in needed]
        v = float(value(*runs))
        values.append(v if math.isfinite(v) else None)
    return common, values


def statements(folders: dict[str, Path], studies: Path | None = None) -> list[dict]:
    """The statements of docs/model.md §5.3 whose runs are in ``folders``, each with the publication's value,
    this solver's and their relative difference (absolute where the publication's value is 0); with
    ``studies`` (refinement studies, :func:`refinement_levels`) also the value on each level and the GCI of the
    finest (studies/refine.py's formula) where two levels or more reach it."""
    runs = {label: _Run(folder) for label, folder in folders.items()}
    levels = refinement_levels(studies) if studies is not None else {}
    cache: dict[Path, _Run] = {}
    rows = []
    for number, quantity, publication, kind, needed, value, unit in STATEMENTS:
        if all(label in runs for label in needed):
            solver = float(value(*(runs[label] for label in needed)))
            difference, verdict = _compare(kind, publication, solver)
            row = {"statement": number, "quantity": quantity, "publication": publication, "kind": kind,
                   "solver": solver, "unit": unit, "difference": difference, "verdict": verdict}
            if levels:
                refines, values = _value_on_levels(value, needed, levels, cache)
                study = convergence(values, refines) if len(refines) >= 2 else {"gci": None}
                row.update(refines=refines, level_values=values, gci=study["gci"])
            rows.append(row)
    return rows


# ------------------------------------------------------------------ report

def _cell(value) -> str:
    if isinstance(value, float):
        return "-" if not math.isfinite(value) else f"{value:.4g}"
    return str(value)


def _gci_cell(row: dict) -> str:
    """The GCI of a row's value (percent) with its levels' values, '-' where no study reaches it."""
    if row.get("gci") is None:
        return "-"
    values = " / ".join(_cell(v if v is not None else math.nan) for v in row["level_values"])
    return f"{100 * row['gci']:.2g} % (refine {', '.join(map(str, row['refines']))}: {values})"


def markdown(rows: list[dict], runs: dict[str, Path]) -> str:
    """The statements' table (with a GCI column where refinement studies were given) and a table of the runs
    (termination, steps, wall time, final state)."""
    with_gci = any("gci" in row for row in rows)
    lines = ["| # | quantity | publication | this solver | unit | difference |" + (" GCI |" if with_gci else ""),
             "|---|---|---|---|---|---|" + ("---|" if with_gci else "")]
    for row in rows:
        lines.append(f"| {row['statement']} | {row['quantity']} | {_cell(row['publication'])} | "
                     f"{_cell(row['solver'])} | {row['unit']} | {row['verdict']} |"
                     + (f" {_gci_cell(row)} |" if with_gci else ""))
    lines += ["", "| run | termination | steps | rejected | wall s | final t [t_i] | final p | final V/V0 |",
              "|---|---|---|---|---|---|---|---|"]
    for label, folder in runs.items():
        s = json.loads((folder / "summary.json").read_text())
        f = s["final"]
        lines.append(f"| {label} | {s['termination']} | {s['steps']} | {s['rejected_steps']} | "
                     f"{s['wall_seconds']:.0f} | {f['time']:.2f} | {f['pressure']:.5f} | {f['volume_ratio']:.3g} |")
    return "\n".join(lines) + "\n"


def collect_pictures(runs: dict[str, Path], target: Path) -> list[Path]:
    """Copy each run's snapshots at the figure times to target/LABEL_tT.png."""
    by_label = {r.label: r for r in RUNS}
    written = []
    for label, folder in runs.items():
        shots = sorted(folder.glob("snapshot_*.png"))
        for t, shot in zip(by_label[label].figure_times, shots):
            path = target / f"{label}_t{t:g}.png"
            shutil.copyfile(shot, path)
            written.append(path)
    return written


def _largest_changes(tables: dict[str, list[dict]]) -> str:
    """Per choice: the largest relative change of a statement's value from the defaults (``KINETIC_SHARE``
    left out), and which one."""
    base = {row["quantity"]: row for row in tables["defaults"]}
    lines = ["| choice | largest change | statement | matters (> 5 %) |", "|---|---|---|---|"]
    for name, rows in tables.items():
        if name == "defaults":
            continue
        if rows is None:
            lines.append(f"| {name} | no run finished | - | - |")
            continue
        changes = [(abs(r["solver"] / b["solver"] - 1), b) for r in rows for b in [base[r["quantity"]]]
                   if b["solver"] and math.isfinite(r["solver"]) and math.isfinite(b["solver"])
                   and r["quantity"] != KINETIC_SHARE]
        if not changes:
            lines.append(f"| {name} | no statement reached | - | - |")
            continue
        big, row = max(changes, key=lambda c: c[0])
        lines.append(f"| {name} | {100 * big:.1f} % | [{row['statement']}] {row['quantity']} | "
                     f"{'yes' if big > 0.05 else 'no'} |")
    return "\n".join(lines) + "\n"


#: how the solver's values are read (printed under the table of docs/validation.md)
NOTES = """\
* Separation begins when the zona's interface area touching the blastocyst (gap below 0.01 R_i) falls below
  95 % of it; hatching is essentially complete ("nearly escaped", the separation complete) when below 5 %,
  half of the blastocyst or more beyond the zona's opening (docs/model.md §5.2). Cases 1 and 3 run on past
  their escape, as the publication's did.
* The average membrane stress [Eq. 14] is read as sigma = p (V/V0) R_0 / (2 h_0) with R_0 = (R_i + R_s)/2
  and h_0 = R_s - R_i (the thin incompressible membrane of Eq. 13); the same R_0 enters Eq. 17.
* GCI (with `--refinement`): the statement's value read the same way from each level of the refinement
  studies (`hatching refine CASE --out DIR/CASE`: whole runs at refine 1, 2, 4, the time tolerance scaled per
  level), Roache's grid convergence index of the finest level (F_s = 1.25 with three levels and the observed
  order, F_s = 3 and order 2 with two; docs/convergence.md). The study's runs write fewer snapshots than
  validate's, so its refine-1 value may differ from the column "this solver" in the last digits.
* A bound ("none before", "below", "up to") is reported as holding or violated, with the margin; a
  publication's value given in words has no difference.
* Statement 2 is read as the publication's figures show it: the pressure shift of the p-V curve at equal
  V/V0 (the medium lowers the effective pressure, Eq. 26), not the volume at equal pressure.
* Statements 11 (the open question: mechanical or numerical end), 16 (the viscous membrane estimate of
  Eq. 25) and 17 (the figure times: the snapshots below) have no row: 11 is answered in docs/instability.md.
* Statement 9's run without inertia is not reproduced: case 1 has no medium (c = 0), so without inertia
  nothing but `numerics.drag_regularisation` resists the snap of the escape, and the implicit quasi-static
  run crawls there (24 x 2 mesh: dt ~ 1e-6 t_i at V/V0 = 3.0, p = 0.01269, after 10,500 steps).
"""


def beside_markdown(rows: list[dict], runs: dict[str, Path], other: dict[str, Path]) -> str:
    """The statements whose value differs between ``runs`` and a second set of finished runs ``other`` (the
    same cases under other parameters, e.g. the publication's tau_1 = E end), side by side, headed by the
    parameters in which the two sets differ."""
    other_rows = {row["quantity"]: row for row in statements(other)}
    changed = sorted({d for label in runs if label in other
                      for d in P.differences(P.load_stored(str(runs[label] / "config.toml")),
                                             P.load_stored(str(other[label] / "config.toml")))})
    lines = [f"The same statements from runs of the same cases (`hatching validate --beside`) whose parameters "
             f"differ from those above in {', '.join(f'`{d}`' for d in changed) or 'nothing'} (in one case or "
             "more). Only the rows that differ are listed.", "",
             "| # | quantity | publication | above | difference | beside | difference |", "|---|---|---|---|---|---|---|"]
    for row in rows:
        twin = other_rows.get(row["quantity"])
        if twin is None or _cell(twin["solver"]) == _cell(row["solver"]):
            continue
        lines.append(f"| {row['statement']} | {row['quantity']} | {_cell(row['publication'])} | {_cell(row['solver'])} "
                     f"| {row['verdict']} | {_cell(twin['solver'])} | {twin['verdict']} |")
    return "\n".join(lines) + "\n"


def write_report(runs: dict[str, Path], out: Path, tables: dict[str, list[dict]] | None = None,
                 studies: Path | None = None, beside: tuple[str, dict[str, Path]] | None = None) -> list[dict]:
    """validation.md and validation.json in ``out``, the p-V overlays and snapshots in out/validation/,
    from finished run folders (``tables``: the sensitivity study, if it ran; ``studies``: refinement studies
    for a GCI column, :func:`statements`; ``beside``: a section title and a second set of finished runs,
    :func:`beside_markdown`)."""
    from ..simulation.pictures import pv_picture

    rows = statements(runs, studies)
    pictures_dir = out / "validation"
    pictures_dir.mkdir(parents=True, exist_ok=True)
    (out / "validation.json").write_text(json.dumps({"statements": rows, "runs": {k: str(v) for k, v in runs.items()},
                                                    "sensitivity": tables}, indent=2, default=str) + "\n")
    pictures = collect_pictures(runs, pictures_dir)
    for name, labels, title in (("pv_large_opening.png", ("case1", "case2", "case3", "case4"), "cases 1-4 (47 deg)"),
                                ("pv_small_opening.png", ("case5", "case6"), "cases 5-6 (21.5 deg)")):
        curves = [run_curve(runs[k]) for k in labels if k in runs]
        if curves:
            pv_picture(curves, pictures_dir / name, f"p-V, {title}", linear=True)
    text = ["# Validation against the publication's statements", "",
            "Generated by `hatching validate` (the statements as numbered in docs/model.md §5.3; how each of this",
            "solver's values is defined: `hatching_fenicsx/studies/validate.py`). Differences are relative to the",
            "publication's value.", "", markdown(rows, runs), NOTES,
            "![p-V, cases 1-4](validation/pv_large_opening.png)", "",
            "![p-V, cases 5-6](validation/pv_small_opening.png)", "", "## Snapshots at the publication's figure times",
            ""]
    text += [f"![{p.stem}](validation/{p.name})" for p in pictures]
    if beside:
        text += ["", f"## {beside[0]}", "", beside_markdown(rows, runs, beside[1])]
    if tables:
        text += ["", "## Sensitivity", "",
                 "`hatching validate --sensitivity`: cases 1 and 4 (3 and 4 for the strain measure) again under each "
                 "choice below, everything else at its default; each cell is the solver's value and its change "
                 "from the defaults. The first table leaves out statement 9's kinetic-energy share (the peak of a "
                 "fluctuating quantity: it moves by 9-30 % under most choices).", "", _largest_changes(tables), "", sensitivity_markdown(tables)]
    (out / "validation.md").write_text("\n".join(text) + "\n")
    return rows
