"""A run folder read back, for notebooks and ``hatching render``: ``results.open(RUN)``.

The history (columns as NumPy arrays), summary.json and its events, the snapshot pictures, and the fields
of fields.bp at a written state on the reference mesh (points, cells, arrays).  Needs neither DOLFINx nor
MPI; the fields need ADIOS2's Python bindings (``pip install 'hatching-fenicsx[view]'``), ``Run.frame()``
needs pandas.  Units are the run's: time t_i, lengths R_i, stresses E_i^a (docs/model.md §5);
``Run.params.units`` gives hours, kPa and µm (``parameters.hours``).

A resumed run writes the states after each resume to fields_from_step<N>.bp: every file is read, and a
state of an earlier file from a time a later file starts at is left out (the later file has it again).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree

import numpy as np

from . import parameters as P
from .errors import InputFileError
from .simulation.field_names import BODY_IDS
from .simulation.history import first_crossing, read_history

log = logging.getLogger(__name__)

#: the derived array ``Run.fields`` adds: tau_1 over the current Young's modulus of the node's shell,
#: E_a + stiffened (E_b - E_a) [-]; the run stops where it reaches ``numerics.tau1_limit``
TAU1_RATIO = "tau1_ratio"
#: a requested time this far (relative to the run's last written time) beyond the written states is refused
TIME_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Fields:
    """The fields of one written state on the reference meridian half-plane r >= 0.

    ``time`` [t_i]; ``points`` (n, 2): reference (r, z) [R_i]; ``cells`` (cells, 9): point indices of the
    9-node Lagrange quadrilaterals in VTK's node order (VTK_LAGRANGE_QUADRILATERAL); ``arrays``: name ->
    (n,) values at the points, ``displacement`` (n, 2) (u_r, u_z) [R_i] (names and units: docs/paraview.md),
    and ``tau1_ratio`` (``TAU1_RATIO``)."""

    time: float
    points: np.ndarray
    cells: np.ndarray
    arrays: dict

    @property
    def current_points(self) -> np.ndarray:
        """(n, 2) current (r, z) [R_i]: the reference points moved by the displacement."""
        return self.points + self.arrays["displacement"]


def open(run) -> Run:  # noqa: A001  (results.open reads as the builtin would, for a run folder)
    """The run folder ``run`` read back (:class:`Run`); ParameterError, one line, if it holds no run."""
    return Run(Path(run))


class Run:
    """A run folder: ``history`` (column -> array, history.csv), ``summary`` (summary.json; {} while the run
    has not finished), ``events``, ``snapshots`` (paths of snapshot_XXX.png), ``params`` (config.toml)."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise InputFileError(f"{self.folder}: no such run folder")
        for name in ("history.csv", "config.toml"):
            if not (self.folder / name).is_file():
                raise InputFileError(f"{self.folder} has no {name}: not a run folder")
        try:
            self.history = read_history(self.folder / "history.csv")
        except (ValueError, KeyError) as exc:
            raise InputFileError(f"{self.folder}/history.csv cannot be read as a run's history ({exc})") from None
        self.params = P.load_stored(str(self.folder / "config.toml"))
        summary = self.folder / "summary.json"
        self.summary = json.loads(summary.read_text()) if summary.is_file() else {}
        self.events = self.summary.get("events", [])
        self.snapshots = sorted(self.folder.glob("snapshot_*.png"))
        self._files = None

    def __repr__(self) -> str:
        return f"<hatching run {self.folder}: {len(self.history['time'])} rows>"

    def frame(self):
        """The history as a pandas DataFrame (pandas must be installed)."""
        import pandas

        return pandas.DataFrame(self.history)

    def hours(self, time: float) -> float:
        """Time [t_i] of this run in hours (its ``units``)."""
        return P.hours(time, self.params.units)

    def at(self, time: float) -> dict:
        """The history's columns at ``time`` [t_i], interpolated linearly between rows."""
        return {k: float(np.interp(time, self.history["time"], v)) for k, v in self.history.items()}

    # -- fields.bp --------------------------------------------------------------------------------------

    def _field_files(self) -> list[_FieldFile]:
        """fields.bp and fields_from_step<N>.bp in order, each with the times it is read for."""
        if self._files is None:
            paths = [self.folder / "fields.bp", *sorted(self.folder.glob("fields_from_step*.bp"),
                                                        key=lambda p: int(p.stem.removeprefix("fields_from_step")))]
            paths = [p for p in paths if p.is_dir()]
            if not paths:
                raise InputFileError(f"{self.folder} has no fields.bp (the run wrote no fields yet)")
            files = [_FieldFile(p) for p in paths]
            for earlier, later in zip(files, files[1:]):
                earlier.keep = earlier.times < later.times[0] if len(later.times) else earlier.keep
            self._files = [f for f in files if f.keep.any()]
        return self._files

    @property
    def field_times(self) -> np.ndarray:
        """The times [t_i] of the written states, increasing."""
        return np.concatenate([f.times[f.keep] for f in self._field_files()])

    def field_time(self, time: float | None = None, volume: float | None = None) -> float:
        """The written state's time [t_i] nearest to ``time`` [t_i], or to where V/V0 first reaches ``volume``
        (the history, interpolated), or the last (both None); ParameterError for one outside the run."""
        times = self.field_times
        if volume is not None:
            time = first_crossing(self.history["volume_ratio"], self.history["time"], volume)
            if not np.isfinite(time):
                top = np.nanmax(self.history["volume_ratio"])
                raise P.ParameterError(f"V/V0 = {volume:g} is not reached in {self.folder} "
                                       f"(V/V0 from 1 to {top:.4g})")
        if time is None:
            return float(times[-1])
        slack = TIME_TOLERANCE * max(1.0, abs(times[-1]))
        if not times[0] - slack <= time <= times[-1] + slack:
            raise P.ParameterError(f"time {time:g} t_i is outside the fields written in {self.folder}: "
                                   f"{times[0]:g} to {times[-1]:g} t_i ({self.hours(times[0]):.2f} to "
                                   f"{self.hours(times[-1]):.2f} h)")
        nearest = float(times[np.abs(times - time).argmin()])
        if nearest != time:
            log.info("fields at t = %g t_i: the written state nearest to t = %g t_i", nearest, time)
        return nearest

    def _locate(self, time: float) -> tuple[_FieldFile, int]:
        """The file and step that hold the written state at exactly ``time`` [t_i]."""
        for f in reversed(self._field_files()):
            steps = np.flatnonzero(f.keep & (f.times == time))
            if len(steps):
                return f, int(steps[0])
        raise P.ParameterError(f"no fields written at t = {time:g} t_i in {self.folder}")

    def fields(self, time: float | None = None, volume: float | None = None) -> Fields:
        """Every array of the written state that :meth:`field_time` picks, with ``tau1_ratio``."""
        file, step = self._locate(self.field_time(time, volume))
        arrays = file.read(file.names, step)
        arrays[TAU1_RATIO] = self._tau1_ratio(arrays)
        return Fields(float(file.times[step]), file.points, file.cells, arrays)

    def field_series(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """``name`` at every written state: times [t_i] and values (states, n) (displacement: (states, n, 2))."""
        values = []
        for f in self._field_files():
            for step in np.flatnonzero(f.keep):
                if name == TAU1_RATIO:
                    values.append(self._tau1_ratio(f.read(("tau1", "body", "stiffened"), step)))
                else:
                    values.append(f.read([name], step)[name])
        return self.field_times, np.array(values)

    def field_names(self) -> list[str]:
        """The arrays of fields.bp, and ``tau1_ratio``."""
        return [*self._field_files()[0].names, TAU1_RATIO]

    def _tau1_ratio(self, arrays: dict) -> np.ndarray:
        """tau_1 over E_a + stiffened (E_b - E_a) of each node's shell [-]."""
        zona = np.isclose(arrays["body"], BODY_IDS["zona"])
        modulus = np.empty_like(arrays["tau1"])
        for body, where in (("blastocyst", ~zona), ("zona", zona)):
            shell = getattr(self.params, body)
            modulus[where] = shell.E_a + arrays["stiffened"][where] * (shell.E_b - shell.E_a)
        return arrays["tau1"] / modulus


class _FieldFile:
    """One VTX file (ADIOS2 BP, dolfinx.io.VTXWriter, the mesh written at its first state): its times, its
    mesh with the nodes of every writing rank merged by their input index (``vtkOriginalPointIds``), and its
    point arrays by step."""

    #: the point arrays of a VTX file (its vtk.xml attribute) that are no field
    MESH_ARRAYS = ("vtkOriginalPointIds", "vtkGhostType")

    def __init__(self, path: Path):
        self.path = path
        try:
            with self._open() as reader:
                available = reader.available_variables()
                steps = int(available["step"]["AvailableStepsCount"])
                self.times = np.atleast_1d(np.asarray(reader.read("step", step_selection=[0, steps]), float))
                point_data = ElementTree.fromstring(reader.read_attribute_string("vtk.xml")).find(".//PointData")
                self.names = [a.get("Name") for a in point_data.iter("DataArray")
                              if a.get("Name") in available and a.get("Name") not in self.MESH_ARRAYS]
                blocks = range(len(reader.all_blocks_info("geometry")[0]))
                ids = [_block(reader, "vtkOriginalPointIds", b, 0).ravel() for b in blocks]
                geometry = [_block(reader, "geometry", b, 0)[:, :2] for b in blocks]
                cells = [_block(reader, "connectivity", b, 0)[:, 1:].astype(np.int64) for b in blocks]
        except (KeyError, ValueError, RuntimeError, IndexError, AttributeError, ElementTree.ParseError) as exc:
            raise InputFileError(f"{path} cannot be read as a VTX fields file ({exc})") from None
        unique, inverse = np.unique(np.concatenate(ids), return_inverse=True)
        starts = np.cumsum([0, *(len(i) for i in ids)])
        self._index = [inverse[a:b] for a, b in zip(starts, starts[1:])]  #: each block's points in the merged mesh
        self.points = np.empty((len(unique), 2))
        for index, x in zip(self._index, geometry):
            self.points[index] = x
        merged = np.concatenate([index[c] for index, c in zip(self._index, cells)])
        _, first = np.unique(merged, axis=0, return_index=True)  # a cell written by two ranks, once
        self.cells = merged[np.sort(first)]
        self.keep = np.ones(len(self.times), dtype=bool)  #: the steps not written again by a later file

    def _open(self):
        return _adios2().FileReader(str(self.path))

    def read(self, names, step: int) -> dict[str, np.ndarray]:
        """The point arrays ``names`` at ``step``: (n,) each, or (n, 2) for a vector (its in-plane components)."""
        out = {}
        with self._open() as reader:
            for name in names:
                values = np.empty((len(self.points), 3))
                for b, index in enumerate(self._index):
                    block = _block(reader, name, b, step).reshape(len(index), -1)
                    values[index, :block.shape[1]] = block
                out[name] = values[:, 0].copy() if block.shape[1] == 1 else values[:, :2].copy()
        return out


def _adios2():
    """ADIOS2's Python bindings, loaded after DOLFINx if DOLFINx is installed.  The DOLFINx wheel has its own
    ADIOS2 libraries under the same names (libadios2_core.so.2.12, ...) and the one loaded first serves both:
    DOLFINx's (built with HDF5 and MPI) serves the bindings, while the bindings' would not serve DOLFINx."""
    try:
        import dolfinx  # noqa: F401
    except ImportError:
        pass
    import adios2

    return adios2


def _block(reader, name: str, block: int, step: int) -> np.ndarray:
    """Block ``block`` (one writing rank's part) of the array ``name`` at ``step``."""
    return np.asarray(reader.read(name, block_id=block, step_selection=[step, 1]))
