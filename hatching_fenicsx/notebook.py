"""Pictures shown inline in a Jupyter notebook: the demos write each figure to a file and ``show`` it, which
displays it under the cell in a notebook (an IPython kernel) and does nothing in a script."""

from __future__ import annotations

import sys
from pathlib import Path


def in_notebook() -> bool:
    """Whether this process is an IPython kernel's (Jupyter's): IPython imported (a kernel has, a script has
    not) and its shell a kernel's."""
    ipython = sys.modules.get("IPython")
    shell = ipython.get_ipython() if ipython is not None else None
    return shell is not None and "IPKernelApp" in getattr(shell, "config", {})


def show(*pictures) -> None:
    """Display each picture file (PNG, GIF or SVG) that exists inline in a notebook; in a script, nothing (the
    files are the output)."""
    if not in_notebook():
        return
    from IPython.display import SVG, Image, display

    for path in map(Path, pictures):
        if path.is_file():
            display(SVG(filename=str(path)) if path.suffix.lower() == ".svg" else Image(filename=str(path)))
