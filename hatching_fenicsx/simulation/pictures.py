"""Pictures drawn with matplotlib (Agg: no display, no EGL needed)."""

from __future__ import annotations

import math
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
    ax.set_xlabel(AXIS_LABELS["R_i"][0])
    ax.set_ylabel(AXIS_LABELS["R_i"][1])
    ax.set_title(title)
    ax.legend(loc="center left", bbox_to_anchor=(0.02, 0.5))
    ax.axvline(0.0, color="0.5", lw=0.8, ls="--")
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)


#: markers of the events of events.py; an event of another name gets one of ``SPARE_MARKERS``
EVENT_MARKERS = {"bulging_onset": "^", "separation_onset": "v", "limit_point": "D", "stiffening_onset": "s",
                 "half_escaped": "P", "nearly_escaped": "h", "escape_complete": "*", "termination": "x"}
SPARE_MARKERS = ("o", "<", ">", "p", "8", "d", "H", "X")


def plain_log_ticks(low: float, high: float) -> list[float]:
    """Ticks for a logarithmic axis from ``low`` to ``high`` (> 0) that read as plain numbers: 1-2-5 or denser
    mantissas per decade, at least 5 of them; a range too narrow for that (V/V0 up to ~1.5) gets evenly
    spaced round numbers instead."""
    from matplotlib.ticker import MaxNLocator

    if not (high > low > 0):
        return []
    decades = range(math.floor(math.log10(low)), math.ceil(math.log10(high)) + 1)
    for mantissas in ((1,), (1, 2, 5), (1, 1.5, 2, 3, 5, 7), (1, 1.2, 1.5, 2, 2.5, 3, 4, 5, 6, 7, 8, 9)):
        ticks = [float(f"{m * 10.0 ** k:.12g}") for k in decades for m in mantissas if low <= m * 10.0 ** k <= high]
        if len(ticks) >= 5:
            return ticks
    return [float(f"{v:.12g}") for v in MaxNLocator(nbins=6, steps=[1, 2, 2.5, 5, 10]).tick_values(low, high)
            if low <= v <= high]


#: the axes of a p-V picture by its units: (x column, x label, y column, y label) of history.csv's columns
PV_AXES = {"normalised": ("pressure", "internal pressure p / E_i^a", "volume_ratio", "cavity volume V / V0"),
           "physical": ("pressure_kPa", "internal pressure p [kPa]", "cavity_volume_pL", "cavity volume V [pL]")}


def pv_picture(runs: list[dict], path: Path, title: str, linear: bool = False,
               hours_per_pressure: float | None = None, units: str = "normalised") -> dict:
    """V against p of one or more runs, with their events marked (``linear``: a linear V axis, as in the
    publication's figures, instead of a logarithmic one, whose ticks are plain numbers).

    ``units``: a key of ``PV_AXES``, "normalised" (p/E_i^a, V/V0) or "physical" (kPa, pL).  ``runs``: dicts with
    ``label``, that units' two columns (sequences) and ``events`` (dicts with the same keys); the legend names
    the runs and every event drawn (and no other).  ``hours_per_pressure``: hours per unit of the drawn p (t_i
    minutes / 60 / pdot, in kPa also / E_i^a in kPa), for a second x axis in hours on top (meaningful when the
    runs share their pressure rate).  Returns what it drew: ``legend`` (labels) and ``yticks`` (the V tick labels).
    """
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter

    x_key, x_label, y_key, y_label = PV_AXES[units]
    fig, ax = plt.subplots(figsize=(7, 5))
    markers = dict(EVENT_MARKERS)
    drawn: list[str] = []
    for run in runs:
        line, = ax.plot(run[x_key], run[y_key], lw=1.8, label=run["label"])
        for e in run.get("events", []):
            name = e["name"]
            if name not in markers:
                markers[name] = SPARE_MARKERS[(len(markers) - len(EVENT_MARKERS)) % len(SPARE_MARKERS)]
            if name not in drawn:
                drawn.append(name)
            ax.plot(e[x_key], e[y_key], markers[name], color=line.get_color(), ms=8, mfc="none", mew=1.5)
    for name in sorted(drawn, key=lambda n: list(markers).index(n)):
        ax.plot([], [], markers[name], color="k", mfc="none", label=name.replace("_", " "))
    ax.set_xlabel(x_label)
    ax.set_ylabel(y_label)
    if not linear:
        ax.set_yscale("log")
        low, high = ax.get_ylim()
        ax.set_ylim(low, high)
        ax.yaxis.set_major_locator(FixedLocator(plain_log_ticks(low, high)))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_minor_formatter(NullFormatter())
    if hours_per_pressure is not None and hours_per_pressure > 0:
        k = hours_per_pressure
        top = ax.secondary_xaxis("top", functions=(lambda p: p * k, lambda h: h / k))
        top.set_xlabel("time [h]")
    ax.set_title(title)
    ax.grid(alpha=0.3, which="both")
    legend = ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.canvas.draw()
    drew = {"legend": [t.get_text() for t in legend.get_texts()],
            "yticks": [t.get_text() for t in ax.get_yticklabels() if t.get_text()],
            "axes": (ax.get_xlabel(), ax.get_ylabel()), "hours_axis": hours_per_pressure is not None
            and hours_per_pressure > 0}
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return drew


