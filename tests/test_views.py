"""A run folder read back (results.open) and drawn in 3-D (hatching render), on one coarse case 4 run."""

import json
from importlib.util import find_spec

import numpy as np
import pytest

from hatching_fenicsx import cli, errors, results
from hatching_fenicsx import parameters as P

from conftest import without_solver

#: the fields reader's ADIOS2 bindings, not imported here: they must load after DOLFINx (results._adios2)
needs_adios2 = pytest.mark.skipif(find_spec("adios2") is None, reason="needs adios2 (the extra 'view')")


@pytest.fixture(scope="module")
def case4(tmp_path_factory):
    """Case 4 on a coarse mesh to V/V0 = 1.6, with a snapshot at 1.3 (fields.bp, summary.json, history.csv)."""
    out = tmp_path_factory.mktemp("case4")
    argv = ["run", "case4", "--set", "mesh.n_meridian=23", "--set", "mesh.n_thickness=2", "--until-volume", "1.6",
            "--snapshots", "1.3", "--out", str(out), "-q"]
    assert cli.main(argv) == 0
    return out


@needs_adios2
def test_results_reader_gives_history_summary_and_fields(case4):
    run = results.open(case4)
    summary = json.loads((case4 / "summary.json").read_text())
    for key in ("time", "hours", "pressure", "volume_ratio", "tau1_max"):
        assert run.history[key][-1] == summary["final"][key], key  # history.csv keeps floats exactly (repr)
    assert run.summary == summary and run.events == summary["events"]
    assert run.events[-1]["name"] == "termination"
    assert [p.name for p in run.snapshots] == [s["file"] for s in summary["snapshots"]]
    assert run.hours(run.history["time"][-1]) == pytest.approx(summary["final"]["hours"], rel=1e-12)

    last = run.fields()
    assert last.time == run.history["time"][-1] == run.field_times[-1]
    assert len(run.field_times) == summary["fields"]["steps"]
    # the Q2 nodes: the S2 solution's nodes (dofs / 2) and a centre node in each cell
    cells = sum(summary["cells"].values())
    assert last.points.shape == (summary["dofs"] // 2 + cells, 2)
    assert last.cells.shape == (cells, 9) and np.unique(last.cells).size == len(last.points)
    for name, values in last.arrays.items():
        assert values.shape[0] == len(last.points), name
    assert last.arrays["displacement"].shape == (len(last.points), 2)
    assert np.abs(run.fields(time=0.0).arrays["displacement"]).max() == 0.0
    assert np.array_equal(last.current_points, last.points + last.arrays["displacement"])
    # the blastocyst bulges out of the opening (+z): its top moved up; the zona's nodes have body = 1
    zona = last.arrays["body"] == 1.0
    assert 0 < zona.sum() < len(zona)
    assert last.current_points[~zona, 1].max() > last.points[~zona, 1].max() + 0.05
    # tau_1 / E: each shell's own modulus (nothing stiffened by V/V0 = 1.6 in case 4)
    assert np.abs(last.arrays["stiffened"]).max() < 1e-6
    params = P.load_stored(str(case4 / "config.toml"))
    E = np.where(zona, params.zona.E_a, params.blastocyst.E_a)
    assert np.allclose(last.arrays["tau1_ratio"], last.arrays["tau1"] / E, rtol=1e-5)

    snapshot = summary["snapshots"][0]
    assert run.fields(volume=snapshot["volume_ratio"]).time == snapshot["time"]  # a snapshot's state is written
    assert run.fields(time=snapshot["time"] + 1e-6).time == snapshot["time"]  # the nearest written state
    times, tau1 = run.field_series("tau1")
    assert np.array_equal(times, run.field_times) and tau1.shape == (len(times), len(last.points))
    assert np.array_equal(tau1[-1], last.arrays["tau1"])


@needs_adios2
def test_results_reader_joins_the_fields_of_a_resumed_run(case4, tmp_path):
    """A run resumed from its last checkpoint writes fields_from_step<N>.bp: read with fields.bp as one series."""
    import shutil

    folder = tmp_path / "resumed"
    shutil.copytree(case4, folder)
    assert cli.main(["run", "--resume", str(folder), "--set", "run.volume_end=1.7", "-q"]) == 0
    later = sorted(folder.glob("fields_from_step*.bp"))
    assert len(later) == 1
    before, run = results.open(case4), results.open(folder)
    times = run.field_times
    assert np.all(np.diff(times) > 0) and times[-1] == run.history["time"][-1]
    assert np.array_equal(times[:len(before.field_times)], before.field_times)
    assert len(times) == len(before.field_times) + json.loads((folder / "summary.json").read_text())["fields"]["steps"]
    assert run.fields().time == times[-1] and run.fields(time=before.field_times[-1]).time == before.field_times[-1]


@needs_adios2
def test_results_reader_needs_no_dolfinx(case4):
    """The solver stack hidden (as on a laptop with the extra 'view' only): the fields read the same."""
    done = without_solver("from hatching_fenicsx import results\n"
                          f"f = results.open({str(case4)!r}).fields()\n"
                          "print(f.time, len(f.points), float(abs(f.arrays['tau1']).sum()))\n")
    assert done.returncode == 0, done.stderr
    last = results.open(case4).fields()
    time, points, total = done.stdout.split()
    assert float(time) == last.time and int(points) == len(last.points)
    assert float(total) == pytest.approx(float(np.abs(last.arrays["tau1"]).sum()), rel=1e-12)


@needs_adios2
@pytest.mark.parametrize("request_", [{"time": -1.0}, {"time": 1e3}, {"volume": 2.5}])
def test_results_reader_refuses_a_state_outside_the_run(case4, request_):
    with pytest.raises(P.ParameterError, match="outside the fields written|is not reached"):
        results.open(case4).fields(**request_)


def test_results_frame(case4):
    pytest.importorskip("pandas")
    frame = results.open(case4).frame()
    assert list(frame.columns)[:6] == ["step", "time", "hours", "dt", "pressure", "volume_ratio"]


def test_results_reader_refuses_a_folder_without_a_run(tmp_path):
    with pytest.raises(errors.InputFileError, match="no such run folder"):
        results.open(tmp_path / "missing")
    with pytest.raises(errors.InputFileError, match="no history.csv"):
        results.open(tmp_path)


def picture(path):
    """The PNG as an (h, w, 3) array."""
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"))


@needs_adios2
def test_render_draws_the_shells(case4, tmp_path):
    pytest.importorskip("pyvista")
    from hatching_fenicsx import render

    whole = render.render(case4, out=tmp_path / "whole.png")
    assert cli.main(["render", str(case4), "--volume", "1.3", "--cut", "--out", str(tmp_path / "cut.png")]) == 0
    for path in (whole, tmp_path / "cut.png"):
        image = picture(path)
        assert image.shape == (render.WINDOW_SIZE[1], render.WINDOW_SIZE[0], 3)
        drawn = (image < 240).any(axis=-1)  # not the white background
        assert 0.08 < drawn.mean() < 0.6, drawn.mean()
        assert len(np.unique(image[drawn].reshape(-1, 3), axis=0)) > 200  # shaded and coloured, not flat
    # the body (left of the scalar bar) is coloured by the field: viridis' greens and purples, not grey
    body = picture(tmp_path / "cut.png")[:, : int(0.8 * render.WINDOW_SIZE[0])].astype(int)
    spread = body.max(axis=-1) - body.min(axis=-1)
    assert (spread > 60).mean() > 0.05
    assert not np.array_equal(picture(whole), picture(tmp_path / "cut.png"))


@needs_adios2
def test_render_movie_has_the_first_and_last_states(case4, tmp_path):
    pytest.importorskip("pyvista")
    from PIL import Image

    from hatching_fenicsx import render

    path = render.movie(case4, out=tmp_path / "movie.gif", frames=3, window_size=(320, 240))
    gif = Image.open(path)
    assert gif.n_frames == 3 and gif.size == (320, 240)
    frames = []
    for k in range(3):
        gif.seek(k)
        frames.append(np.asarray(gif.convert("RGB")))
    assert not np.array_equal(frames[0], frames[-1])
    assert cli.main(["render", str(case4), "--movie", "--out", str(tmp_path / "movie.png")]) == errors.EXIT_BAD_INPUT


@needs_adios2
def test_colour_range_and_camera_are_fixed_for_the_run(case4):
    pytest.importorskip("pyvista")
    from hatching_fenicsx import render

    run = results.open(case4)
    _, series = run.field_series("tau1_ratio")
    low, high, step = render.colour_range(run, "tau1_ratio")
    assert low == 0.0 and series.max() <= high < series.max() + step  # a whole number of round steps
    assert step in (0.01, 0.02, 0.025, 0.05, 0.1) and (high / step) == pytest.approx(round(high / step), abs=1e-9)
    camera = render._camera(run, run.params.units.R_i_um, render.WINDOW_SIZE)
    # every written state's shells fit into the picture: each point's screen position within BODY_AREA
    (x0, x1), (y0, y1) = render.BODY_AREA
    _, u = run.field_series("displacement")
    for displacement in u[[0, len(u) // 2, -1]]:
        rz = (run.fields(time=0.0).points + displacement) * run.params.units.R_i_um
        for turn in np.radians([0.0, 90.0, 180.0, 270.0]):
            xyz = np.column_stack([rz[:, 0] * np.cos(turn), rz[:, 0] * np.sin(turn), rz[:, 1]]) - camera["focal"]
            x = 0.5 + xyz @ camera["right"] / (2 * camera["scale"] * camera["aspect"])
            y = 0.5 + xyz @ camera["up"] / (2 * camera["scale"])
            assert x0 - 1e-9 <= x.min() and x.max() <= x1 + 1e-9 and y0 - 1e-9 <= y.min() and y.max() <= y1 + 1e-9


@needs_adios2
@pytest.mark.parametrize("argv, message", [
    (["--time", "1000"], "outside the fields written"),
    (["--field", "nonsense"], "render --field nonsense"),
    (["--out", "x.jpg"], "ending in .png"),
    (["--movie", "--frames", "1"], "at least 2"),
])
def test_render_refuses_in_one_line(case4, argv, message, capsys):
    assert cli.main(["render", str(case4), *argv]) == errors.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_render_refuses_a_folder_without_fields(case4, tmp_path, capsys):
    assert cli.main(["render", str(tmp_path / "missing")]) == errors.EXIT_BAD_INPUT
    assert "no such run folder" in capsys.readouterr().err
    for name in ("history.csv", "config.toml", "summary.json"):
        (tmp_path / name).write_bytes((case4 / name).read_bytes())
    assert cli.main(["render", str(tmp_path)]) == errors.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "has no fields.bp" in err and len(err.strip().splitlines()) == 1


@needs_adios2
@pytest.mark.mpi
def test_fields_of_a_parallel_run_are_those_of_a_serial_one(coarse, tmp_path):
    """fields.bp written by every rank (a block each, ghost nodes twice) reads as one mesh: the serial run's
    points, cells and values (the points in another order: matched by body and position)."""
    from conftest import shared_dir
    from mpi4py import MPI

    from hatching_fenicsx.simulation.runner import run

    params = coarse("case4", "run.volume_end=1.05", n_meridian=23)
    world = shared_dir(tmp_path) / "world"
    run(params, world, MPI.COMM_WORLD, progress=False)
    alone = tmp_path / f"self{MPI.COMM_WORLD.rank}"
    run(params, alone, MPI.COMM_SELF, progress=False)
    a, b = results.open(world).fields(), results.open(alone).fields()

    def order(f):
        return np.lexsort((np.round(f.points[:, 1], 9), np.round(f.points[:, 0], 9), f.arrays["body"]))

    ka, kb = order(a), order(b)
    assert a.points.shape == b.points.shape and a.cells.shape == b.cells.shape
    assert np.abs(a.points[ka] - b.points[kb]).max() < 1e-12
    for name in ("displacement", "tau1", "body"):
        assert np.abs(a.arrays[name][ka] - b.arrays[name][kb]).max() < 1e-8, name
    renumber = np.empty(len(kb), dtype=np.int64)
    renumber[ka] = kb  # a's point -> b's point at the same place
    assert sorted(map(tuple, np.sort(renumber[a.cells], axis=1))) == sorted(map(tuple, np.sort(b.cells, axis=1)))


@needs_adios2
def test_render_without_pyvista_says_what_to_install(case4, tmp_path):
    import subprocess
    import sys

    script = ("import sys\n"
              "sys.modules['pyvista'] = None\n"
              "from hatching_fenicsx import cli\n"
              f"sys.exit(cli.main(['render', {str(case4)!r}, '--out', {str(tmp_path / 'x.png')!r}]))\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == errors.EXIT_BAD_INPUT, done.stderr
    assert done.stderr.count("\n") == 1 and "pip install 'hatching-fenicsx[view]'" in done.stderr


@needs_adios2
def test_a_movie_of_few_written_states_gets_frames_between_them(tmp_path):
    """Fewer written states than MOVIE_MIN_FRAMES: that many frames, evenly in time; a frame between two written
    states holds their fields interpolated linearly in time (the displacement half-way at the middle time), a
    frame at a written state its own."""
    pytest.importorskip("pyvista")
    from PIL import Image

    from hatching_fenicsx import render

    assert cli.main(["run", "case1", "--set", "mesh.n_meridian=23", "--set", "mesh.n_thickness=1", "--until-time",
                     "3", "--out", str(tmp_path / "run"), "-q"]) == 0
    run = results.open(tmp_path / "run")
    times = run.field_times
    assert 3 <= len(times) < render.MOVIE_MIN_FRAMES  # a state at least every 1 t_i
    path = render.movie(tmp_path / "run", out=tmp_path / "movie.gif", window_size=(160, 120))
    assert Image.open(path).n_frames == render.MOVIE_MIN_FRAMES
    a, b = run.fields(time=float(times[1])), run.fields(time=float(times[2]))
    middle = render.interpolated(run, float(times[1] + times[2]) / 2)
    assert middle.time == pytest.approx((a.time + b.time) / 2, rel=1e-12)
    assert np.allclose(middle.arrays["displacement"], (a.arrays["displacement"] + b.arrays["displacement"]) / 2,
                       rtol=1e-12, atol=1e-15)
    assert np.array_equal(render.interpolated(run, float(times[2])).arrays["tau1"], b.arrays["tau1"])
    assert render.interpolated(run, float(times[-1])).time == times[-1]
