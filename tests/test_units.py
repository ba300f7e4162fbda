"""Physical units in and out (issue 32): a run's end in hours, default run folders that cannot collide, p-V
pictures in kPa and pL with a time axis in hours.  The publication's scale: t_i = 20 min, E_i^a = 7 kPa
(R_i = 50 um assumed), so 44.4 t_i = 14.8 h."""

import json
import math
import shutil

import pytest

from hatching_fenicsx import cli, errors
from hatching_fenicsx import parameters as P
from hatching_fenicsx.simulation.folder import default_folder
from hatching_fenicsx.simulation.history import read_history

COARSE = ["--set", "mesh.n_meridian=23", "--set", "mesh.n_thickness=1"]
#: the publication's pressure rate 0.375e-3 E_i^a / t_i in kPa per hour: 0.375e-3 x 7 kPa per 20 min
KPA_PER_HOUR = 0.375e-3 * 7.0 * 3.0
#: the cavity's volume at rest, 4/3 pi R_i^3 with R_i = 50 um, in pL (1 pL = 1000 um^3)
V0_PL = 4.0 / 3.0 * math.pi * 50.0 ** 3 / 1000.0


def test_hours_are_the_publications():
    """44.4 t_i = 14.8 h; run.t_end_hours ends a run at the earlier of it and run.t_end."""
    assert P.time_from_hours(14.8, P.Units()) == pytest.approx(44.4, rel=1e-12)
    assert P.hours(P.time_from_hours(3.7, P.Units(t_i_minutes=30.0)), P.Units(t_i_minutes=30.0)) == pytest.approx(3.7)
    assert P.end_time(P.load("case4", ["run.t_end_hours=14.8"])) == pytest.approx(44.4, rel=1e-12)
    assert P.end_time(P.load("case4", ["run.t_end_hours=14.8", "run.t_end=40"])) == 40.0
    assert P.end_time(P.load("case4", ["run.t_end_hours=1", "units.t_i_minutes=30"])) == pytest.approx(2.0)
    assert P.end_time(P.load("case4")) == math.inf


@pytest.mark.parametrize("value, words", [
    ("-1", "run.t_end_hours = -1.0 is out of range: valid is > 0 (inf: no limit)"),
    ("nan", "run.t_end_hours = nan is out of range"),
    ("1e-12", "run.t_end_hours = 1e-12 is out of range: valid is >= numerics.dt_min = 1e-07 t_i"),
])
def test_until_hours_out_of_range_is_refused_in_one_line(tmp_path, capsys, value, words):
    assert cli.main(["run", "case1", *COARSE, "--until-hours", value, "--out", str(tmp_path / "o")]) \
        == errors.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_a_run_to_hours_stops_there_keeps_its_folder_and_resumes_to_later_hours(tmp_path, monkeypatch, capsys):
    """--until-hours 0.5 with t_i = 30 min ends at t = 1 t_i, p = pdot t (the prescribed pressure); without --out
    the folder is results/case1-<hash>; the same run to a later end is that folder's run (refused, it says
    --resume), and --resume --until-hours 1 continues it there to t = 2 t_i."""
    monkeypatch.chdir(tmp_path)
    args = ["run", "case1", *COARSE, "--set", "units.t_i_minutes=30"]
    assert cli.main([*args, "--until-hours", "0.5"]) == 0
    (folder,) = (tmp_path / "results").iterdir()
    assert folder.name.startswith("case1-") and len(folder.name) == len("case1-") + 8
    last = {k: v[-1] for k, v in read_history(folder / "history.csv").items()}
    assert last["time"] == pytest.approx(1.0, rel=1e-12) and last["hours"] == pytest.approx(0.5, rel=1e-12)
    assert last["pressure"] == pytest.approx(0.375e-3 * 1.0, rel=1e-12)
    assert last["pressure_kPa"] == pytest.approx(7.0 * 0.375e-3, rel=1e-12)
    capsys.readouterr()
    assert cli.main([*args, "--until-hours", "1"]) == errors.EXIT_BAD_INPUT
    assert f"{folder.relative_to(tmp_path)} holds a run" in capsys.readouterr().err
    assert cli.main(["run", "--resume", str(folder.relative_to(tmp_path)), "--until-hours", "1"]) == 0
    assert read_history(folder / "history.csv")["time"][-1] == pytest.approx(2.0, rel=1e-12)
    assert json.loads((folder / "summary.json").read_text())["termination"] == "end time reached"
    assert [p.name for p in (tmp_path / "results").iterdir()] == [folder.name]


