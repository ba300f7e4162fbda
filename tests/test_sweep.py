"""``hatching sweep``: the product of the --vary values run on the local engine and on a Dask LocalCluster,
its figures against closed forms and the model's monotonicity, and its refusals of bad input."""

import csv
import json
import sys

import pytest

from hatching_fenicsx import cli, errors
from hatching_fenicsx import parameters as P
from hatching_fenicsx.mechanics.closed_forms import compressible_hencky_sphere_pressure
from hatching_fenicsx.studies.sweep import parse_vary, point_overrides, run_sweep, sweep_points
from hatching_fenicsx.studies.engine import check_engine

TINY = ["mesh.n_meridian=8", "mesh.n_thickness=1"]
#: the closed zona (elastic, springs) at two zona moduli, stopped at V/V0 = 1.05
CLOSED_VARY = {"zona.E_a": (2.0, 8.0)}
CLOSED_OVERRIDES = [*TINY, "run.volume_end=1.05"]
#: the 8 x 1 mesh's error in p against the compressible Hencky shells (0.15 % measured at E_a = 8; falls at
#: order > 3 under refinement, tests/test_studies.py)
CLOSED_FORM_TOLERANCE = 5e-3


@pytest.fixture(scope="module")
def closed_local(tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    return run_sweep("closed", CLOSED_OVERRIDES, CLOSED_VARY, out, jobs=2), out


def test_closed_zona_sweep_follows_the_hencky_shells(closed_local):
    """The closed zona inflated to V/V0 = 1.05: each run's peak pressure (the rising load's last) is the
    pressure of the compressible Hencky shells joined by the springs at the run's final V/V0, so a stiffer zona
    needs a higher pressure; the runs never open (no hatching time)."""
    rows, out = closed_local
    assert [row["zona.E_a"] for row in rows] == [2.0, 8.0]
    for row in rows:
        assert row["exit_status"] == 0 and row["termination"] == "end volume reached"
        exact = compressible_hencky_sphere_pressure(row["final_volume_ratio"], [1.0, 1.2, 1.4],
                                                    [1.0, row["zona.E_a"]], [0.499, 0.499], penalty=3.0)
        assert row["peak_pressure"] == pytest.approx(exact, rel=CLOSED_FORM_TOLERANCE)
        assert row["hatching_hours"] is None and row["hatching_pressure"] is None
        assert (out / f"zona.E_a_{row['zona.E_a']:g}" / "summary.json").is_file()
    soft, stiff = rows
    assert stiff["peak_pressure"] > soft["peak_pressure"]
    # the stiffer zona carries more of the pressure: its tau_1 is higher, the blastocyst's lower
    assert stiff["peak_tau1_zona"] > soft["peak_tau1_zona"]
    assert stiff["peak_tau1_blastocyst"] < soft["peak_tau1_blastocyst"]


def test_sweep_files_hold_every_run(closed_local):
    rows, out = closed_local
    with open(out / "sweep.csv") as f:
        table = list(csv.DictReader(f))
    assert [float(r["zona.E_a"]) for r in table] == [2.0, 8.0]
    assert [float(r["peak_pressure"]) for r in table] == [row["peak_pressure"] for row in rows]
    assert table[0]["hatching_hours"] == ""  # not reached: an empty cell
    report = json.loads((out / "sweep.json").read_text())
    assert report["vary"] == {"zona.E_a": [2.0, 8.0]} and report["runs"] == rows
    assert (out / "sweep.png").stat().st_size > 0


def test_dask_local_cluster_gives_the_same_runs(closed_local, tmp_path):
    """The same sweep submitted to a Dask LocalCluster: every figure of every run identical."""
    pytest.importorskip("distributed")
    local, _ = closed_local
    dask = run_sweep("closed", CLOSED_OVERRIDES, CLOSED_VARY, tmp_path, jobs=2, engine="dask")
    assert len(dask) == len(local)
    for a, b in zip(local, dask):
        assert {k: v for k, v in a.items() if k != "folder"} == {k: v for k, v in b.items() if k != "folder"}
    assert json.loads((tmp_path / "sweep.json").read_text())["engine"] == "dask"


def test_a_larger_opening_hatches_sooner_at_lower_pressure(tmp_path):
    """Case 1 (pressure rising at a fixed rate, p = pdot t [Eq. 1]) through 45 and 67.5 deg: the larger
    opening lets half of the blastocyst out earlier, hence at a lower pressure (publication, Fig. 7)."""
    rows = run_sweep("case1", TINY, {"geometry.theta0": (45.0, 67.5)}, tmp_path, jobs=2)
    small, large = rows
    assert [small["theta0_meshed_deg"], large["theta0_meshed_deg"]] == [45.0, 67.5]
    assert large["hatching_hours"] < small["hatching_hours"]
    assert large["hatching_pressure"] < small["hatching_pressure"]
    assert all(row["nearly_escaped_hours"] > row["hatching_hours"] for row in rows)
    pdot, t_i_hours = P.load("case1").loading.pdot, P.Units().t_i_minutes / 60
    for row in rows:
        assert row["hatching_pressure"] == pytest.approx(pdot * row["hatching_hours"] / t_i_hours, rel=1e-9)


def test_points_are_the_product_of_the_values():
    vary = parse_vary(["geometry.theta0=15,20,30,47", "zona.E_a=2,4.286,8", "contact.facet=quadratic,segment"])
    assert vary["zona.E_a"] == (2.0, 4.286, 8.0) and vary["contact.facet"] == ("quadratic", "segment")
    points = sweep_points(vary)
    assert len(points) == 24 and len({tuple(p.items()) for p in points}) == 24
    assert points[0] == {"geometry.theta0": 15, "zona.E_a": 2.0, "contact.facet": "quadratic"}
    # each run gets the value exactly as given (not as its folder name rounds it)
    point = sweep_points(parse_vary(["zona.E_a=4.2861234567891", "contact.facet=segment"]))[0]
    params = P.load("case1", point_overrides(point))
    assert params.zona.E_a == 4.2861234567891 and params.contact.facet == "segment"


@pytest.mark.parametrize("argv, message", [
    (["--vary", "geometry.theta0=15,200"], "geometry.theta0 = 200.0 is out of range: valid is 0 <= theta0 < 180"),
    (["--vary", "zona.E_a=2,-1"], "zona.E_a = -1.0 is out of range: valid is 1e-06 to 1e+06 E_i^a"),
    (["--vary", "zona.E_x=1,2"], "unknown parameter 'zona.E_x'"),
    (["--vary", "zona.E_a="], "--vary 'zona.E_a='"),
    (["--vary", "zona.E_a=2,2"], "a value is repeated"),
    (["--vary", "zona.E_a=2", "--vary", "zona.E_a=3"], "given twice"),
    (["--vary", "zona.E_a=2,3", "--set", "zona.E_a=3"], "also given with --set"),
    ([], "give at least one --vary"),
    (["--vary", "zona.E_a=2,3", "--engine", "spark"], "--engine 'spark': valid are local"),
    (["--vary", "zona.E_a=2,3", "--scheduler", "tcp://127.0.0.1:8786"], "only with --engine dask"),
    (["--vary", "zona.E_a=2,3", "--jobs", "0"], "--jobs 0"),
    (["--vary", "geometry.theta0=[1]"], "geometry.theta0 = [1]: expected a number"),
    (["--vary", "geometry.theta0={a=1}"], "geometry.theta0 = {'a': 1}: expected a number"),
    (["--vary", "geometry.theta0=20," + "[" * 600 + "]" * 600], "geometry.theta0 = '[[[[[[[[[[[[[[[[[[[[[[[[[[[[["),
    (["--vary", "petsc.ksp_type=[1],[2]"], "petsc.ksp_type = [1]: expected a string, number or boolean"),
    ([f"--vary={key}={','.join(str(1.5 + k / 100) for k in range(60))}" for key in
      ("zona.E_a", "blastocyst.E_a", "contact.penalty")], "216000 runs (60 x 60 x 60), more than --max-runs 1000"),
    (["--vary", "zona.E_a=2,3", "--max-runs", "0"], "--max-runs 0"),
    (["--vary", "zona.E_a=2,3,4", "--max-runs", "2"], "give --max-runs 3"),
])
def test_sweep_command_refuses_bad_input_before_running(tmp_path, capsys, argv, message):
    assert cli.main(["sweep", "case1", *argv, "--out", str(tmp_path / "sweep")]) == errors.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and not (tmp_path / "sweep").exists()


def test_a_sweep_beyond_max_runs_says_its_size_before_checking_its_points(tmp_path, caplog, monkeypatch):
    """A confirmed sweep of more than MAX_RUNS runs logs its size first (checking 216,000 points takes minutes)."""
    import hatching_fenicsx.studies.sweep as S

    monkeypatch.setattr(S, "MAX_RUNS", 2)
    with caplog.at_level("INFO", logger="hatching_fenicsx"):
        assert cli.main(["sweep", "case1", "--vary", "zona.E_a=2,3,-1", "--max-runs", "3",
                         "--out", str(tmp_path / "sweep")]) == errors.EXIT_BAD_INPUT
    assert "sweep of 3 runs (3)" in caplog.text and not (tmp_path / "sweep").exists()


def test_dask_engine_without_distributed_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed raises ImportError
    with pytest.raises(errors.UserError, match=r"pip install 'hatching-fenicsx\[sweep\]'"):
        check_engine("dask", None)


def test_sweep_command_on_an_existing_dask_cluster(closed_local, tmp_path, capsys):
    """``--engine dask --scheduler ADDRESS``: the cluster's workers run the runs (same figures as the local
    engine); the command prints a line per run and writes the three files."""
    distributed = pytest.importorskip("distributed")
    local, _ = closed_local
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        argv = ["sweep", "closed", *(f"--set={o}" for o in TINY), "--until-volume", "1.05", "--vary", "zona.E_a=2,8",
                "--engine", "dask", "--scheduler", cluster.scheduler_address, "--out", str(tmp_path)]
        assert cli.main(argv) == 0
    printed = capsys.readouterr().out.splitlines()
    assert len(printed) == 4 and all("end volume reached (exit 0)" in line for line in printed[1:3])
    report = json.loads((tmp_path / "sweep.json").read_text())
    assert [r["peak_pressure"] for r in report["runs"]] == [r["peak_pressure"] for r in local]
    assert all((tmp_path / name).is_file() for name in ("sweep.csv", "sweep.png"))


def test_an_unreachable_scheduler_is_refused_before_any_run(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    from hatching_fenicsx.studies import engine

    monkeypatch.setattr(engine, "SCHEDULER_TIMEOUT", 1)
    with pytest.raises(errors.UserError, match="--scheduler tcp://127.0.0.1:1: no Dask scheduler answers there"):
        run_sweep("closed", CLOSED_OVERRIDES, CLOSED_VARY, tmp_path / "sweep", engine="dask",
                  scheduler="tcp://127.0.0.1:1")
    assert not any((tmp_path / "sweep").iterdir())  # no run started
