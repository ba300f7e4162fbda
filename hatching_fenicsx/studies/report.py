"""Finished runs read back: their p-V pictures (``hatching plot``) and tables of V/V0 at the tabulated pressures
and the event times (demos, closing notes)."""

from __future__ import annotations

import json
import math
from pathlib import Path

from .. import parameters as P
from ..errors import InputFileError
from ..files import read_json_object
from ..simulation.pictures import PV_AXES
from ..simulation.events import detect
from ..simulation.history import PRESSURE_LEVELS, history_curve, history_rows, volume_at_pressures

#: events shown in the tables, in their order in a hatching run
TABLE_EVENTS = ("bulging_onset", "separation_onset", "limit_point", "half_escaped", "nearly_escaped", "escape_complete",
                "termination")
#: the largest |p| [E_i^a] or V/V0 a p-V picture draws (a run's stay far below it; beyond, the file is damaged)
PLOTTABLE = 1e100


def run_curve(folder: Path, units: str = "normalised") -> dict:
    """A run folder's p-V curve with its events, labelled 'case [scheme]' (for ``pictures.pv_picture`` in
    ``units``, "normalised" or "physical"); ValueError naming the file (history.csv or summary.json) that does
    not hold what a run writes."""
    folder = Path(folder)
    x_key, _, y_key, _ = PV_AXES[units]
    summary_file = folder / "summary.json"
    summary = read_json_object(summary_file) if summary_file.exists() else {}
    events = summary.get("events", [])
    if not isinstance(events, list) or not all(isinstance(e, dict) and isinstance(e.get("name"), str)
                                               and _plottable(e.get(x_key)) and _plottable(e.get(y_key))
                                               for e in events):
        raise ValueError(f"{summary_file}: events must be a list of {{name, {x_key}, {y_key}}}, each a "
                         f"number of magnitude below {PLOTTABLE:g}")
    rows = history_rows(folder)
    for key in (x_key, y_key):
        if key not in rows[0]:
            older = " (a run of an earlier version: plot it with --units normalised)" if units == "physical" else ""
            raise ValueError(f"{folder / 'history.csv'}: no column {key!r}{older}")
    curve = history_curve(rows, "", events)
    for key in (x_key, y_key):
        if not all(_plottable(v) or math.isnan(v) for v in curve[key]):
            raise ValueError(f"{folder / 'history.csv'}: a {key} is not a number of magnitude below {PLOTTABLE:g} "
                             "(or an empty cell)")
    label = f"{summary.get('case', folder.name)} [{summary.get('scheme', '?')}]"
    return {**curve, "label": label.replace("$", r"\$")}  # drawn as written, never read as mathtext


def distinct_labels(labels: list[str], folders: list[Path]) -> list[str]:
    """``labels`` with each that several runs share followed by its folder's name ('case4 [implicit]
    (case4-30deg)'), or by its folder as given where the names are shared too."""
    names = [Path(f).name for f in folders]
    shown = []
    for label, name, folder in zip(labels, names, folders):
        if labels.count(label) == 1:
            shown.append(label)
        else:
            where = (name if names.count(name) == 1 else str(folder)).replace("$", r"\$")
            shown.append(f"{label} ({where})")
    return shown


def hours_per_pressure(folders: list[Path], units: str) -> float | None:
    """Hours per unit of the drawn pressure (E_i^a, or kPa in physical ``units``) when every run has a
    config.toml and a prescribed pressure rate, the same in hours (a time axis serves them all); else None."""
    rates = []
    for folder in folders:
        try:
            params = P.load_stored(str(Path(folder) / "config.toml"))
        except P.ParameterError:
            return None
        if params.loading.mode != "pressure" or params.loading.pdot <= 0:
            return None
        per_hour = params.loading.pdot / P.hours(1.0, params.units)  # [E_i^a / h]
        rates.append(P.kilopascals(per_hour, params.units) if units == "physical" else per_hour)
    return 1.0 / rates[0] if rates and all(math.isclose(r, rates[0], rel_tol=1e-9) for r in rates) else None


