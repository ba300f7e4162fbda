"""Checkpoints of a run: everything needed to continue it exactly, written by every rank or by none, and
resumed only when whole.

``DIR/checkpoint/rank<r>-of-<n>.npz`` holds each rank's local arrays: the fields (``field<k>``: unknown,
committed displacement, velocity, acceleration, Kirchhoff stress, stiffening flags) and the scheme's own
(``TimeScheme.checkpoint_arrays``, e.g. the Jacobian's pattern); ``DIR/checkpoint/state.json`` (written
last, so its presence marks a complete checkpoint) holds the run's identity (``run_id``, its parameters as
TOML), the time loop, the step controller, the scheme's counters and accumulators, the leak valve's cycles
(mechanics/valve.py; null without a valve), the number of history
rows, the SHA-256 of every rank's file (``rank_files``) and, over all of that, its own (``sha256``, of the
record's canonical JSON).  A resume checks both: an edited or damaged state.json, a damaged rank file or
rank files of different checkpoints are refused in one line.

Writing is collective: every rank writes its file under a temporary name and fsyncs it; only once all have
succeeded are they renamed, and only once all are renamed does rank 0 write state.json.  A failure on any
rank is raised on every rank (:class:`CheckpointError`), none is left waiting.  Rank files renamed by some
ranks only (a crash or a failed rename between the two) do not match state.json's checksums: refused.

A resumed run needs the same number of MPI ranks (the mesh partition of DOLFINx is deterministic for a given
mesh and rank count).  It continues the checkpoint's own parameters (not the folder's config.toml, which a
user may have edited); only ``SAFE_ON_RESUME`` may change.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
from pathlib import Path
from typing import Callable

import numpy as np

from .. import parameters as P
from ..errors import InputFileError, UserError
from ..files import read_json_object, write_atomic

SAFE_ON_RESUME = ("run.t_end", "run.t_end_hours", "run.p_end", "run.volume_end", "run.max_steps", "run.output_interval",
                  "run.checkpoint_steps", "run.checkpoint_minutes")
#: the layout of state.json and the rank files this module writes (checkpoints without it are older; 3: the
#: clock's "landing", the leak valve's "valve")
FORMAT = 3


class CheckpointError(OSError):
    """The checkpoint could not be written; raised on every rank with the first failing rank's reason."""


def folder(out_dir: Path) -> Path:
    """The checkpoint folder of a run folder: ``out_dir/checkpoint``."""
    return Path(out_dir) / "checkpoint"


def _rank_file(out_dir: Path, comm) -> Path:
    return folder(out_dir) / f"rank{comm.rank}-of-{comm.size}.npz"


def _record_sha256(record: dict) -> str:
    """SHA-256 of the record's canonical JSON, its own ``sha256`` entry left out."""
    body = {k: v for k, v in record.items() if k != "sha256"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def identity(params: P.Parameters, run_id: str) -> dict:
    """What a checkpoint says about the run it belongs to: its id and parameters (TOML)."""
    return {"run_id": run_id, "parameters": P.to_toml(params)}


def _together(comm, action: Callable[[], None]) -> None:
    """Run ``action`` on this rank; CheckpointError on every rank if it raised OSError on any."""
    problem = None
    try:
        action()
    except OSError as exc:
        problem = str(exc)
    problems = [p for p in comm.allgather(problem) if p]
    if problems:
        raise CheckpointError(problems[0])


def save(out_dir: Path, comm, state, meta: dict, arrays: dict[str, np.ndarray] | None = None) -> None:
    """Write every rank's fields of ``state`` and ``arrays``, then the metadata ``meta`` (module docstring);
    collective: CheckpointError on every rank if any rank's part cannot be written."""
    path, target = folder(out_dir), _rank_file(out_dir, comm)
    tmp = target.with_name(target.stem + ".tmp.npz")
    buffer = io.BytesIO()
    np.savez(buffer, **{f"field{k}": a for k, a in enumerate(state.snapshot())}, **(arrays or {}))
    data = buffer.getvalue()

    def write() -> None:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())

    _together(comm, lambda: path.mkdir(parents=True, exist_ok=True) if comm.rank == 0 else None)
    try:
        _together(comm, write)
    except CheckpointError:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:  # what blocked the write (e.g. a folder of that name) stays
            pass
        raise
    _together(comm, lambda: os.replace(tmp, target))
    digests = comm.gather((target.name, hashlib.sha256(data).hexdigest()), root=0)

    def write_state() -> None:
        if comm.rank == 0:
            record = json.loads(json.dumps({**meta, "format": FORMAT, "ranks": comm.size,
                                            "rank_files": dict(digests)}))
            write_atomic(path / "state.json", json.dumps({**record, "sha256": _record_sha256(record)}, indent=1),
                         sync=True)

    _together(comm, write_state)


