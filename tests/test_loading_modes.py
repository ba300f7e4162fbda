"""The cavity driven by its volume or by a pumped influx (loading.mode, loading.py, bordered.py) against closed forms,
the volume law itself, and the pressure-driven solver."""

import math

import numpy as np
import pytest
from conftest import assert_parallel_equals_serial, shared_dir
from test_resume import same_rows

from hatching_fenicsx import parameters as P
from hatching_fenicsx.schemes.bordered import VOLUME_TOLERANCE
from hatching_fenicsx.mechanics.closed_forms import compressible_hencky_sphere_pressure
from hatching_fenicsx.simulation.runner import run
from hatching_fenicsx.simulation.simulation import Simulation

COARSE = ["mesh.n_meridian=16", "mesh.n_thickness=2"]
VOLUME = 'loading.mode="volume"'
INFLUX = 'loading.mode="influx"'
THICK = ([1.0, 1.2], [1.0])  #: the thick-sphere preset's radii and modulus


def hencky(volume_ratio: float, nu: float) -> float:
    """Pressure of the compressible Hencky thick sphere of the thick-sphere preset [E_i^a]."""
    return compressible_hencky_sphere_pressure(volume_ratio, *THICK, [nu])


def closed_form_maximum(nu: float) -> tuple[float, float]:
    """(V/V0, p) at the closed-form sphere's pressure maximum, by golden-section search."""
    lo, hi = 2.0, 5.0
    ratio = (math.sqrt(5) - 1) / 2
    while hi - lo > 1e-4:
        a, b = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
        lo, hi = (a, hi) if hencky(a, nu) < hencky(b, nu) else (lo, b)
    return 0.5 * (lo + hi), hencky(0.5 * (lo + hi), nu)


def columns(history, *keys):
    return [np.array([row[k] for row in history]) for k in keys]


@pytest.mark.mpi
def test_volume_controlled_thick_sphere_passes_its_pressure_maximum_on_the_hencky_sphere(tmp_path):
    """Elastic thick sphere B/A = 1.2 inflated quasi-statically to V/V0 = 4 at a prescribed V/V0 = 1 + 0.1 t,
    through its pressure maximum (V/V0 ~ 3.3) and 1.3 % down its falling branch: every step holds the volume
    to the constraint's tolerance, p(V) follows the compressible Hencky sphere to 5e-4 (measured 5e-5) on
    both branches, and the largest pressure reached is the closed form's maximum to 5e-4."""
    params = P.load("thick-sphere", [*COARSE, VOLUME, "loading.vdot=0.1", "run.t_end=30"])
    result = run(params, shared_dir(tmp_path), progress=False)
    assert result.status == "finished" and result.termination == "end time reached"
    t, V, p = columns(result.history, "time", "volume_ratio", "pressure")
    assert np.abs(V[1:] - (1 + 0.1 * t[1:])).max() < 10 * VOLUME_TOLERANCE
    nu = params.blastocyst.nu
    V_peak, p_peak = closed_form_maximum(nu)
    k = int(np.argmax(p))
    assert 0 < k < len(p) - 1 and V[k] == pytest.approx(V_peak, rel=0.05)
    assert V[-1] == pytest.approx(4.0) and p[-1] < p_peak * 0.99  # well down the falling branch
    keep = V > 1.02
    reference = np.array([hencky(v, nu) for v in V[keep]])
    assert np.abs(p[keep] / reference - 1).max() < 5e-4
    assert p.max() == pytest.approx(p_peak, rel=5e-4)


def test_bordered_newton_converges_quadratically():
    """The bordered solve is Newton's method on (u, p) with the exact Jacobian (K, g, G): second order, seen on
    the free blastocyst's first volume-driven step (its medium and inertia keep K well conditioned); full Newton
    (numerics.jacobian_lag = 1)."""
    params = P.load("free-blastocyst", [*COARSE, VOLUME, "loading.vdot=0.05", "run.t_end=10",
                                        "numerics.newton_rtol=1e-10", "numerics.newton_atol=1e-13",
                                        "numerics.jacobian_lag=1"])
    outcome = Simulation(params).scheme.solve_step(1.0, 1.0)
    assert outcome.converged
    r1, r2, r3 = [x for x in outcome.residuals if x > 1e-11][-3:]  # the last three above the roundoff floor
    assert math.log(r3 / r2) / math.log(r2 / r1) > 1.8, outcome.residuals