def plot(folders: list[Path], out: Path, labels: list[str] | None = None, units: str = "normalised") -> dict:
    """``hatching plot``: the p-V curves of run folders into the picture ``out`` (png, pdf or svg), in
    ``units`` ("normalised": p/E_i^a and V/V0; "physical": kPa and pL), with a time axis in hours where the runs
    share their pressure rate; ``labels`` (one per folder) or distinct default ones.  ParameterError, one line,
    for input that cannot be drawn; returns what ``pictures.pv_picture`` drew."""
    from ..simulation.pictures import pv_picture

    formats = ("png", "pdf", "svg")
    if out.suffix.lstrip(".").lower() not in formats:
        raise P.ParameterError(f"plot --out {out}: give a picture file ending in "
                               + ", ".join(f".{f}" for f in formats))
    for folder in folders:
        if not (folder / "history.csv").is_file():
            raise InputFileError(f"{folder} has no history.csv: not a run folder")
    if labels and len(labels) != len(folders):
        raise P.ParameterError(f"plot --label: give one label per run folder ({len(folders)}), got {len(labels)}")
    for label in labels or ():
        _check_mathtext(label)
    curves = []
    for folder in folders:
        try:
            curves.append(run_curve(folder, units))
        except ValueError as exc:
            raise P.ParameterError(f"plot: {exc}") from None  # a column --units asks for
    shown = labels or distinct_labels([c["label"] for c in curves], folders)
    for curve, label in zip(curves, shown):
        curve["label"] = label
    return pv_picture(curves, out, "p-V of " + ", ".join(c["label"] for c in curves), units=units,
                      hours_per_pressure=hours_per_pressure(folders, units))


def _check_mathtext(label: str) -> None:
    """ParameterError for a --label that matplotlib would read as mathtext ($...$) and cannot typeset."""
    from matplotlib import cbook
    from matplotlib.mathtext import MathTextParser

    if cbook.is_math_text(label):
        try:
            MathTextParser("path").parse(label)
        except ValueError:
            raise P.ParameterError(f"plot --label {label!r}: matplotlib cannot typeset it as mathtext; valid is "
                                   r"plain text, $...$ of valid mathtext, or \$ for a dollar sign") from None


def _plottable(value) -> bool:
    """A number (not a boolean) of magnitude below PLOTTABLE."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and abs(value) < PLOTTABLE


def run_row(folder: Path) -> dict:
    """One run folder (history.csv, summary.json) as a table row."""
    folder = Path(folder)
    summary = read_json_object(folder / "summary.json")
    history = history_rows(folder)
    events = {e["name"]: e for e in detect(history)}  # from the history: the current event definitions
    return {"case": summary["case"], "scheme": summary["scheme"], "termination": summary["termination"],
            "steps": summary["steps"], "rejected": summary["rejected_steps"], "wall_seconds": summary["wall_seconds"],
            "final": summary["final"], "volume_at_pressure": volume_at_pressures(history),
            "event_hours": {name: events[name]["hours"] for name in TABLE_EVENTS if name in events}}


def markdown_table(rows: list[dict]) -> str:
    """Markdown: one line per run; '-' where a pressure or an event was not reached."""
    levels = [f"{p:g}" for p in PRESSURE_LEVELS]
    head = (["case", "termination", "steps", "wall s"] + [f"V/V0 @ p={p}" for p in levels]
            + [f"{e} [h]" for e in TABLE_EVENTS])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["case"], r["termination"], str(r["steps"]), f"{r['wall_seconds']:.0f}"]
        cells += [f"{r['volume_at_pressure'][p]:.3g}" if p in r["volume_at_pressure"] else "-" for p in levels]
        cells += [f"{r['event_hours'][e]:.2f}" if e in r["event_hours"] else "-" for e in TABLE_EVENTS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def overlay_and_table(folders: list[Path], picture: Path, title: str, comm=None) -> tuple[list[dict], str]:
    """Rows and markdown table of several run folders; their p-V curves overlaid into ``picture`` (rank 0)."""
    from mpi4py import MPI

    from ..simulation.pictures import pv_picture

    comm = comm if comm is not None else MPI.COMM_WORLD
    rows = [run_row(folder) for folder in folders]
    if comm.rank == 0:
        pv_picture([run_curve(folder) for folder in folders], picture, title)
    comm.Barrier()  # the picture exists on return, on every rank
    return rows, markdown_table(rows)
