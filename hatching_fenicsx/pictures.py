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
