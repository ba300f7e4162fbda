"""The stress-triggered leak valve (mechanics/valve.py, docs/model.md §9) on the closed elastic sphere (the
thick-sphere preset, no zona): its cycle times against the lumped ODE dV/dt = Q - L p(V) with the FE's own
p(V), their convergence with the step, the volume balance of every step, the switch on its crossing, a run split
inside a cycle, both schemes, and the parameters' checks."""

import json

import numpy as np
import pytest
from conftest import shared_dir
from test_resume import same_rows

from hatching_fenicsx import parameters as P
from hatching_fenicsx.schemes.bordered import VOLUME_TOLERANCE
from hatching_fenicsx.simulation.runner import run
from hatching_fenicsx.simulation.simulation import LANDING_TOLERANCE

COARSE = ["mesh.n_meridian=16", "mesh.n_thickness=2"]
#: pumped at Q [V0/t_i] against L sealed and L_open open [V0/(E_i^a t_i)]; opens at tau_1 = STRESS [E_i^a]
#: (V/V0 = 1.74 on this mesh, p = 0.068: Q - L p > 0), seals once V/V0 - 1 has fallen to COLLAPSE_TO x its value
#: at the opening (V/V0 = 1.55, p = 0.058: Q - L_open p < 0, and the open valve's steady state p = Q/L_open = 0.01
#: lies below it)
Q, L, L_OPEN, STRESS, COLLAPSE_TO = 0.05, 0.2, 5.0, 0.3, 0.75
VALVE = ['loading.mode="influx"', f"loading.influx={Q}", f"loading.leak={L}", f"loading.collapse_stress={STRESS}",
         f"loading.leak_open={L_OPEN}", f"loading.collapse_to={COLLAPSE_TO}"]
#: just past the second sealing (the lumped ODE: openings at 17.97 and 23.62 t_i, sealings 0.67 t_i later)
TWO_CYCLES = "run.t_end=25"


def fixed_steps(h: float) -> list[str]:
    """Steps of h [t_i] wherever the run does not land on a time or a level (the error control loose)."""
    return [f"numerics.dt_initial={h}", f"numerics.dt_max={h}", "numerics.error_tolerance=0.1"]


@pytest.fixture(scope="module")
def sphere_curves(tmp_path_factory):
    """(V/V0, p [E_i^a], max tau_1 of the blastocyst [E_i^a]) of the FE's closed elastic sphere on the same mesh,
    from a volume-driven run V/V0 = 1 + 0.05 t to 2 in steps of 0.1 t_i (elastic: p and tau_1 are functions of
    V alone)."""
    out = shared_dir(tmp_path_factory.mktemp("volume_driven"))
    params = P.load("thick-sphere", [*COARSE, 'loading.mode="volume"', "loading.vdot=0.05", "run.t_end=20",
                                     "numerics.dt_initial=0.1", "numerics.dt_max=0.1"])
    rows = run(params, out, progress=False).history
    V, p, tau1 = (np.array([r[k] for r in rows]) for k in ("volume_ratio", "pressure", "tau1_blastocyst"))
    assert np.all(np.diff(V) > 0) and np.all(np.diff(tau1) > 0)
    return V, p, tau1


def lumped_switch_times(curves, cycles: int) -> list[float]:
    """The open and close times [t_i] of the lumped ODE dV/dt = Q - L p(V), p(V) linear between the rows of
    ``curves``: each phase's duration is int dV / (Q - L p(V)) between its end volumes (composite 20-point
    Gauss-Legendre), the first from the sphere's initial volume; sealed at V/V0 - 1 = COLLAPSE_TO (V_open/V0 - 1)."""
    V_table, p_table, tau1_table = curves
    nodes, weights = np.polynomial.legendre.leggauss(20)

    def duration(start: float, end: float, leak: float) -> float:
        edges = np.linspace(start, end, 81)
        total = 0.0
        for a, b in zip(edges, edges[1:]):
            V = 0.5 * (b - a) * nodes + 0.5 * (a + b)
            total += 0.5 * (b - a) * np.sum(weights / (Q - leak * np.interp(V, V_table, p_table)))
        return total

    V_open = float(np.interp(STRESS, tau1_table, V_table))
    V_close = 1 + COLLAPSE_TO * (V_open - 1)
    first, opened, sealed = (duration(V_table[0], V_open, L), duration(V_open, V_close, L_OPEN),
                             duration(V_close, V_open, L))
    times = []
    for k in range(cycles):
        times += [first + k * (opened + sealed), first + k * (opened + sealed) + opened]
    return times


def switch_times(result) -> list[float]:
    """The run's open and close times [t_i], in order (summary.json's valve_cycles)."""
    return [t for c in result.summary["valve_cycles"] for t in (c["open_time"], c["close_time"]) if t is not None]


def leaks(rows) -> np.ndarray:
    """The leak conductance of each row's valve state [V0/(E_i^a t_i)]."""
    return np.where(np.array([r["valve_open"] for r in rows]) == 1, L_OPEN, L)


