"""The explicit reference scheme against the implicit one on the same model (docs/model.md section 6)."""

import math

import numpy as np
import pytest
from conftest import shared_dir
from mpi4py import MPI

from hatching_fenicsx import parameters as P
from hatching_fenicsx.simulation.history import pressure_at_volumes
from hatching_fenicsx.simulation.runner import run
from hatching_fenicsx.simulation.simulation import Simulation

# case 2 (viscous medium) on a coarse mesh, loaded 8x faster than published to keep the explicit run short
CASE2 = ["mesh.n_meridian=16", "mesh.n_thickness=1", "loading.pdot=3e-3", "run.volume_end=1.5"]


@pytest.fixture(scope="module")
def explicit_case2(tmp_path_factory):
    out = shared_dir(tmp_path_factory.mktemp("explicit"))
    result = run(P.load("case2", [*CASE2, "run.scheme=explicit"]), out, progress=False)
    assert result.status == "finished" and result.termination == "end volume reached"
    return result


def relative_differences(a, b):
    pa, pb = pressure_at_volumes(a.history), pressure_at_volumes(b.history)
    assert {"1.25", "1.5"} <= set(pa) & set(pb)
    return {v: abs(pa[v] / pb[v] - 1) for v in set(pa) & set(pb)}


def test_implicit_dynamic_agrees_with_explicit(explicit_case2, tmp_path):
    implicit = run(P.load("case2", CASE2), shared_dir(tmp_path), progress=False)
    assert max(relative_differences(implicit, explicit_case2).values()) < 0.02


def test_implicit_quasistatic_agrees_with_explicit(explicit_case2, tmp_path):
    quasi_static = run(P.load("case2", [*CASE2, "numerics.rho=0"]), shared_dir(tmp_path), progress=False)
    assert max(relative_differences(quasi_static, explicit_case2).values()) < 0.03


def test_explicit_energy_balance(explicit_case2):
    """The energy account (schemes/energy.py) closes to 3e-3 of the external work, the springs on the current area
    carrying their work on its change as in the implicit scheme (test_energy.py); the kinetic energy is small."""
    errors = [abs(r["relative_energy_error"]) for r in explicit_case2.history if r["external_work"] > 1e-6]
    assert errors and max(errors) < 3e-3
    last = explicit_case2.history[-1]
    assert 0 < last["kinetic_energy"] < 0.05 * last["stress_work"]


def test_lumped_mass_is_positive_and_conserves_the_total():
    params = P.load("case2", [*CASE2, "run.scheme=explicit"])
    sim = Simulation(params, MPI.COMM_WORLD)
    n = 2 * sim.state.V.dofmap.index_map.size_local
    mass = sim.scheme.mass[:n].reshape(-1, 2)
    g = params.geometry
    th0 = math.radians(P.meshed_theta0(params))
    total = params.numerics.rho * (4 * math.pi / 3 * (g.R_s**3 - g.R_i**3)
                                   + 2 * math.pi / 3 * (g.R_o**3 - g.R_s**3) * (1 + math.cos(th0)))
    assert (mass > 0).all()
    for comp in range(2):
        assert MPI.COMM_WORLD.allreduce(mass[:, comp].sum(), MPI.SUM) == pytest.approx(total, rel=1e-4)


def test_explicit_without_density_is_refused_before_any_mesh():
    with pytest.raises(P.ParameterError, match="numerics.rho"):
        P.load("case2", [*CASE2, "numerics.rho=0", "run.scheme=explicit"])


def test_explicit_step_is_one_residual_assembly(explicit_case2):
    s = explicit_case2.summary
    assert s["residual_assemblies"] == s["steps"] and s["newton_iterations"] == 0
    assert np.isfinite([r["volume_ratio"] for r in explicit_case2.history]).all()


def test_explicit_step_recomputes_the_forces_when_a_contact_pairing_left_its_window():
    """The blastocyst slides along the zona in increments of 0.0225 rad up to 0.45 rad (4.6 facets; its windows
    hold four on each side), pressed up to 0.02 R_i into it, its candidates fixed at rest: some pairing leaves its
    window on the way, and there the stale windows give other spring forces; the explicit step from that state
    re-fixes the candidates and gives exactly the step taken with them fixed at that state."""
    sim = Simulation(P.load("case2", ["mesh.n_meridian=32", *CASE2[1:], "run.scheme=explicit", "numerics.element=Q"]),
                     MPI.COMM_WORLD)
    state, itf, scheme = sim.state, sim.interface, sim.scheme
    X = state.V.tabulate_dof_coordinates()[:, :2]
    rho, theta = np.hypot(X[:, 0], X[:, 1]), np.arctan2(X[:, 0], X[:, 1])
    blastocyst = np.zeros(len(X), dtype=bool)
    blastocyst[state.V.dofmap.list[state.shell_mesh.cells("blastocyst")].ravel()] = True

    def slid(fraction: float) -> np.ndarray:
        angle = np.where(blastocyst, theta + fraction * 0.45 * np.sin(theta), theta)
        radius = np.where(blastocyst, rho + 0.02 * fraction, rho)
        return (radius[:, None] * np.stack([np.sin(angle), np.cos(angle)], axis=1) - X).ravel()

    def forces(fraction: float) -> np.ndarray:
        b = scheme.b.duplicate()
        b.set(0.0)
        state.u.x.array[:] = slid(fraction)
        itf.add_residual(b, scheme.bcs)
        return b.getArray().copy()

    def slide_with_candidates_at_rest() -> tuple[float, np.ndarray]:
        """(the first fraction of the slide at which a pairing has left its window, the forces there)."""
        state.u.x.array[:] = 0.0
        itf.begin_step()
        for fraction in np.linspace(0.0, 1.0, 21)[1:]:
            b = forces(fraction)
            if itf.pairing_escaped:
                return fraction, b
        raise AssertionError("no pairing left its window")

    def step(fraction: float) -> np.ndarray:
        state.u_n.x.array[:] = slid(fraction)
        dt = scheme.limit_dt(1.0)
        assert scheme.solve_step(dt, dt).converged
        return state.u.x.array.copy()

    escape, stale = slide_with_candidates_at_rest()
    assert escape > 0.5  # the windows held every pairing over the first half of the slide
    state.u.x.array[:] = slid(escape)
    itf.begin_step()
    fresh = forces(escape)
    assert not itf.pairing_escaped
    assert np.linalg.norm(fresh - stale) > 0.01 * np.linalg.norm(fresh)
    refixed_step = step(escape)
    assert slide_with_candidates_at_rest()[0] == escape
    np.testing.assert_array_equal(step(escape), refixed_step)


def test_explicit_stall_is_a_collapse_of_the_stable_step(tmp_path, monkeypatch):
    """The explicit step is the stable step, which shrinks as the mesh deforms: 10 steps advancing t by
    less than numerics.stall_time = 0.01 t_i are no stall there.  The run stalls only once the stable
    step is below STALLED_STABLE_FRACTION of the reference mesh's (set above 1 here to see it end)."""
    from hatching_fenicsx.schemes import explicit

    params = P.load("case2", [*CASE2, "run.scheme=explicit", "numerics.stall_steps=10", "run.max_steps=25"])
    assert 10 * Simulation(params).scheme.reference_stable_dt < params.numerics.stall_time
    assert run(params, tmp_path / "shrinking", progress=False).termination == "step limit reached"
    monkeypatch.setattr(explicit, "STALLED_STABLE_FRACTION", 2.0)
    result = run(params, tmp_path / "collapsed", progress=False)
    assert result.status == "failed" and result.termination.startswith("stalled (10 steps")
    assert "stable step" in result.termination
