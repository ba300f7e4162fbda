"""Tables of finished runs: V/V0 at the tabulated pressures and the event times (demos, closing notes)."""

from __future__ import annotations

import json
import math
from pathlib import Path

from ..files import read_json_object
from ..simulation.events import detect
from ..simulation.history import PRESSURE_LEVELS, history_curve, history_rows, volume_at_pressures

#: events shown in the tables, in their order in a hatching run
TABLE_EVENTS = ("bulging_onset", "separation_onset", "limit_point", "half_escaped", "nearly_escaped", "escape_complete",
                "termination")
#: the largest |p| [E_i^a] or V/V0 a p-V picture draws (a run's stay far below it; beyond, the file is damaged)
PLOTTABLE = 1e100


def run_curve(folder: Path) -> dict:
    """A run folder's p-V curve with its events, labelled 'case [scheme]' (for ``pictures.pv_picture``);
    ValueError naming the file (history.csv or summary.json) that does not hold what a run writes."""
    folder = Path(folder)
    summary_file = folder / "summary.json"
    summary = read_json_object(summary_file) if summary_file.exists() else {}
    events = summary.get("events", [])
    if not isinstance(events, list) or not all(isinstance(e, dict) and isinstance(e.get("name"), str)
                                               and _plottable(e.get("pressure")) and _plottable(e.get("volume_ratio"))
                                               for e in events):
        raise ValueError(f"{summary_file}: events must be a list of {{name, pressure, volume_ratio}}, each a "
                         f"number of magnitude below {PLOTTABLE:g}")
    rows = history_rows(folder)
    for key in ("pressure", "volume_ratio"):
        if key not in rows[0]:
            raise ValueError(f"{folder / 'history.csv'}: no column {key!r}")
    curve = history_curve(rows, "", events)
    for key in ("pressure", "volume_ratio"):
        if not all(_plottable(v) or math.isnan(v) for v in curve[key]):
            raise ValueError(f"{folder / 'history.csv'}: a {key} is not a number of magnitude below {PLOTTABLE:g} "
                             "(or an empty cell)")
    label = f"{summary.get('case', folder.name)} [{summary.get('scheme', '?')}]"
    return {**curve, "label": label.replace("$", r"\$")}  # drawn as written, never read as mathtext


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