def test_default_folders_differ_by_any_parameter_and_by_the_toml_files_name(tmp_path):
    """The issue's collision: a TOML named like a preset (a run's config.toml: name = "case1") on another mesh
    gets a folder of its own, and so do the same parameters read from a file (its name is in the folder's name);
    the end criteria a resume may change do not move the folder."""
    preset = P.load("case1")
    coarse = P.load("case1", ["mesh.n_meridian=23", "mesh.n_thickness=2"])
    config = tmp_path / "q_run" / "config.toml"
    config.parent.mkdir()
    config.write_text(P.to_toml(coarse))
    same = tmp_path / "case1.toml"
    same.write_text(P.to_toml(preset))
    folders = [default_folder(preset, "case1"), default_folder(coarse, "case1"),
               default_folder(P.load(str(config)), str(config)), default_folder(P.load(str(same)), str(same)),
               default_folder(P.load("case1", ["run.scheme=explicit"]), "case1")]
    assert len(set(folders)) == len(folders), folders
    assert all(f.parent.name == "results" and f.name.startswith("case1-") for f in folders)
    assert folders[2].name.startswith("case1-config-")
    for end in ("run.t_end=5", "run.t_end_hours=2", "run.volume_end=3", "run.p_end=0.01"):
        assert default_folder(P.load("case1", [end]), "case1") == folders[0]


@pytest.fixture(scope="module")
def coarse_run(tmp_path_factory):
    """case1 on the 23 x 1 mesh for 1 h (t = 3 t_i)."""
    folder = tmp_path_factory.mktemp("units") / "run"
    assert cli.main(["run", "case1", *COARSE, "--until-hours", "1", "--out", str(folder), "-q"]) == 0
    return folder


def test_plot_in_physical_units_draws_kPa_pL_and_hours(coarse_run, tmp_path, monkeypatch):
    """--units physical: p = 7 kPa x p/E_i^a, V = V/V0 x 4/3 pi (50 um)^3, the top axis 1 h per 0.007875 kPa
    (the publication's pressure rate); the events drawn where the curve has them."""
    from hatching_fenicsx.simulation import pictures
    from hatching_fenicsx.studies import report

    drawn = {}
    draw = pictures.pv_picture
    monkeypatch.setattr(pictures, "pv_picture", lambda curves, *a, **k: (drawn.update(curves=curves, **k),
                                                                       draw(curves, *a, **k))[1])
    out = tmp_path / "pv.svg"
    assert cli.main(["plot", str(coarse_run), "--units", "physical", "--out", str(out)]) == 0
    assert out.read_text().lstrip().startswith("<?xml")
    (curve,) = drawn["curves"]
    assert drawn["units"] == "physical"
    assert curve["pressure_kPa"] == pytest.approx([7.0 * p for p in curve["pressure"]], rel=1e-12)
    assert curve["cavity_volume_pL"][0] == pytest.approx(V0_PL, rel=1e-3)  # the coarse mesh's geometry error
    assert curve["cavity_volume_pL"] == pytest.approx([V0_PL * v for v in curve["volume_ratio"]], rel=1e-3)
    assert drawn["hours_per_pressure"] == pytest.approx(1.0 / KPA_PER_HOUR, rel=1e-12)
    end = curve["events"][-1]
    assert end["pressure_kPa"] == pytest.approx(KPA_PER_HOUR * 1.0, rel=1e-12)
    assert report.hours_per_pressure([coarse_run], "normalised") == pytest.approx(1.0 / (0.375e-3 * 3.0))