@pytest.mark.mpi
def test_influx_tends_to_the_steady_state_p_equals_Q_over_L_and_balances_the_volume(tmp_path):
    """Closed elastic sphere pumped at Q = 0.05 V0/t_i against a leak L = 1 V0/(E_i^a t_i): every step obeys
    the backward-Euler volume balance V_{n+1} - V_n = dt (Q - L p_{n+1}); after 15 relaxation times the
    pressure is Q/L = 0.05 to 1e-4 and the volume is the Hencky sphere's at that pressure."""
    Q, L = 0.05, 1.0
    params = P.load("thick-sphere", [*COARSE, INFLUX, f"loading.influx={Q}", f"loading.leak={L}", "run.t_end=150"])
    result = run(params, shared_dir(tmp_path), progress=False)
    assert result.termination == "end time reached"
    t, V, p = columns(result.history, "time", "volume_ratio", "pressure")
    assert np.abs(np.diff(V) - np.diff(t) * (Q - L * p[1:])).max() < 10 * VOLUME_TOLERANCE
    assert p[-1] == pytest.approx(Q / L, rel=1e-4)
    assert hencky(V[-1], params.blastocyst.nu) == pytest.approx(Q / L, rel=5e-4)


@pytest.mark.mpi
def test_expand_collapse_table_is_followed_to_its_tolerance(tmp_path):
    """A measured-style history in hours (expand to 2.2, collapse to 1.3, re-expand to 2.6, collapse to 1.05):
    the run lands on every row, holds V/V0 to the linear interpolation of the table at every step, ends with
    the table, and the elastic sphere's pressure follows the Hencky sphere on the collapses as on the
    expansions (no hysteresis without viscosity)."""
    rows = [(0.0, 1.0), (2.0, 2.2), (3.5, 1.3), (5.0, 2.6), (6.0, 1.05)]  # (t_hours, V/V0)
    table = tmp_path / "cycle.csv"
    table.write_text("t_hours,V/V0\n" + "".join(f"{t},{v}\n" for t, v in rows))
    params = P.load("thick-sphere", [*COARSE, VOLUME, f'loading.volume_table="{table}"'])
    result = run(params, shared_dir(tmp_path) / "run", progress=False)
    assert result.status == "finished" and result.termination == "end of volume table reached"
    t, V, p = columns(result.history, "hours", "volume_ratio", "pressure")
    t_rows, V_rows = np.array(rows).T
    assert all(np.isclose(t, row, rtol=1e-12, atol=1e-12).any() for row in t_rows)
    assert np.abs(V[1:] - np.interp(t[1:], t_rows, V_rows)).max() < 10 * VOLUME_TOLERANCE
    falling = np.diff(V) < 0
    assert falling.sum() > 10 and (~falling).sum() > 10
    keep = V > 1.02
    reference = np.array([hencky(v, params.blastocyst.nu) for v in V[keep]])
    assert np.abs(p[keep] / reference - 1).max() < 5e-4


def test_volume_control_of_case_1_returns_the_pressure_of_the_pressure_controlled_run(tmp_path):
    """Published case 1 (viscous, dynamic, with the zona and contact), coarse 23 x 2, on its rising branch up to
    p = 0.012: the volume history V(t) of the pressure-driven run, prescribed as a volume table, gives back
    the prescribed p = pdot t at every step (the same equilibria, reached from the other side).  Both with full
    Newton (numerics.jacobian_lag = 1) and the residual to fall by 1e-5 (numerics.newton_rtol), whose quadratic
    last iterate lands far below that; with a lag of 2 the two agreed to 2.1e-7, and with the default
    newton_rtol = 1e-3 to 3.6e-7: the order of Newton's own error."""
    out = shared_dir(tmp_path)
    mesh = ["mesh.n_meridian=23", "mesh.n_thickness=2", "numerics.jacobian_lag=1", "numerics.newton_rtol=1e-5"]
    driven = run(P.load("case1", [*mesh, "run.p_end=0.012"]), out / "pressure", progress=False)
    assert driven.termination == "end pressure reached"
    table = out / "volume.csv"
    table.write_text("t,V/V0\n" + "".join(f"{r['time']!r},{r['volume_ratio']!r}\n" for r in driven.history))
    params = P.load("case1", [*mesh, VOLUME, f'loading.volume_table="{table}"'])
    volume = run(params, out / "volume", progress=False)
    assert volume.termination == "end of volume table reached"
    pressure_at = {r["time"]: params.loading.pdot * r["time"] for r in driven.history}
    compared = [(r["pressure"], pressure_at[r["time"]]) for r in volume.history
                if r["time"] in pressure_at and r["time"] > 0]
    assert len(compared) >= 0.9 * len(driven.history)
    assert max(abs(p / q - 1) for p, q in compared) < 1e-7


