"""Parameter sweeps: every combination of the ``--vary`` values, one run each, a table and a picture.

``--vary zona.E_a=2,4.286,8 --vary geometry.theta0=20,47`` runs the product of
the values (here 6 runs), each in its own folder ``OUT/zona.E_a_2__geometry.theta0_20``,
on an engine of ``engine.run_cases`` (processes on this machine or Dask).  Per run,
``sweep.csv`` and ``sweep.json`` give

* the varied values (and for ``geometry.theta0`` the opening the mesh has, whole elements)
* ``hatching_hours``, ``hatching_pressure``: time [h] and pressure [E_i^a] of the ``half_escaped``
  event (half of the blastocyst's volume beyond the zona's opening, events.py), empty if not reached;
  ``nearly_escaped_hours`` of the ``nearly_escaped`` event (the separation complete)
* ``peak_pressure`` [E_i^a] and ``peak_tau1_<body>`` [E_i^a]: the largest values in the run's history
* ``valve_openings``: how many times the leak valve opened (mechanics/valve.py; empty without a valve)
* ``final_volume_ratio``, ``final_hours``, ``steps``, ``termination``, ``exit_status``, ``folder``

and ``sweep.png`` draws the hatching time and the peak pressure against each varied
parameter (a line for each combination of the others).
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import logging
import math
from pathlib import Path

from .. import parameters as P
from ..simulation.events import detect
from ..simulation.folder import make_folder
from ..simulation.history import history_rows
from ..files import write_atomic
from ..parameters import ParameterError
from .engine import Case, check_engine, check_jobs, is_writer, override_text, run_cases

log = logging.getLogger(__name__)

#: the most runs a sweep starts unless told more (``--max-runs``): a larger product of values is likely a typo
MAX_RUNS = 1000
BODIES = ("blastocyst", "zona")
THETA0 = "geometry.theta0"
#: the columns of sweep.csv after the varied parameters
COLUMNS = ("theta0_meshed_deg", "hatching_hours", "hatching_pressure", "nearly_escaped_hours", "peak_pressure",
           *(f"peak_tau1_{body}" for body in BODIES), "valve_openings", "final_volume_ratio", "final_hours", "steps", "termination",
           "exit_status", "folder")


def parse_vary(texts: list[str]) -> dict[str, tuple]:
    """``["KEY=V1,V2,...", ...]`` as {KEY: (V1, V2, ...)}, each value read as ``--set KEY=V`` reads it."""
    vary: dict[str, tuple] = {}
    for text in texts:
        key, _, raw = text.partition("=")
        key = key.strip()
        items = [item.strip() for item in raw.split(",")]
        if not key or not raw.strip() or "" in items:
            raise ParameterError(f"--vary {text!r}: expected section.key=value,value,... (e.g. geometry.theta0=20,47)")
        if key in vary:
            raise ParameterError(f"--vary {key}: given twice; give all its values in one --vary {key}=...")
        values = tuple(P.parse_override(f"{key}={item}")[1] for item in items)
        for value in values:  # the key known and each value of its type (not an array or table)
            P.set_value(P.Parameters(), key, value)
        if len(set(values)) != len(values):
            raise ParameterError(f"--vary {text!r}: a value is repeated")
        vary[key] = values
    if not vary:
        raise ParameterError("sweep: give at least one --vary section.key=value,value,...")
    return vary


def sweep_points(vary: dict[str, tuple]) -> list[dict]:
    """Every combination of the values, the first parameter varying slowest: [{KEY: value, ...}, ...]."""
    return [dict(zip(vary, values)) for values in itertools.product(*vary.values())]


def _text(value) -> str:
    """A value in a folder name, a legend or a table (``inf``, ``true``, ``4.286``, ``2``)."""
    if isinstance(value, bool):
        return str(value).lower()
    return f"{value:.12g}" if isinstance(value, float) else str(value)


def point_overrides(point: dict) -> list[str]:
    """The ``--set`` overrides of one point of the sweep."""
    return [override_text(key, value) for key, value in point.items()]


def point_folder(out: Path, point: dict) -> Path:
    """The run folder of one point: ``OUT/KEY1_VALUE1__KEY2_VALUE2``."""
    name = "__".join(f"{key}_{_text(value)}" for key, value in point.items())
    return Path(out) / "".join(c if c.isalnum() or c in "._-+" else "_" for c in name)


def check_sweep(model: str, overrides: list[str], vary: dict[str, tuple], max_runs: int = MAX_RUNS) -> list[dict]:
    """The points of the sweep, every one's parameters checked (one line naming the first bad one); a sweep of
    more than ``max_runs`` runs is refused before any is checked (and one of more than MAX_RUNS says its
    size)."""
    both = sorted({P.parse_override(text)[0] for text in overrides} & set(vary))
    if both:
        raise ParameterError(f"--vary {both[0]} is also given with --set: give it once")
    if max_runs < 1:
        raise ParameterError(f"--max-runs {max_runs}: give a whole number >= 1")
    count = math.prod(len(values) for values in vary.values())
    sizes = " x ".join(str(len(values)) for values in vary.values())
    if count > max_runs:
        raise ParameterError(f"sweep: the --vary values make {count} runs ({sizes}), more than --max-runs "
                             f"{max_runs}: give --max-runs {count} to start them all")
    if count > MAX_RUNS:  # confirmed with max_runs: checking them takes a while (about 5 ms a run)
        log.info("sweep of %d runs (%s): checking the parameters of each, then starting them", count, sizes)
    points = sweep_points(vary)
    for point in points:
        P.load(model, [*overrides, *point_overrides(point)])
    return points


def run_sweep(model: str, overrides: list[str], vary: dict[str, tuple], out: Path, jobs: int = 1, ranks: int = 1,
              engine: str = "local", scheduler: str | None = None, max_runs: int = MAX_RUNS,
              resume: bool = False) -> list[dict]:
    """Run every point of the sweep (checked first; at most ``max_runs``; ``resume``: a point's checkpointed run
    in its folder is continued, a finished one kept) on ``engine``, write
    ``out/sweep.csv``, ``sweep.json`` and ``sweep.png``; return the rows (one per point, in the order of
    :func:`sweep_points`)."""
    points = check_sweep(model, overrides, vary, max_runs)
    check_jobs(jobs, ranks)
    check_engine(engine, scheduler)
    out = Path(out)
    make_folder(out)
    cases = [Case(point_folder(out, point).name, model, point_folder(out, point),
                  (*overrides, *point_overrides(point)), resume=resume) for point in points]
    results = run_cases(cases, jobs=jobs, ranks=ranks, engine=engine, scheduler=scheduler)
    rows = [{**point, **run_figures(result.case.out, result.summary), "exit_status": result.exit_status,
             "folder": str(result.case.out)} for point, result in zip(points, results)]
    if is_writer():
        report = {"model": model, "overrides": list(overrides), "vary": {k: list(v) for k, v in vary.items()},
                  "engine": engine, "runs": rows}
        write_atomic(out / "sweep.json", json.dumps(report, indent=2) + "\n")
        write_atomic(out / "sweep.csv", _csv(rows, list(vary)))
        title = f"{model}: {len(rows)} runs" + (f" ({', '.join(overrides)})" if overrides else "")
        sweep_picture(rows, vary, title, out / "sweep.png")
    return rows


def run_figures(folder: Path, summary: dict | None) -> dict:
    """The figures of one run folder (see the module's docstring); None where the run has none."""
    figures = dict.fromkeys(c for c in COLUMNS if c not in ("exit_status", "folder"))
    if summary is not None:
        cycles = summary.get("valve_cycles")
        figures.update(theta0_meshed_deg=summary["theta0_deg"], steps=summary["steps"],
                       termination=summary["termination"], valve_openings=len(cycles) if cycles is not None else None)
    if not (Path(folder) / "history.csv").is_file():
        return figures
    history = history_rows(folder)
    events = {e["name"]: e for e in detect(history)}  # from the history: the current event definitions
    half, nearly = events.get("half_escaped"), events.get("nearly_escaped")
    figures.update(hatching_hours=half["hours"] if half else None, hatching_pressure=half["pressure"] if half else None,
                   nearly_escaped_hours=nearly["hours"] if nearly else None,
                   peak_pressure=_peak(history, "pressure"),
                   final_volume_ratio=history[-1]["volume_ratio"], final_hours=history[-1]["hours"])
    figures.update({f"peak_tau1_{body}": _peak(history, f"tau1_{body}") for body in BODIES})
    return figures


def _peak(history: list[dict], key: str) -> float | None:
    values = [row[key] for row in history if key in row and math.isfinite(row[key])]
    return max(values) if values else None


def _csv(rows: list[dict], keys: list[str]) -> str:
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=[*keys, *COLUMNS], lineterminator="\n")
    writer.writeheader()
    writer.writerows({k: "" if v is None else v for k, v in row.items()} for row in rows)
    return text.getvalue()


