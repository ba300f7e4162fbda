"""Every demo in its reduced form (--quick), serial and under mpiexec -n 2, with the physics each one shows."""

import importlib.util
from pathlib import Path

import pytest
from conftest import shared_dir

DEMOS = Path(__file__).resolve().parent.parent / "demos"


def demo(name: str):
    spec = importlib.util.spec_from_file_location(name, DEMOS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.mpi
def test_demo_membrane_matches_the_closed_forms(tmp_path):
    report = demo("demo_membrane").main(["--quick", "--out", str(shared_dir(tmp_path))])
    for row in report["elastic"]:
        assert row["p_fe"] == pytest.approx(row["p_thick"], rel=5e-3)  # exact thick sphere (nu = 0.499 vs 1/2)
        assert row["p_fe"] == pytest.approx(row["p_membrane"], rel=1e-2)  # thin-wall error ~ h0/R0 squared
    assert report["maximum"]["membrane_eq17"] == pytest.approx(report["maximum"]["thick_sphere"], rel=1e-2)
    for row in report["viscous"]:
        assert row["sigma_fe"] == pytest.approx(row["sigma_eq22"], rel=1e-2)


@pytest.mark.mpi
def test_demo_large_opening(tmp_path):
    out = shared_dir(tmp_path)
    rows = demo("demo_large_opening").main(["--quick", "--out", str(out)])
    assert [r["case"] for r in rows] == ["case1", "case2", "case3", "case4"]
    for r in rows:
        assert r["termination"] == "end volume reached" and "bulging_onset" in r["event_hours"]
    assert len(list((out / "case4").glob("snapshot_*.png"))) == 2
    assert (out / "pv_cases_1-4.png").is_file()


@pytest.mark.mpi
def test_demo_small_opening(tmp_path):
    out = shared_dir(tmp_path)
    rows = demo("demo_small_opening").main(["--quick", "--out", str(out)])
    assert [r["case"] for r in rows] == ["case5", "case6"]
    for case in ("case5", "case6"):
        assert len(list((out / case).glob("snapshot_*.png"))) == 3  # V/V0 = 1.1, 1.2 and the last state


@pytest.mark.mpi
def test_demo_implicit_vs_explicit_agree(tmp_path):
    report = demo("demo_implicit_vs_explicit").main(["--quick", "--until-volume", "1.03",
                                                     "--out", str(shared_dir(tmp_path))])
    assert report["case2"]["max_relative_pressure_difference"] < 0.01


@pytest.mark.mpi
def test_demo_mesh_refinement(tmp_path):
    report = demo("demo_mesh_refinement").main(["--quick", "--jobs", "2", "--out", str(shared_dir(tmp_path))])
    assert report["convergence"]["1.5"]["order"] > 3


@pytest.mark.mpi
def test_demo_opening_sweep_larger_opening_hatches_sooner_at_lower_pressure(tmp_path):
    """The publication's finding: the larger opening lets the blastocyst out faster and at lower pressure."""
    small, large = demo("demo_opening_sweep").main(["--quick", "--jobs", "2", "--out", str(shared_dir(tmp_path))])
    assert small["theta0"] < large["theta0"]
    assert large["escape_hours"] < small["escape_hours"]
    assert large["escape_pressure"] < small["escape_pressure"]
