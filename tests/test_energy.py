"""The energy account of history.csv (schemes/energy.py): its balance closes in both schemes, term by term."""

import numpy as np
import pytest
from conftest import assert_parallel_equals_serial, shared_dir

from hatching_fenicsx import parameters as P
from hatching_fenicsx.simulation.history import ENERGY_COLUMNS
from hatching_fenicsx.simulation.runner import run

COARSE = ["mesh.n_meridian=16", "mesh.n_thickness=2"]
#: a dynamic elastic sphere without medium, loaded fast enough to vibrate: its energy goes into stress work,
#: kinetic energy and the Newmark scheme's numerical damping only
ELASTIC = ["numerics.rho=9.14e-3", "loading.pdot=0.02", "run.t_end=1"]


def history(tmp_path, name, preset, overrides):
    result = run(P.load(preset, [*COARSE, *overrides]), shared_dir(tmp_path) / name, progress=False)
    assert result.status == "finished"
    return result.history


def fixed_step(dt: float) -> list[str]:
    return [f"numerics.dt_max={dt}", f"numerics.dt_initial={dt}"]


def column(rows, key):
    return np.array([r[key] for r in rows])


def test_elastic_sphere_closes_its_balance_at_second_order_with_the_newmark_dissipation(tmp_path):
    """Elastic (mu = inf), no medium: no viscous or medium dissipation.  The balance closes to 1e-4 of the
    external work, its error falls at second order in dt (the works are trapezoidal in time), while Newmark's
    gamma = 0.6 dissipates more than ten times that error: the balance would not close without its formula."""
    coarse, fine = (history(tmp_path, f"dt{dt}", "thick-sphere", [*ELASTIC, *fixed_step(dt)])
                    for dt in (0.025, 0.0125))
    for rows in (coarse, fine):
        assert set(ENERGY_COLUMNS) <= set(rows[-1])
        assert (column(rows, "viscous_dissipation") == 0).all() and (column(rows, "medium_dissipation") == 0).all()
        assert (column(rows, "stored_energy") == column(rows, "stress_work")).all()
    last_coarse, last = coarse[-1], fine[-1]
    assert abs(last["relative_energy_error"]) < 1e-4
    assert abs(last_coarse["energy_error"]) > 3 * abs(last["energy_error"])
    assert last["numerical_dissipation"] > 10 * abs(last["energy_error"])
    assert last["kinetic_energy"] > 0 and last["stress_work"] > 0


def test_viscous_blastocyst_dissipates_and_closes_its_balance_at_second_order(tmp_path):
    """Case-1 material in the medium (viscous law, drag, inertia) to V/V0 ~ 2.3: the viscous dissipation
    tau':tau'/mu is positive and grows, the stored part stays positive, and the balance closes to 1e-4 of the
    external work at dt = 0.25 t_i with an error falling at second order in dt."""
    coarse, fine = (history(tmp_path, f"dt{dt}", "free-blastocyst", ["run.t_end=24", *fixed_step(dt)])
                    for dt in (0.5, 0.25))
    viscous = column(fine, "viscous_dissipation")
    assert viscous[-1] > 0 and (np.diff(viscous) >= 0).all()
    assert (column(fine, "stored_energy")[1:] > 0).all()
    assert column(fine, "medium_dissipation")[-1] > 0
    assert abs(fine[-1]["relative_energy_error"]) < 1e-4
    assert abs(coarse[-1]["energy_error"]) > 3 * abs(fine[-1]["energy_error"])


def test_explicit_scheme_books_the_same_account_and_agrees_with_the_implicit(tmp_path):
    """Central differences on the viscous blastocyst: the same columns, no numerical dissipation, the balance
    closed to 1e-4 once the kinetic energy's half-step lag behind the works (~dt/2t of them) is below it, and the
    same energies as the implicit scheme's (1 %; the kinetic energy, lumped and at the half step, 5 %)."""
    overrides = ["loading.pdot=0.02", "run.t_end=0.5", *fixed_step(0.0125)]
    explicit = history(tmp_path, "explicit", "free-blastocyst", [*overrides, "run.scheme=explicit"])
    implicit = history(tmp_path, "implicit", "free-blastocyst", overrides)
    assert (column(explicit, "numerical_dissipation") == 0).all()
    later = [r for r in explicit if r["time"] >= 0.2]
    assert later and max(abs(r["relative_energy_error"]) for r in later) < 1e-4
    for key in ("external_work", "stress_work", "viscous_dissipation", "medium_dissipation"):
        assert explicit[-1][key] == pytest.approx(implicit[-1][key], rel=0.01), key
    assert explicit[-1]["kinetic_energy"] == pytest.approx(implicit[-1]["kinetic_energy"], rel=0.05)


@pytest.mark.parametrize("area", ["reference", "current"])
def test_springs_energy_closes_the_balance_of_the_two_shells(tmp_path, area):
    """Case 2 (coarse, loaded 8x faster): the springs store energy, and on the reference area, where their forces
    are its gradient, the balance closes to 1e-3 of the external work; on the current area (Eq. 4, the default)
    it also carries their work on the change of that area, int 1/2 (K/delta_n) phi g^2 d(dS): to 3e-3."""
    rows = history(tmp_path, area, "case2", ["mesh.n_thickness=1", "loading.pdot=3e-3", "run.volume_end=1.5",
                                             f"contact.area={area}"])
    assert column(rows, "spring_energy")[-1] > 0
    worst = max(abs(r["relative_energy_error"]) for r in rows if r["external_work"] > 1e-6)
    assert worst < (1e-3 if area == "reference" else 3e-3)


@pytest.mark.mpi
def test_parallel_energies_equal_serial(tmp_path):
    """The energy account of case 2 (springs included) on all ranks equals the one of each rank alone (the
    relative error is NaN before any work is done)."""
    params = P.load("case2", ["mesh.n_meridian=16", "mesh.n_thickness=1", "loading.pdot=3e-3", "run.t_end=4"])
    assert_parallel_equals_serial(params, tmp_path, [c for c in ENERGY_COLUMNS if c != "relative_energy_error"])