def sweep_picture(rows: list[dict], vary: dict[str, tuple], title: str, path: Path) -> None:
    """Hatching time (top) and peak pressure (bottom) against each varied parameter (a column each), a line
    for each combination of the other parameters' values; runs that did not reach half escaped are left out."""
    from ..simulation.pictures import plt

    keys = list(vary)
    fig, axes = plt.subplots(2, len(keys), figsize=(4.6 * len(keys), 7), squeeze=False)
    for column, key in enumerate(keys):
        others = [k for k in keys if k != key]
        for combination in itertools.product(*(vary[k] for k in others)):
            line = [r for r in rows if all(r[k] == v for k, v in zip(others, combination))]
            label = ", ".join(f"{k} = {_text(v)}" for k, v in zip(others, combination)) or None
            for ax, quantity in zip(axes[:, column], ("hatching_hours", "peak_pressure")):
                points = [(_abscissa(r, key), r[quantity]) for r in line if r[quantity] is not None]
                if points and all(isinstance(x, (int, float)) for x, _ in points):
                    ax.plot(*zip(*points), "o-", label=label)
                elif points:  # values that are not numbers (a string parameter): one tick each
                    ax.plot([_text(x) for x, _ in points], [y for _, y in points], "o-", label=label)
        for ax, ylabel in zip(axes[:, column], ("hatching time (half escaped) [h]", "peak pressure p / E_i^a")):
            ax.set_xlabel(f"{key} as meshed [deg]" if key == THETA0 else key)
            ax.set_ylabel(ylabel)
            ax.grid(alpha=0.3)
            if ax.lines and others:
                ax.legend(fontsize=8)
            elif not ax.lines:
                ax.text(0.5, 0.5, "not reached in any run", ha="center", va="center", transform=ax.transAxes)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _abscissa(row: dict, key: str):
    """The value of ``key`` a run had: for the opening the meshed angle (a whole number of elements)."""
    return row["theta0_meshed_deg"] if key == THETA0 and row["theta0_meshed_deg"] is not None else row[key]


def summary_table(rows: list[dict], keys: list[str]) -> str:
    """One line per run: the values of ``keys`` (the varied ones, ...), hatching time and pressure, peak
    pressure, termination (exit status); '-' where a run has no value."""
    def cell(value, width, digits):
        return f"{value:{width}.{digits}f}" if value is not None else f"{'-':>{width}s}"

    lines = [" ".join(f"{k:>17s}" for k in keys) + f" {'hatching h':>10s} {'p hatching':>10s} {'peak p':>9s}  termination"]
    for row in rows:
        lines.append(" ".join(f"{'-' if row[k] is None else _text(row[k]):>17s}" for k in keys)
                     + f" {cell(row['hatching_hours'], 10, 2)} {cell(row['hatching_pressure'], 10, 5)} "
                     f"{cell(row['peak_pressure'], 9, 5)}  {row['termination']} (exit {row['exit_status']})")
    return "\n".join(lines)
