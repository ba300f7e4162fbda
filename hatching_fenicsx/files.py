"""Files written whole or not at all: under a temporary name, optionally fsynced, then renamed; a JSON
object read back whatever the file holds.

Needs neither DOLFINx nor MPI (the studies that only write reports import it).
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path


def write_atomic(path: Path, data: str | bytes, sync: bool = False) -> None:
    """Write ``data`` (text as UTF-8) to ``path`` by write-and-rename, so that a reader never sees half a
    file; ``sync``: fsync before the rename as well, so that a power loss keeps the old or the new file.
    On an OSError (e.g. a full disk) the temporary file is removed and the error names ``path``."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data.encode() if isinstance(data, str) else data)
            if sync:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:  # e.g. a full disk: no half-written .tmp left behind; the error names the file
        if not tmp.is_dir():
            tmp.unlink(missing_ok=True)
        raise OSError(exc.errno, exc.strerror, exc.filename or str(path)) from None


def free_space(path: Path) -> int:
    """Free bytes on the disk of ``path`` (of its nearest existing parent if it does not exist, e.g. removed)."""
    path = Path(path).absolute()
    return shutil.disk_usage(next(p for p in (path, *path.parents) if p.exists())).free


def read_json_object(path: Path) -> dict:
    """The JSON object (``{...}``) in ``path``; ValueError naming the file if it holds anything else (not
    JSON, not UTF-8, nested too deeply, a list, a number ...); OSError if it cannot be read."""
    try:
        data = json.loads(Path(path).read_bytes())
    except RecursionError:
        raise ValueError(f"{path}: nested too deeply to be read") from None
    except ValueError as exc:  # json.JSONDecodeError, UnicodeDecodeError
        raise ValueError(f"{path}: not JSON ({exc})") from None
    if not isinstance(data, dict):
        kind = "null" if data is None else "a boolean" if isinstance(data, bool) else \
            "a number" if isinstance(data, (int, float)) else "a string" if isinstance(data, str) else "an array"
        raise ValueError(f"{path}: holds {kind}, not a JSON object {{...}}")
    return data