def read_meta(out_dir: Path) -> dict:
    """The checkpoint's metadata (state.json, checked against its SHA-256), or an InputFileError saying why the
    folder cannot be resumed."""
    meta_path = folder(out_dir) / "state.json"
    if not meta_path.is_file():
        raise InputFileError(f"{out_dir} cannot be resumed: no checkpoint there ({meta_path} is missing)")
    try:
        meta = read_json_object(meta_path)
    except (OSError, ValueError) as exc:
        raise InputFileError(f"{out_dir} cannot be resumed: the checkpoint {meta_path} is damaged ({exc})") from None
    if "format" not in meta and "sha256" not in meta:
        raise InputFileError(f"{out_dir} cannot be resumed: the checkpoint was written by an older version "
                             "(no checksum in state.json): run the case again")
    if meta.get("sha256") == _record_sha256(meta) and meta.get("format") != FORMAT:
        raise InputFileError(f"{out_dir} cannot be resumed: the checkpoint has format {meta.get('format')}, this "
                             f"version reads format {FORMAT}: run the case again")
    if meta.get("sha256") != _record_sha256(meta):
        raise InputFileError(f"{out_dir} cannot be resumed: the checkpoint {meta_path} does not match its "
                             "checksum (it was edited or is damaged)")
    return meta


def stored_parameters(out_dir: Path, meta: dict) -> P.Parameters:
    """The parameters the checkpointed run was computed with (``meta`` from :func:`read_meta`)."""
    return P.loads_stored(meta["parameters"], f"the checkpoint of {out_dir}")


def holds_checkpoint_of(out_dir: Path, params: P.Parameters) -> bool:
    """``out_dir`` holds a checkpoint of a run that computes what these parameters do (``run --resume`` continues
    it)."""
    try:
        meta = read_meta(out_dir)
        return P.computes_the_same(stored_parameters(out_dir, meta), params)
    except UserError:
        return False


def load(out_dir: Path, comm, state) -> tuple[dict, dict[str, np.ndarray]]:
    """Restore the fields of ``state``; returns the metadata and this rank's other arrays (``save``'s
    ``arrays``).  Clear errors when the checkpoint is not whole or does not fit, raised on every rank
    together, so that none waits for the others."""
    meta = read_meta(out_dir)
    if meta["ranks"] != comm.size:
        raise InputFileError(f"{out_dir} cannot be resumed here: the checkpoint was written on {meta['ranks']} MPI "
                             f"ranks, this run has {comm.size}: resume with mpiexec -n {meta['ranks']}",
                             collective=True)
    path = _rank_file(out_dir, comm)
    problem, arrays = None, {}
    try:
        data = path.read_bytes()
        if hashlib.sha256(data).hexdigest() != meta["rank_files"].get(path.name):
            raise ValueError("its SHA-256 is not the one state.json records (damaged, or of another checkpoint)")
        with np.load(io.BytesIO(data)) as npz:
            arrays = {k: npz[k] for k in npz.files}
        fields = sum(k.startswith("field") for k in arrays)
        state.restore([arrays.pop(f"field{k}") for k in range(fields)])
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:  # missing, truncated, other mesh
        problem = f"{path.name}: {exc}"
    problems = [p for p in comm.allgather(problem) if p]
    if problems:
        raise InputFileError(f"{out_dir} cannot be resumed: the checkpoint is damaged ({problems[0]})",
                             collective=True)
    return meta, arrays


def check_resumable(stored: P.Parameters, requested: P.Parameters) -> None:
    """Refuse a resume whose parameters differ from the stored ones other than in ``SAFE_ON_RESUME``."""
    changed = [d for d in P.differences(stored, requested) if d.partition(":")[0] not in SAFE_ON_RESUME]
    if changed:
        key, _, change = changed[0].partition(": ")
        raise P.ParameterError(f"{key} changed since the checkpoint ({change}); a resume may change only "
                               f"{', '.join(SAFE_ON_RESUME)}")
