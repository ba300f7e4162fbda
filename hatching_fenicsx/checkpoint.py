"""Checkpoints of a run: everything needed to continue it exactly, written atomically.

``DIR/checkpoint/rank<r>-of-<n>.npz`` holds each rank's local arrays of the
fields (unknown, committed displacement, velocity, acceleration, Kirchhoff
stress, stiffening flags); ``DIR/checkpoint/state.json`` (written last, so its
presence marks a complete checkpoint) holds the time loop, the step
controller, the scheme's counters and accumulators and the number of history
rows.  A resumed run needs the same number of MPI ranks (the mesh partition of
DOLFINx is deterministic for a given mesh and rank count).

On resume only these parameters may change: ``SAFE_ON_RESUME``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from . import parameters as P

SAFE_ON_RESUME = ("run.t_end", "run.p_end", "run.volume_end", "run.max_steps", "run.output_interval",
                  "run.checkpoint_steps", "run.checkpoint_minutes")


def folder(out_dir: Path) -> Path:
    return Path(out_dir) / "checkpoint"


def _rank_file(out_dir: Path, comm) -> Path:
    return folder(out_dir) / f"rank{comm.rank}-of-{comm.size}.npz"


def save(out_dir: Path, comm, state, meta: dict) -> None:
    """Write the fields of every rank, then the metadata (both by write-and-rename)."""
    path = folder(out_dir)
    if comm.rank == 0:
        path.mkdir(parents=True, exist_ok=True)
    comm.barrier()
    target = _rank_file(out_dir, comm)
    tmp = target.with_name(target.stem + ".tmp.npz")
    np.savez(tmp, *state.snapshot())
    os.replace(tmp, target)
    comm.barrier()
    if comm.rank == 0:
        tmp_json = path / "state.json.tmp"
        tmp_json.write_text(json.dumps({**meta, "ranks": comm.size}, indent=1))
        os.replace(tmp_json, path / "state.json")
    comm.barrier()


def load(out_dir: Path, comm, state) -> dict:
    """Restore the fields and return the metadata; clear errors when the checkpoint does not fit."""
    meta_path = folder(out_dir) / "state.json"
    if not meta_path.is_file():
        raise P.ParameterError(f"--resume {out_dir}: no checkpoint there ({meta_path} is missing)")
    meta = json.loads(meta_path.read_text())
    if meta["ranks"] != comm.size:
        raise P.ParameterError(f"--resume {out_dir}: the checkpoint was written on {meta['ranks']} MPI ranks, "
                               f"this run has {comm.size}: resume with mpiexec -n {meta['ranks']}")
    with np.load(_rank_file(out_dir, comm)) as data:
        state.restore([data[f"arr_{k}"] for k in range(len(data.files))])
    return meta


def check_resumable(stored: P.Parameters, requested: P.Parameters) -> None:
    """Refuse a resume whose parameters differ from the stored ones other than in ``SAFE_ON_RESUME``."""
    def flat(d, prefix=""):
        out = {}
        for k, v in d.items():
            if isinstance(v, dict) and k != "petsc":
                out.update(flat(v, f"{prefix}{k}."))
            else:
                out[f"{prefix}{k}"] = v
        return out

    old, new = flat(stored.to_dict()), flat(requested.to_dict())
    for key in sorted(set(old) | set(new)):
        if old.get(key) != new.get(key) and key not in SAFE_ON_RESUME:
            raise P.ParameterError(f"--resume: {key} changed from {old.get(key)!r} to {new.get(key)!r}; "
                                   f"only {', '.join(SAFE_ON_RESUME)} may change on resume")
