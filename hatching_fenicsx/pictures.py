"""Pictures drawn with matplotlib (Agg: no display, no EGL needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402

BODY_COLOURS = {"blastocyst": "#f4a582", "zona": "#92c5de"}


def mesh_picture(outlines: dict, title: str, path: Path) -> None:
    """Both shells in the meridian half-plane, coloured by body, element edges drawn."""
    fig, ax = plt.subplots(figsize=(6.5, 8))
    for body, polys in outlines.items():
        if polys is None or len(polys) == 0:
            continue
        ax.add_collection(PolyCollection(polys, facecolors=BODY_COLOURS[body], edgecolors="k",
                                         linewidths=0.3, label=f"{body} ({len(polys)} cells)"))
    ax.autoscale()
    ax.set_aspect("equal")
    ax.set_xlabel("r / R_i")
    ax.set_ylabel("z / R_i")
    ax.set_title(title)
    ax.legend(loc="center left", bbox_to_anchor=(0.02, 0.5))
    ax.axvline(0.0, color="0.5", lw=0.8, ls="--")
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)


def pv_picture(runs: list[dict], path: Path, title: str, linear: bool = False) -> None:
    """V/V0 against p/E_i^a of one or more runs, with their events marked (``linear``: a linear V/V0 axis,
    as in the publication's figures, instead of a logarithmic one).

    ``runs``: dicts with ``label``, ``pressure``, ``volume_ratio`` (sequences) and ``events``.
    """
    fig, ax = plt.subplots(figsize=(7, 5))
    markers = {"bulging_onset": "^", "separation_onset": "v", "limit_point": "D", "stiffening_onset": "s",
               "half_escaped": "P", "nearly_escaped": "h", "escape_complete": "*", "termination": "x"}
    for run in runs:
        line, = ax.plot(run["pressure"], run["volume_ratio"], lw=1.8, label=run["label"])
        for e in run.get("events", []):
            ax.plot(e["pressure"], e["volume_ratio"], markers.get(e["name"], "o"), color=line.get_color(), ms=8,
                    mfc="none", mew=1.5)
    for name, marker in markers.items():
        ax.plot([], [], marker, color="k", mfc="none", label=name.replace("_", " "))
    ax.set_xlabel("internal pressure p / E_i^a")
    ax.set_ylabel("cavity volume V / V0")
    if not linear:
        ax.set_yscale("log")
    ax.set_title(title)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def snapshot_picture(reference: dict, current: dict, values: dict, title: str, path: Path,
                     vmax: float | None = None) -> None:
    """Both deformed shells coloured by a cell value, the undeformed outline faint, mirrored about the axis.

    ``reference``/``current``: body -> (cells, 8, 2) outlines; ``values``: body -> (cells,) colours.
    """
    import numpy as np
    from matplotlib import colors

    fig, ax = plt.subplots(figsize=(7, 7))
    all_values = np.concatenate([v for v in values.values() if v is not None and len(v)])
    norm = colors.Normalize(vmin=0.0, vmax=vmax if vmax is not None else max(all_values.max(), 1e-12))
    for body, polys in reference.items():
        if polys is None or not len(polys):
            continue
        for sign in (1, -1):
            mirrored = polys * np.array([sign, 1.0])
            ax.add_collection(PolyCollection(mirrored, facecolors="none", edgecolors="0.8", linewidths=0.3))
    collection = None
    for body, polys in current.items():
        if polys is None or not len(polys):
            continue
        for sign in (1, -1):
            mirrored = polys * np.array([sign, 1.0])
            collection = PolyCollection(mirrored, array=values[body], cmap="viridis", norm=norm,
                                        edgecolors="face", linewidths=0.2)
            ax.add_collection(collection)
    ax.autoscale()
    ax.set_aspect("equal")
    ax.set_xlabel("r / R_i")
    ax.set_ylabel("z / R_i")
    ax.set_title(title)
    if collection is not None:
        fig.colorbar(collection, ax=ax, label="max principal Kirchhoff stress tau_1 / E_i^a", shrink=0.8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
