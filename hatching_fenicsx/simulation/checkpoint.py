"""Checkpoints of a run: everything needed to continue it exactly, written atomically.

``DIR/checkpoint/rank<r>-of-<n>.npz`` holds each rank's local arrays of the
fields (unknown, committed displacement, velocity, acceleration, Kirchhoff
stress, stiffening flags); ``DIR/checkpoint/state.json`` (written last, so its
presence marks a complete checkpoint) holds the run's identity (``run_id``,
its parameters as TOML and their SHA-256), the time loop, the step
controller, the scheme's counters and accumulators and the number of history
rows.  A resumed run needs the same number of MPI ranks (the mesh partition of
DOLFINx is deterministic for a given mesh and rank count).

A resume continues the checkpoint's own parameters (not the folder's
config.toml, which a user may have edited); only ``SAFE_ON_RESUME`` may change.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from pathlib import Path

import numpy as np

from .. import parameters as P
from ..files import read_json_object, write_atomic

SAFE_ON_RESUME = ("run.t_end", "run.p_end", "run.volume_end", "run.max_steps", "run.output_interval",
                  "run.checkpoint_steps", "run.checkpoint_minutes")


def folder(out_dir: Path) -> Path:
    """The checkpoint folder of a run folder: ``out_dir/checkpoint``."""
    return Path(out_dir) / "checkpoint"


def _rank_file(out_dir: Path, comm) -> Path:
    return folder(out_dir) / f"rank{comm.rank}-of-{comm.size}.npz"


def identity(params: P.Parameters, run_id: str) -> dict:
    """What a checkpoint says about the run it belongs to: its id, parameters (TOML) and their SHA-256."""
    text = P.to_toml(params)
    return {"run_id": run_id, "parameters": text, "parameters_sha256": hashlib.sha256(text.encode()).hexdigest()}


def save(out_dir: Path, comm, state, meta: dict) -> None:
    """Write the fields of every rank, then the metadata (both by write, fsync and rename)."""
    path = folder(out_dir)
    if comm.rank == 0:
        path.mkdir(parents=True, exist_ok=True)
    comm.barrier()
    target = _rank_file(out_dir, comm)
    tmp = target.with_name(target.stem + ".tmp.npz")
    np.savez(tmp, *state.snapshot())
    with open(tmp, "rb+") as f:
        os.fsync(f.fileno())
    os.replace(tmp, target)
    comm.barrier()
    if comm.rank == 0:
        write_atomic(path / "state.json", json.dumps({**meta, "ranks": comm.size}, indent=1), sync=True)
    comm.barrier()


def read_meta(out_dir: Path) -> dict:
    """The checkpoint's metadata (state.json), or a ParameterError saying why the folder cannot be resumed."""
    meta_path = folder(out_dir) / "state.json"
    if not meta_path.is_file():
        raise P.ParameterError(f"--resume {out_dir}: no checkpoint there ({meta_path} is missing)")
    try:
        meta = read_json_object(meta_path)
        meta["loop"], meta["ranks"], meta["history_rows"]  # noqa: B018  (the keys a resume needs)
    except (OSError, ValueError, KeyError) as exc:
        raise P.ParameterError(f"--resume {out_dir}: the checkpoint {meta_path} is damaged ({exc})") from None
    if "parameters" not in meta:
        raise P.ParameterError(f"--resume {out_dir}: the checkpoint was written by an older version "
                               "(no parameters in state.json): run the case again")
    if not isinstance(meta["parameters"], str):
        raise P.ParameterError(f"--resume {out_dir}: the checkpoint {meta_path} is damaged (its parameters are "
                               f"{type(meta['parameters']).__name__}, not TOML text)")
    return meta


def stored_parameters(out_dir: Path, meta: dict) -> P.Parameters:
    """The parameters the checkpointed run was computed with (checked against their SHA-256)."""
    text = meta["parameters"]
    if hashlib.sha256(text.encode()).hexdigest() != meta.get("parameters_sha256"):
        raise P.ParameterError(f"--resume {out_dir}: the parameters in {folder(out_dir) / 'state.json'} do not "
                               "match their checksum (the checkpoint was edited or is damaged)")
    return P.loads_stored(text, f"the checkpoint of {out_dir}")


def holds_checkpoint_of(out_dir: Path, params: P.Parameters) -> bool:
    """``out_dir`` holds a checkpoint of a run that computes what these parameters do (``run --resume`` continues
    it)."""
    try:
        meta = read_meta(out_dir)
        return P.computes_the_same(stored_parameters(out_dir, meta), params)
    except P.ParameterError:
        return False


def load(out_dir: Path, comm, state) -> dict:
    """Restore the fields and return the metadata; clear errors when the checkpoint does not fit.
    Every rank raises the same error (decided together), so that none waits for the others."""
    meta = read_meta(out_dir)
    if meta["ranks"] != comm.size:
        raise P.CollectiveParameterError(f"--resume {out_dir}: the checkpoint was written on {meta['ranks']} MPI "
                                         f"ranks, this run has {comm.size}: resume with mpiexec -n {meta['ranks']}")
    problem = None
    try:
        with np.load(_rank_file(out_dir, comm)) as data:
            state.restore([data[f"arr_{k}"] for k in range(len(data.files))])
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:  # missing, truncated, other mesh
        problem = f"{_rank_file(out_dir, comm).name}: {exc}"
    problems = [p for p in comm.allgather(problem) if p]
    if problems:
        raise P.CollectiveParameterError(f"--resume {out_dir}: the checkpoint is damaged ({problems[0]})")
    return meta


def check_resumable(stored: P.Parameters, requested: P.Parameters) -> None:
    """Refuse a resume whose parameters differ from the stored ones other than in ``SAFE_ON_RESUME``."""
    changed = [d for d in P.differences(stored, requested) if d.partition(":")[0] not in SAFE_ON_RESUME]
    if changed:
        key, _, change = changed[0].partition(": ")
        raise P.ParameterError(f"--resume: {key} changed ({change}); only {', '.join(SAFE_ON_RESUME)} may change "
                               "on resume")