@pytest.mark.slow
def test_explicit_influx_agrees_with_the_implicit_scheme(tmp_path):
    """The free blastocyst (viscous, rho > 0) pumped at Q = 0.02 against L = 0.5, to t = 3 t_i: the explicit
    scheme's per-step pressure (module docstring of explicit.py) and the implicit bordered solve give the same
    volume to 2e-4 and pressure to 1 %."""
    overrides = [*COARSE, INFLUX, "loading.influx=0.02", "loading.leak=0.5", "run.t_end=3"]
    out = shared_dir(tmp_path)
    ends = {s: run(P.load("free-blastocyst", [*overrides, f"run.scheme={s}"]), out / s, progress=False).history[-1]
            for s in ("implicit", "explicit")}
    assert ends["implicit"]["time"] == ends["explicit"]["time"] == 3.0
    assert ends["explicit"]["volume_ratio"] == pytest.approx(ends["implicit"]["volume_ratio"], rel=2e-4)
    assert ends["explicit"]["pressure"] == pytest.approx(ends["implicit"]["pressure"], rel=1e-2)


@pytest.mark.parametrize("drive", [[VOLUME, "loading.vdot=0.05"], [INFLUX, "loading.influx=0.05",
                                                                      "loading.leak=2"]])
def test_resume_continues_a_volume_driven_run_exactly(tmp_path, drive):
    """The pressure state (the unknown and its rate, the predictor) is checkpointed: a split run equals the whole."""
    out = shared_dir(tmp_path)
    overrides = ["mesh.n_meridian=24", "mesh.n_thickness=2", *drive, "run.t_end=20"]
    whole = run(P.load("free-blastocyst", overrides), out / "whole", progress=False).history
    first = P.load("free-blastocyst", [*overrides, "run.max_steps=7", "run.checkpoint_minutes=1e-5"])
    assert run(first, out / "split", progress=False).termination == "step limit reached"
    same_rows(whole, run(P.load("free-blastocyst", overrides), out / "split", progress=False, resume=True).history)


@pytest.mark.mpi
def test_parallel_pumped_history_equals_serial(tmp_path):
    """The bordered solve's scalars (volume, dot products) are global: two ranks give one rank's history."""
    params = P.load("free-blastocyst", [*COARSE, INFLUX, "loading.influx=0.05", "loading.leak=2", "run.t_end=10"])
    assert_parallel_equals_serial(params, tmp_path, ("time", "pressure", "volume_ratio", "tau1_max"))


def test_explicit_scheme_refuses_a_prescribed_volume_before_any_mesh():
    with pytest.raises(P.ParameterError, match=r"loading.mode = 'volume' .*run.scheme = \"explicit\""):
        P.load("free-blastocyst", [*COARSE, VOLUME, "loading.vdot=0.1", "run.t_end=1", "run.scheme=explicit"])


@pytest.mark.parametrize("overrides, message", [
    (['loading.mode="flow"'], r"loading.mode = 'flow' is out of range: valid is \"pressure\", \"volume\" or \"influx\""),
    ([VOLUME, "run.t_end=5"], r"loading.vdot = 0.0 is out of range: valid is > 0 with"),
    ([VOLUME, "loading.vdot=0.1"], r"run.t_end = inf is out of range"),
    ([VOLUME, "loading.vdot=-0.1", "run.t_end=5"], r"loading.vdot = -0.1 is out of range"),
    ([VOLUME, 'loading.volume_table="/nonexistent.csv"'], r"loading.volume_table = '/nonexistent.csv': no such"),
    (['loading.volume_table="x.csv"'], r"loading.volume_table = 'x.csv' is out of range"),
    ([INFLUX, "run.t_end=5"], r"loading.influx = 0.0 is out of range: valid is > 0"),
    ([INFLUX, "loading.influx=0.1"], r"run.t_end = inf is out of range"),
    ([INFLUX, "loading.influx=0.1", "loading.leak=nan", "run.t_end=5"], r"loading.leak = nan is out of range"),
])
def test_bad_loading_is_refused_in_one_line(overrides, message):
    with pytest.raises(P.ParameterError, match=message) as info:
        P.load("free-blastocyst", overrides)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("text, message", [
    ("time,V/V0\n0,1\n1,2\n", "must include 'V/V0' and one of 't_hours' or 't'"),
    ("t,V/V0\n0,1\n", "1 rows, valid is at least 2"),
    ("t,V/V0\n0,1\n1,x\n", "every row needs numbers"),
    ("t,V/V0\n0,1\n2,1.5\n1,2\n", "times must start at 0 and increase strictly"),
    ("t,V/V0\n0,1.2\n1,2\n", "V/V0 must start at 1"),
    ("t,V/V0\n0,1\n1,-0.5\n", "V/V0 must start at 1 .* and stay > 0"),
    ("t,V/V0\n0,1\n1,inf\n", "not finite"),
])
def test_bad_volume_table_is_refused_before_any_work(tmp_path, text, message):
    table = tmp_path / "table.csv"
    table.write_text(text)
    with pytest.raises(P.ParameterError, match=message) as info:
        P.load("free-blastocyst", [VOLUME, f'loading.volume_table="{table}"'])
    assert "\n" not in str(info.value)
