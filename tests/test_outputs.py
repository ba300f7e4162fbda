"""Run outputs users open: events, p-V pictures, snapshots, the plot command."""

import json

import dolfinx.fem as fem
import dolfinx.mesh
import numpy as np
import pytest
import ufl
from conftest import shared_dir
from mpi4py import MPI

from hatching_fenicsx import cli, output
from hatching_fenicsx import mesh as M
from hatching_fenicsx import parameters as P
from hatching_fenicsx.events import detect
from hatching_fenicsx.geometry.two_shells import CELL_TAGS
from hatching_fenicsx.observables import in_plane_principal
from hatching_fenicsx.runner import run
from hatching_fenicsx.state import MechanicsState


def row(step, p, V, contact, escaped, stiff=0.0, zona_contact=1.0):
    return {"step": step, "time": float(step), "hours": step / 3, "pressure": p, "volume_ratio": V,
            "contact_fraction": contact, "zona_contact_fraction": zona_contact, "escaped_fraction": escaped,
            "stiffened_fraction": stiff}


def test_events_follow_their_definitions():
    """Bulging does not count as separation (the blastocyst's contact falls, the zona's stays full); the zona's
    contact falling below 95 % of its maximum does."""
    history = [row(0, 0.0, 1.0, 0.5, 0.0), row(1, 0.1, 1.1, 0.9, 0.0), row(2, 0.2, 1.2, 0.9, 0.02),
               row(3, 0.3, 1.3, 0.8, 0.1), row(4, 0.3005, 2.0, 0.4, 0.5, 0.1, zona_contact=0.9),
               row(5, 0.301, 4.0, 0.0, 0.95, 0.2, zona_contact=0.0)]
    events = {e["name"]: e["step"] for e in detect(history)}
    assert events == {"bulging_onset": 2, "separation_onset": 4, "limit_point": 4, "stiffening_onset": 4,
                      "half_escaped": 4, "nearly_escaped": 5, "escape_complete": 5, "termination": 5}


def test_run_writes_pictures_and_events(tmp_path):
    argv = ["run", "case1", "--set", "mesh.n_meridian=24", "--set", "mesh.n_thickness=2", "--until-volume", "1.3",
            "--snapshots", "1.1", "1.2", "--out", str(tmp_path)]
    assert cli.main(argv) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    names = [e["name"] for e in summary["events"]]
    assert names[-1] == "termination"
    assert summary["events"][-1]["volume_ratio"] == pytest.approx(1.3, rel=1e-4)  # the run lands on --until-volume
    drawn = summary["snapshots"]
    assert [s["volume_ratio"] >= v for s, v in zip(drawn, (1.1, 1.2))] == [True, True]
    assert [s["file"][:13] for s in drawn] == ["snapshot_000_", "snapshot_001_"]
    assert f"V{drawn[0]['volume_ratio']:.3g}" in drawn[0]["file"]
    for name in ("pv.png", *(s["file"] for s in drawn)):
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"
    picture = tmp_path / "overlay.png"
    assert cli.main(["plot", str(tmp_path), str(tmp_path), "--out", str(picture)]) == 0
    assert picture.read_bytes()[:4] == b"\x89PNG"


def test_plot_refuses_a_folder_without_history(tmp_path, capsys):
    assert cli.main(["plot", str(tmp_path)]) == cli.EXIT_BAD_INPUT
    assert "no history.csv" in capsys.readouterr().err


def test_pressure_snapshots_are_hit_exactly_and_make_a_movie(tmp_path):
    from PIL import Image

    from hatching_fenicsx.history import read_history

    argv = ["run", "case2", "--set", "mesh.n_meridian=16", "--set", "mesh.n_thickness=1", "--until-pressure", "0.004",
            "--snapshot-pressures", "0.0015", "0.003", "--snapshots", "1.07", "--movie", "--out", str(tmp_path)]
    assert cli.main(argv) == 0
    pressures = list(read_history(tmp_path / "history.csv")["pressure"])
    for p in (0.0015, 0.003):
        assert min(abs(q - p) for q in pressures) < 1e-12  # the stepper landed on the requested pressure
    assert len(list(tmp_path.glob("snapshot_*.png"))) == 3
    assert Image.open(tmp_path / "movie.gif").n_frames == 3


def stress_point_field(state, f):
    """f(x) (UFL) at the stress points of ``state``, and its Q2 interpolant (numpy f) for comparison."""
    msh = state.shell_mesh.mesh
    source = fem.Function(state.Q_scalar)
    source.interpolate(fem.Expression(f(ufl.SpatialCoordinate(msh)), state.Q_scalar.element.interpolation_points))
    exact = fem.Function(fem.functionspace(msh, ("Lagrange", 2)))
    exact.interpolate(f)
    return source, exact