def test_plot_labels_runs_of_one_case_by_their_folders(coarse_run, tmp_path):
    """Several runs of the same case and scheme: each label names its folder (the folder's path where the names
    are the same too); --label still wins; a run without the physical columns is refused for --units physical."""
    from hatching_fenicsx.studies.report import plot

    for where in ("a/run", "b/run", "c"):
        shutil.copytree(coarse_run, tmp_path / where)
    folders = [tmp_path / "a/run", tmp_path / "b/run", tmp_path / "c"]
    drew = plot(folders, tmp_path / "pv.png")
    assert drew["legend"][:3] == [f"case1 [implicit] ({tmp_path / 'a/run'})",
                                  f"case1 [implicit] ({tmp_path / 'b/run'})", "case1 [implicit] (c)"]
    assert plot(folders[1:], tmp_path / "pv.png")["legend"][:2] == ["case1 [implicit] (run)", "case1 [implicit] (c)"]
    assert plot(folders[:2], tmp_path / "pv.png", labels=["x", "y"])["legend"][:2] == ["x", "y"]
    old = tmp_path / "old"
    old.mkdir()
    (old / "history.csv").write_text("step,time,pressure,volume_ratio\n0,0,0,1\n1,1,0.001,1.1\n")
    with pytest.raises(P.ParameterError, match="no column 'pressure_kPa' .*--units normalised"):
        plot([old], tmp_path / "pv.png", units="physical")


def test_snapshots_are_drawn_in_um_and_kPa(tmp_path, monkeypatch):
    """A snapshot's lengths in um (the undeformed blastocyst's inner radius R_i = 50 um, the zona's outer
    1.4 R_i = 70 um), its colours tau_1 in kPa on the fixed ranges 0 .. E_b x 7 kPa (tau1_limit 1), its title
    with p in kPa (7 kPa x p / E_i^a) and the time in hours."""
    import numpy as np

    from hatching_fenicsx.simulation import snapshots

    drawn = []
    draw = snapshots.snapshot_picture
    monkeypatch.setattr(snapshots, "snapshot_picture", lambda *a, **k: (drawn.append((a, k)), draw(*a, **k))[1])
    assert cli.main(["run", "case1", *COARSE, "--until-hours", "1", "--snapshot-last", "-q",
                     "--out", str(tmp_path)]) == 0
    ((reference, current, values, title, path), options), = drawn
    radii = {body: np.hypot(*np.moveaxis(polys, -1, 0)) for body, polys in reference.items()}
    assert radii["blastocyst"].min() == pytest.approx(50.0, rel=1e-9)
    assert radii["zona"].max() == pytest.approx(70.0, rel=1e-3)  # the outer surface between the nodes
    assert options["ranges"] == {"blastocyst": (0.0, 7.0), "zona": (0.0, pytest.approx(4.286 * 7.0))}
    assert options["label"] == "tau_1 [kPa]" and options["lengths"] == "um"
    last = {k: v[-1] for k, v in read_history(tmp_path / "history.csv").items()}
    assert 0 < values["blastocyst"].max() <= 7.0 * last["tau1_blastocyst"] * (1 + 1e-12)  # cell means <= max
    assert f"t = 1.00 h (3.00 t_i), p = {7.0 * 0.375e-3 * 3:.4g} kPa" in title
    assert path.is_file()


def test_the_blastocysts_diameter_is_its_volumes_sphere(coarse_run):
    """blastocyst_diameter_um: 2 R_s = 2 x 1.2 x 50 um = 120 um at rest (to the coarse mesh's geometry), and at
    every row the sphere of the cavity's volume (cavity_volume_pL) and the wall's 4/3 pi (60^3 - 50^3) um^3; the
    final state and the events carry it."""
    import numpy as np

    history = read_history(coarse_run / "history.csv")
    diameter = history["blastocyst_diameter_um"]
    assert diameter[0] == pytest.approx(120.0, rel=1e-4)
    wall_um3 = 4.0 / 3.0 * math.pi * (60.0 ** 3 - 50.0 ** 3)
    assert np.allclose(math.pi / 6 * diameter ** 3, 1000.0 * history["cavity_volume_pL"] + wall_um3, rtol=1e-12)
    assert np.all(np.diff(diameter) > 0)  # the rising pressure inflates it
    summary = json.loads((coarse_run / "summary.json").read_text())
    assert summary["final"]["blastocyst_diameter_um"] == diameter[-1] == summary["events"][-1]["blastocyst_diameter_um"]
