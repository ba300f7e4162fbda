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
    """Kinetic energy + drag dissipation + work of the static forces = 0 (discrete central-difference balance)."""
    errors = [abs(r["energy_error"]) for r in explicit_case2.history if r["external_work"] > 1e-6]
    assert errors and max(errors) < 1e-3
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
