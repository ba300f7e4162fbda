"""Tables of finished runs: V/V0 at the tabulated pressures and the event times (demos, closing notes)."""

from __future__ import annotations

import json
from pathlib import Path

from ..simulation.events import detect
from ..simulation.history import PRESSURE_LEVELS, history_curve, history_rows, volume_at_pressures

#: events shown in the tables, in their order in a hatching run
TABLE_EVENTS = ("bulging_onset", "separation_onset", "limit_point", "half_escaped", "nearly_escaped", "escape_complete",
                "termination")


def run_curve(folder: Path) -> dict:
    """A run folder's p-V curve with its events, labelled 'case [scheme]' (for ``pictures.pv_picture``)."""
    folder = Path(folder)
    summary_file = folder / "summary.json"
    summary = json.loads(summary_file.read_text()) if summary_file.is_file() else {}
    label = f"{summary.get('case', folder.name)} [{summary.get('scheme', '?')}]"
    return history_curve(history_rows(folder), label, summary.get("events", []))


def run_row(folder: Path) -> dict:
    """One run folder (history.csv, summary.json) as a table row."""
    folder = Path(folder)
    summary = json.loads((folder / "summary.json").read_text())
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
