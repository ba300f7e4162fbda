"""A run folder: its default name, what a run writes into it, and claiming it for one run (no DOLFINx
needed)."""

from __future__ import annotations

import fcntl
import hashlib
import json
import shutil
from pathlib import Path
from typing import IO

from .. import parameters as P
from ..errors import FolderError
from ..files import read_json_object
from .checkpoint import SAFE_ON_RESUME

#: where ``hatching run``, ``mesh`` and ``compare`` write without --out
RESULTS = Path("results")
#: hex digits of the SHA-1 in a default folder name
HASH_DIGITS = 8


def default_folder(params: P.Parameters, source: str) -> Path:
    """``results/NAME-<hash>`` for a run of ``params`` read from ``source`` (a preset's name or a TOML file):
    NAME the case's name (and the TOML file's stem after it when the two differ), the hash the first
    ``HASH_DIGITS`` hex digits of the SHA-1 of every parameter but those a resume may change
    (checkpoint.SAFE_ON_RESUME: the end criteria, the output and checkpoint cadence) and of the TOML file's
    name.  Two parameter sets never share a folder; a run continued to a later end keeps its own."""
    kept = {key: value for key, value in P.flat(params).items() if key not in SAFE_ON_RESUME}
    is_file = source not in P.preset_names()
    text = json.dumps({"parameters": kept, "file": Path(source).name if is_file else None}, sort_keys=True)
    digest = hashlib.sha1(text.encode()).hexdigest()[:HASH_DIGITS]
    stem = Path(source).stem if is_file else params.name
    name = params.name if stem == params.name else f"{params.name}-{stem}"
    return RESULTS / f"{name}-{digest}"

#: the single files a run writes into its folder, and everything it writes there (cleared by an overwrite)
SINGLE_FILES = ("history.csv", "summary.json", "config.toml", "pv.png", "movie.gif")
RUN_FILES = (*SINGLE_FILES, "checkpoint", "fields*.bp", "snapshot_*.png")


def claim(out: Path, overwrite: bool, resume: bool) -> IO:
    """Lock ``out`` (made if need be) for this process and return the lock file (close it when the run is
    over); FolderError for a folder another run is writing into, or that holds a run unless ``overwrite``
    (which clears it) or ``resume``, or for a file in the way."""
    make_folder(out)
    lock = open(out / ".lock", "w")
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        lock.close()
        raise FolderError(f"{out}: another run is writing into this folder") from None
    found = run_files(out)
    if found and not resume and not overwrite:
        lock.close()
        raise FolderError(f"{out} holds a run ({found[0].name}, ...)", remedy="used folder")
    in_the_way = [name for name in SINGLE_FILES if resume and (out / name).exists() and not (out / name).is_file()]
    if in_the_way:
        lock.close()
        raise FolderError(f"{out / in_the_way[0]} is not a file (a folder?): the resumed run rewrites it; "
                          "remove it first")
    for path in found if not resume else ():
        shutil.rmtree(path) if path.is_dir() else path.unlink()
    return lock


def make_folder(path: Path) -> None:
    """``path`` and its parents as folders; FolderError naming what is in the way."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise FolderError(f"{path}: a file of that name is in the way (valid: a folder, or a name not used "
                          "yet)", remedy="other folder") from None
    except OSError as exc:
        raise FolderError(f"{path}: cannot create the folder ({exc.strerror})", remedy="other folder") from None


def run_files(out: Path) -> list[Path]:
    """What of a run ``out`` holds (``RUN_FILES``)."""
    return [path for pattern in RUN_FILES for path in Path(out).glob(pattern)]


def holds_finished_run(out: Path) -> bool:
    """``out`` holds a run that ended at one of its end criteria or physical stops."""
    try:
        return read_json_object(Path(out) / "summary.json").get("status") == "finished"
    except (OSError, ValueError):
        return False


#: the failures that end a run's path where the model or its discretisation ends (docs/instability.md): what the
#: run computed before is its whole path, which a validation report reads like a finished run's
PATH_ENDS = ("element folded", "time step below dt_min", "stalled")


def holds_complete_run(out: Path) -> bool:
    """``out`` holds a run that went to its end: finished, or failed where its path ends (``PATH_ENDS``), not
    interrupted and not cut short by an output error or an unphysical state."""
    try:
        summary = read_json_object(Path(out) / "summary.json")
    except (OSError, ValueError):
        return False
    termination = summary.get("termination")
    return summary.get("status") == "finished" or (summary.get("status") == "failed" and isinstance(termination, str)
                                                   and termination.startswith(PATH_ENDS))


def holds_finished_run_of(out: Path, params: P.Parameters, complete: bool = False) -> bool:
    """``out`` holds a finished run (``complete``: or one failed where its path ends) that computed what these
    parameters do (it need not be run again)."""
    try:
        stored = P.load_stored(str(Path(out) / "config.toml"))
        done = holds_complete_run(out) if complete else holds_finished_run(out)
        return done and P.computes_the_same(stored, params)
    except (OSError, ValueError):
        return False
