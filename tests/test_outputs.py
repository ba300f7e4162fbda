"""Run outputs users open: events, p-V pictures, snapshots, the plot command."""

import json

from hatching_fenicsx import cli
from hatching_fenicsx.events import detect


def row(step, p, V, contact, escaped, stiff=0.0):
    return {"step": step, "time": float(step), "hours": step / 3, "pressure": p, "volume_ratio": V,
            "contact_fraction": contact, "escaped_fraction": escaped, "stiffened_fraction": stiff}


def test_events_follow_their_definitions():
    history = [row(0, 0.0, 1.0, 0.5, 0.0), row(1, 0.1, 1.1, 0.9, 0.0), row(2, 0.2, 1.2, 0.9, 0.02),
               row(3, 0.3, 1.3, 0.8, 0.1), row(4, 0.3005, 2.0, 0.4, 0.5, 0.1), row(5, 0.301, 4.0, 0.0, 0.95, 0.2)]
    events = {e["name"]: e["step"] for e in detect(history)}
    assert events == {"bulging_onset": 2, "separation_onset": 3, "limit_point": 4, "stiffening_onset": 4,
                      "half_escaped": 4, "escape_complete": 5, "termination": 5}


def test_run_writes_pictures_and_events(tmp_path):
    argv = ["run", "case1", "--set", "mesh.n_meridian=24", "--set", "mesh.n_thickness=2", "--until-volume", "1.3",
            "--snapshots", "1.1", "1.2", "--out", str(tmp_path)]
    assert cli.main(argv) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    names = [e["name"] for e in summary["events"]]
    assert names[-1] == "termination" and summary["events"][-1]["volume_ratio"] >= 1.3
    for name in ("pv.png", "snapshot_000.png", "snapshot_001.png"):
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"
    picture = tmp_path / "overlay.png"
    assert cli.main(["plot", str(tmp_path), str(tmp_path), "--out", str(picture)]) == 0
    assert picture.read_bytes()[:4] == b"\x89PNG"


def test_plot_refuses_a_folder_without_history(tmp_path, capsys):
    assert cli.main(["plot", str(tmp_path)]) == cli.EXIT_BAD_INPUT
    assert "no history.csv" in capsys.readouterr().err


def test_pressure_snapshots_are_hit_exactly_and_make_a_movie(tmp_path):
    from PIL import Image

    from hatching_fenicsx.runner import read_history

    argv = ["run", "case2", "--set", "mesh.n_meridian=16", "--set", "mesh.n_thickness=1", "--until-pressure", "0.004",
            "--snapshot-pressures", "0.0015", "0.003", "--snapshots", "1.07", "--movie", "--out", str(tmp_path)]
    assert cli.main(argv) == 0
    pressures = list(read_history(tmp_path / "history.csv")["pressure"])
    for p in (0.0015, 0.003):
        assert min(abs(q - p) for q in pressures) < 1e-12  # the stepper landed on the requested pressure
    assert len(list(tmp_path.glob("snapshot_*.png"))) == 3
    assert Image.open(tmp_path / "movie.gif").n_frames == 3
