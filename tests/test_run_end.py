"""How a run ends (docs/instability.md): wholly escaped, or an element folded over -- each where its condition
first holds, with the status the command line reports."""

import math

import pytest

from mpi4py import MPI

from hatching_fenicsx import parameters as P
from hatching_fenicsx.simulation.events import WHOLLY_ESCAPED_FRACTION
from hatching_fenicsx.simulation.runner import run

COARSE = ["mesh.n_meridian=23", "mesh.n_thickness=2"]


def test_case1_ends_when_the_blastocyst_is_wholly_out(tmp_path):
    """Case 1 (coarse): the run stops at the first row with no contact left and all of the blastocyst outside
    the zona's sphere, as a physical stop; not before."""
    result = run(P.load("case1", COARSE), tmp_path / "run", MPI.COMM_SELF, progress=False)
    assert (result.status, result.termination, result.exit_status) == ("finished", "escaped", 0)
    last, before = result.history[-1], result.history[:-1]
    assert last["contact_fraction"] == 0 and last["escaped_fraction"] >= WHOLLY_ESCAPED_FRACTION
    assert not any(r["contact_fraction"] == 0 and r["escaped_fraction"] >= WHOLLY_ESCAPED_FRACTION for r in before)
    assert last["tau1_blastocyst"] < 1.0  # before the publication's tau_1 = E
    # in the publication's units: E_i^a = 7 kPa, R_i = 50 um (V0 = 523.6 pL); all of the blastocyst escaped
    assert last["pressure_kPa"] == pytest.approx(7 * last["pressure"])
    assert last["cavity_volume_pL"] == pytest.approx(523.599 * last["volume_ratio"], rel=1e-5)
    assert last["escaped_volume_pL"] == pytest.approx(523.599 * (1.2**3 - 1) * last["escaped_fraction"], rel=1e-5)
    assert result.summary["final"]["pressure_kPa"] == pytest.approx(7 * result.summary["final"]["pressure"])


def test_a_folded_element_ends_the_run_as_a_failure(tmp_path):
    """Past the escape, without the tau_1 rule: the pole of the blastocyst thins until an element folds over;
    the run ends there as a failure naming the body and the place, everything before kept."""
    params = P.load("case1", [*COARSE, "numerics.tau1_limit=1000", "run.stop_when_escaped=false"])
    result = run(params, tmp_path / "run", MPI.COMM_SELF, progress=False)
    assert result.status == "failed" and result.exit_status == 3
    assert result.termination.startswith("element folded") and "blastocyst" in result.termination
    assert result.history[-1]["element_quality"] <= 0
    assert all(r["element_quality"] > 0 for r in result.history[:-1])
    polar = result.summary["worst_element"]["polar_angle_deg"]
    assert min(polar, 180 - polar) < 10  # on the axis: the leading pole
    assert math.isfinite(result.summary["final"]["pressure"])
