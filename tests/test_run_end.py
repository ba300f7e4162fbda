"""How a run ends (docs/instability.md): escaped, or an element folded over -- each where its condition first
holds, with the status the command line reports -- and the hatching events on the way, in their order."""

import math

import pytest

from mpi4py import MPI

from hatching_fenicsx import parameters as P
from hatching_fenicsx.simulation.events import released
from hatching_fenicsx.simulation.runner import run

COARSE = ["mesh.n_meridian=23", "mesh.n_thickness=2"]


def test_case1_ends_when_the_blastocyst_has_escaped(tmp_path):
    """Case 1 (coarse): bulging, then separation begun, half of the blastocyst beyond the opening, separation
    complete and escaped, in this order; the run stops, as a physical stop, at the first row where the
    separation is complete and the zona touches the blastocyst at most at its rim; not before."""
    result = run(P.load("case1", COARSE), tmp_path / "run", MPI.COMM_SELF, progress=False)
    assert (result.status, result.termination, result.exit_status) == ("finished", "escaped", 0)
    last, before = result.history[-1], result.history[:-1]
    assert released(last) and not any(released(r) for r in before)
    at = {e["name"]: e["time"] for e in result.summary["events"]}
    assert at["bulging_onset"] < at["separation_onset"] < at["nearly_escaped"] <= at["escape_complete"]
    assert at["bulging_onset"] < at["half_escaped"] < at["nearly_escaped"]
    assert at["escape_complete"] == at["termination"] == last["time"]
    assert last["tau1_blastocyst"] < 1.0  # before the publication's tau_1 = E
    # in the publication's units: E_i^a = 7 kPa, R_i = 50 um (V0 = 523.6 pL); the escaped share in pL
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