def projected(state, source, exact):
    """The projection of ``source`` onto the space of ``exact``, as an array of its nodal values."""
    target = fem.Function(exact.function_space)
    projection = output.StressPointProjection(state.shell_mesh, source, target, state.params.numerics.stress_points)
    projection()
    projection.destroy()
    return target.x.array


@pytest.mark.mpi
def test_projection_reproduces_bilinear_fields_on_straight_cells():
    """On rectangles f phi (f bilinear, phi in Q2) is of degree 3 per direction: the 2 x 2 stress-point rule
    integrates the right side exactly, the mass rule the matrix, so the projection returns f (cells touch r = 0)."""
    msh = dolfinx.mesh.create_rectangle(MPI.COMM_WORLD, [[0.0, -1.0], [1.5, 1.0]], [5, 4],
                                        dolfinx.mesh.CellType.quadrilateral)
    cells = np.arange(msh.topology.index_map(2).size_local, dtype=np.int32)
    tags = dolfinx.mesh.meshtags(msh, 2, cells, np.full_like(cells, CELL_TAGS["blastocyst"]))
    no_facets = dolfinx.mesh.meshtags(msh, 1, np.zeros(0, np.int32), np.zeros(0, np.int32))
    state = MechanicsState(M.ShellMesh(msh, tags, no_facets, 0, 0.0), P.load("case1"))
    source, exact = stress_point_field(state, lambda x: 1.0 + 2.0 * x[0] - 3.0 * x[1] + 0.5 * x[0] * x[1])
    assert np.abs(projected(state, source, exact) - exact.x.array).max() < 1e-12


@pytest.mark.mpi
def test_projection_converges_on_the_shell_mesh(coarse):
    """Cells with one curved side: the 2 x 2 right side is no longer exact, the nodal error is of first order
    (4.7 % and 2.4 % of max |f| on these meshes)."""
    errors = []
    for n_meridian, n_thickness in ((16, 2), (32, 4)):
        params = coarse("case1", n_meridian=n_meridian, n_thickness=n_thickness)
        state = MechanicsState(M.create(params), params)
        source, exact = stress_point_field(state, lambda x: 1.0 + x[0] ** 2 - x[0] * x[1] + 0.5 * x[1])
        errors.append(np.abs(projected(state, source, exact) - exact.x.array).max() / np.abs(exact.x.array).max())
    assert errors[0] < 0.08 and errors[1] < 0.6 * errors[0], errors


@pytest.mark.mpi
def test_written_tau1_agrees_with_the_stress_points(coarse, tmp_path, monkeypatch):
    """tau1 written to fields.bp against history.csv's tau1_max and the stress-point values it projects.

    Its nodal max exceeds tau1_max (1.16-1.35 on this mesh, less on finer ones): the peak is at the zona's
    inner rim corner, beyond the outermost stress points; the L2 fit undershoots a little next to it."""
    written = {}
    write = output._FieldOutput.write

    def recording_write(self, time):
        write(self, time)
        s, comm = self.state, MPI.COMM_WORLD
        msh = s.shell_mesh.mesh
        cells = np.arange(msh.topology.index_map(2).size_local, dtype=np.int32)
        points = s.Q_scalar.element.interpolation_points
        at_points = fem.Expression(self.tau1, points).eval(msh, cells).reshape(len(cells), -1)
        tau = s.tau_n.x.array.reshape(-1, points.shape[0], 4)[cells]
        deviation = at_points - in_plane_principal(tau).max(axis=-1)
        rms = np.sqrt(comm.allreduce(float((deviation**2).sum()), MPI.SUM) / comm.allreduce(deviation.size, MPI.SUM))
        nodal = self.tau1.x.array
        written[time] = (comm.allreduce(nodal.min(), MPI.MIN), comm.allreduce(nodal.max(), MPI.MAX), rms)

    monkeypatch.setattr(output._FieldOutput, "write", recording_write)
    result = run(coarse("case1", "run.t_end=20"), shared_dir(tmp_path), progress=False)
    tau1_max = {row["time"]: row["tau1_max"] for row in result.history}
    assert len(written) > 5
    for time, (low, high, rms) in written.items():
        reference = tau1_max[time]
        if time > 0:
            assert 0.9 * reference < high < 1.5 * reference, (time, high, reference)
            assert low > -0.2 * reference and rms < 0.1 * reference, (time, low, rms, reference)