def assert_switches_land_on_their_crossings(result) -> None:
    """Every opening at tau_1 = collapse_stress and every sealing at V/V0 - 1 = collapse_to (V_open/V0 - 1), each
    reached from below to the landing tolerance (simulation.py)."""
    for c in result.summary["valve_cycles"]:
        assert 0 <= c["open_stress"] / STRESS - 1 <= LANDING_TOLERANCE
        if c["close_time"] is not None:
            assert 0 <= 1 - (c["close_volume_ratio"] - 1) / (COLLAPSE_TO * (c["open_volume_ratio"] - 1)) \
                <= LANDING_TOLERANCE


@pytest.mark.mpi
def test_cycle_times_follow_the_lumped_ode_and_every_step_balances_the_volume(tmp_path, sphere_curves):
    """Three cycles at the default error control: every open and close time is the lumped ODE's with the FE's
    own p(V) within 2 % (measured 0.60 to 0.70 %: backward Euler's first-order error, see the next test); every
    step obeys V_{n+1} - V_n = dt (Q - L p_{n+1}) with the leak of the valve's state at its start; the switches
    land on their crossings; history.csv's leak_flow is L p; summary.json holds the cycles."""
    out = shared_dir(tmp_path)
    result = run(P.load("thick-sphere", [*COARSE, *VALVE, "run.t_end=32"]), out, progress=False)
    assert result.termination == "end time reached"
    fe, lumped = switch_times(result), lumped_switch_times(sphere_curves, 3)
    assert len(fe) == 6
    assert np.abs(np.array(fe) / lumped - 1).max() < 0.02
    rows = result.history
    t, V, p = (np.array([r[k] for r in rows]) for k in ("time", "volume_ratio", "pressure"))
    leak = leaks(rows)
    assert np.abs(np.diff(V) - np.diff(t) * (Q - leak[:-1] * p[1:])).max() < 10 * VOLUME_TOLERANCE
    assert np.allclose([r["leak_flow"] for r in rows], leak * p, rtol=1e-14, atol=0)
    assert_switches_land_on_their_crossings(result)
    assert json.loads((out / "summary.json").read_text())["valve_cycles"] == result.summary["valve_cycles"]


def test_switch_times_converge_with_the_step_to_the_lumped_ode(tmp_path, sphere_curves):
    """Fixed steps h = 0.4, 0.2, 0.1 t_i over two cycles: the switch times' distance to the lumped ODE falls as h
    (backward Euler; by a factor 1.6 to 2.4 each halving, measured 1.8 to 2.0), and the Richardson limit
    2 t(h/2) - t(h) of the two finest is the ODE's to 5e-4 (measured 2.8e-4): the times converge, to the lumped
    model's, independently of where the steps fall."""
    lumped = np.array(lumped_switch_times(sphere_curves, 2))
    times = {}
    for h in (0.4, 0.2, 0.1):
        result = run(P.load("thick-sphere", [*COARSE, *VALVE, TWO_CYCLES, *fixed_steps(h)]), tmp_path / f"{h}",
                     progress=False)
        assert_switches_land_on_their_crossings(result)
        times[h] = np.array(switch_times(result))
        assert len(times[h]) == 4
    errors = {h: np.abs(t - lumped) for h, t in times.items()}
    assert np.all((1.6 < errors[0.4] / errors[0.2]) & (errors[0.4] / errors[0.2] < 2.4))
    assert np.all((1.6 < errors[0.2] / errors[0.1]) & (errors[0.2] / errors[0.1] < 2.4))
    assert np.abs((2 * times[0.1] - times[0.2]) / lumped - 1).max() < 5e-4


def test_open_time_seals_the_valve_on_time_at_the_lumped_odes_volume(tmp_path, sphere_curves):
    """loading.open_time = 0.4 t_i, shorter than the 0.67 t_i the cavity takes to fall to its sealing volume: each
    opening lasts 0.4 t_i to the landing tolerance, and the volume it seals at is the lumped ODE's after 0.4 t_i
    open from the same V_open (RK4 on dV/dt = Q - L_open p(V), 400 steps) within 2 % of the volume lost
    (measured 0.71 %)."""
    result = run(P.load("thick-sphere", [*COARSE, *VALVE, "loading.open_time=0.4", TWO_CYCLES]), tmp_path,
                 progress=False)
    cycles = result.summary["valve_cycles"]
    assert len(cycles) == 2
    V_table, p_table, _ = sphere_curves

    def rate(V):
        return Q - L_OPEN * np.interp(V, V_table, p_table)

    for c in cycles:
        assert abs((c["close_time"] - c["open_time"]) / 0.4 - 1) <= LANDING_TOLERANCE
        V, h = c["open_volume_ratio"], 0.4 / 400
        for _ in range(400):
            k1 = rate(V)
            k2 = rate(V + 0.5 * h * k1)
            k3 = rate(V + 0.5 * h * k2)
            V += h * (k1 + 2 * k2 + 2 * k3 + rate(V + h * k3)) / 6
        lost_fe, lost_ode = c["open_volume_ratio"] - c["close_volume_ratio"], c["open_volume_ratio"] - V
        assert lost_fe == pytest.approx(lost_ode, rel=0.02)