#: the (r, z) axes' labels of a snapshot by the unit of its lengths
AXIS_LABELS = {"R_i": ("r / R_i", "z / R_i"), "um": ("r [µm]", "z [µm]")}
#: colour maps of the shells in snapshots (the body colours' hues; their pale first fifth left out)
SHELL_COLOURMAPS = {"blastocyst": "Oranges", "zona": "Blues"}
#: snapshots colour by (tau_1 / top of the range) ** SNAPSHOT_GAMMA: small stresses stay visible on a fixed range
SNAPSHOT_GAMMA = 0.5


def snapshot_picture(reference: dict, current: dict, values: dict, title: str, path: Path,
                     vmax: float | None = None, ranges: dict | None = None,
                     label: str = "tau_1 / E_i^a", lengths: str = "R_i") -> dict:
    """Both deformed shells coloured by a cell value, the undeformed outline faint, mirrored about the axis.

    ``reference``/``current``: body -> (cells, 8, 2) outlines in the unit ``lengths`` (a key of
    ``AXIS_LABELS``: "R_i" or "um"); ``values``: body -> (cells,) colours, in the unit ``label`` names.
    Each shell has its own colour map and colour bar: ``ranges`` body -> (low, high) (fixed across a run's
    frames by ``SnapshotRenderer``); a shell not in it gets 0 .. ``vmax``, or 0 .. its max in this frame.
    The scale is a power law (``SNAPSHOT_GAMMA``); values beyond the range take its end colours (the colour
    bar then has an arrow).  Returns the range used per shell.
    """
    import numpy as np
    from matplotlib import colormaps, colors
    from matplotlib.ticker import MaxNLocator

    fig, ax = plt.subplots(figsize=(8.5, 7))
    for body, polys in reference.items():
        if polys is None or not len(polys):
            continue
        for sign in (1, -1):
            mirrored = polys * np.array([sign, 1.0])
            ax.add_collection(PolyCollection(mirrored, facecolors="none", edgecolors="0.8", linewidths=0.3))
    used, bars = {}, []
    for body, polys in current.items():
        if polys is None or not len(polys):
            continue
        v = np.asarray(values[body], dtype=float)
        if ranges is not None and body in ranges:
            low, high = ranges[body]
        else:
            low, high = 0.0, vmax if vmax is not None else max(float(v.max()) if v.size else 0.0, 1e-12)
        used[body] = (float(low), float(high))
        norm = colors.PowerNorm(SNAPSHOT_GAMMA, vmin=low, vmax=high, clip=True)
        base = colormaps[SHELL_COLOURMAPS.get(body, "viridis")]
        cmap = colors.LinearSegmentedColormap.from_list(body, base(np.linspace(0.2, 1.0, 256)))
        collection = None
        for sign in (1, -1):
            mirrored = polys * np.array([sign, 1.0])
            collection = PolyCollection(mirrored, array=v, cmap=cmap, norm=norm, edgecolors="face", linewidths=0.2)
            ax.add_collection(collection)
        over, under = bool(v.size and v.max() > high), bool(v.size and v.min() < low)
        extend = {(True, True): "both", (True, False): "max", (False, True): "min"}.get((over, under), "neither")
        bars.append((collection, f"{body}: {label}", extend, (low, high)))
    for collection, text, extend, (low, high) in reversed(bars):  # each bar next to the axes: the first nearest
        bar = fig.colorbar(collection, ax=ax, label=text, shrink=0.7, pad=0.02, extend=extend)
        bar.set_ticks([t for t in MaxNLocator(nbins=7).tick_values(low, high) if low <= t <= high])  # none beyond
    ax.autoscale()
    ax.set_aspect("equal")
    ax.set_anchor("E")  # a tall picture (an escaped blastocyst) next to its colour bars, not centred
    ax.set_xlabel(AXIS_LABELS[lengths][0])
    ax.set_ylabel(AXIS_LABELS[lengths][1])
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return used


def write_gif(frames: list[Path], path: Path, seconds_per_frame: float) -> Path:
    """An animated GIF of the pictures ``frames`` (Pillow, which matplotlib brings), each resized to the first's
    size, ``seconds_per_frame`` each, looping."""
    from PIL import Image

    images = [Image.open(f).convert("RGB") for f in frames]
    size = images[0].size
    images = [im if im.size == size else im.resize(size) for im in images]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 * seconds_per_frame), loop=0)
    return Path(path)