def test_a_run_split_inside_a_cycle_equals_the_whole(tmp_path):
    """Stopped at a step while the valve is open (its opening volume and the cycle so far in the checkpoint),
    then resumed: the same history, valve column included, and the same cycles as the uninterrupted run."""
    overrides = [*COARSE, *VALVE, "run.t_end=24"]
    whole = run(P.load("thick-sphere", overrides), tmp_path / "whole", progress=False)
    open_steps = [r["step"] for r in whole.history if r["valve_open"] == 1]
    stop = open_steps[len(open_steps) // 2]
    first = P.load("thick-sphere", [*overrides, f"run.max_steps={stop}"])
    assert run(first, tmp_path / "split", progress=False).termination == "step limit reached"
    resumed = run(P.load("thick-sphere", overrides), tmp_path / "split", progress=False, resume=True)
    same_rows(whole.history, resumed.history)
    assert [r["valve_open"] for r in resumed.history] == [r["valve_open"] for r in whole.history]
    assert resumed.summary["valve_cycles"] == whole.summary["valve_cycles"]
    assert (tmp_path / "split" / "history.csv").read_text() == (tmp_path / "whole" / "history.csv").read_text()


@pytest.mark.parametrize("overrides, message", [
    (["loading.collapse_stress=0"], r"loading.collapse_stress = 0.0 is out of range: valid is > 0 E_i\^a"),
    (["loading.collapse_stress=nan"], r"loading.collapse_stress = nan is out of range"),
    (["loading.collapse_stress=0.3", "loading.leak_open=5"],
     r"loading.collapse_stress = 0.3 is out of range: valid is inf \(no valve\) unless loading.mode = \"influx\""),
    ([*VALVE[:4], "loading.leak_open=0.2"], r"loading.leak_open = 0.2 is out of range: valid is finite and > "
                                            r"loading.leak = 0.2"),
    ([*VALVE[:4], "loading.leak_open=inf"], r"loading.leak_open = inf is out of range"),
    ([*VALVE, "loading.collapse_to=1"], r"loading.collapse_to = 1.0 is out of range: valid is 0 < collapse_to < 1"),
    ([*VALVE, "loading.collapse_to=0"], r"loading.collapse_to = 0.0 is out of range"),
    ([*VALVE, "loading.open_time=0"], r"loading.open_time = 0.0 is out of range: valid is > 0 t_i"),
])
def test_bad_valve_parameters_are_refused_in_one_line(overrides, message):
    with pytest.raises(P.ParameterError, match=message) as info:
        P.load("thick-sphere", [*overrides, "run.t_end=10"])
    assert "\n" not in str(info.value)


@pytest.mark.slow
def test_explicit_cycles_agree_with_the_implicit_scheme(tmp_path):
    """The free blastocyst (viscous, rho > 0) pumped at Q = 0.05 against L = 0.5, its valve opening at tau_1 =
    0.015 into L_open = 50 and sealing at 0.7 of its excess volume, to t = 1.28 t_i: the explicit scheme (central
    differences, the pressure of each step from the influx law with the valve's leak) and the implicit one
    (error tolerance 1e-5 R_i: with the default 1e-3 its close time is 2 % later, with 1e-4 1 %, converging
    on the explicit one's) open, seal and open again (the surge as the outflow stops) at the same times to 2 %
    (measured 0.68, 0.80, 0.67 %), each switch landing on its crossing."""
    overrides = [*COARSE, 'loading.mode="influx"', "loading.influx=0.05", "loading.leak=0.5",
                 "loading.collapse_stress=0.015", "loading.leak_open=50", "loading.collapse_to=0.7",
                 "run.t_end=1.28"]
    times = {}
    for scheme, extra in (("implicit", ["numerics.error_tolerance=1e-5"]), ("explicit", [])):
        result = run(P.load("free-blastocyst", [*overrides, *extra, f"run.scheme={scheme}"]), tmp_path / scheme,
                     progress=False)
        assert result.termination == "end time reached"
        cycles = result.summary["valve_cycles"]
        for c in cycles:
            assert 0 <= c["open_stress"] / 0.015 - 1 <= LANDING_TOLERANCE
        excess = 0.7 * (cycles[0]["open_volume_ratio"] - 1)
        assert 0 <= 1 - (cycles[0]["close_volume_ratio"] - 1) / excess <= LANDING_TOLERANCE
        times[scheme] = np.array(switch_times(result))
        assert len(times[scheme]) == 3
    assert np.abs(times["explicit"] / times["implicit"] - 1).max() < 0.02
