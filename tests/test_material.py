"""The stress update at a material point against closed forms (docs/model.md sections 4 and 7)."""

import math

import numpy as np
import pytest

from hatching_fenicsx.mechanics.closed_forms import viscous_membrane_stress
from hatching_fenicsx.mechanics.material import PointDriver, principal_log_strains
from hatching_fenicsx.parameters import Shell

ELASTIC = Shell(E_a=1.0, E_b=1.0, mu_a=math.inf, mu_b=math.inf, nu=0.3)


def shear_errors(steps: int, gamma_max: float = 3.0):
    """Max error of the Jaumann simple-shear solution tau_12 = G sin g, tau_11 = -tau_22 = G (1 - cos g)."""
    G = ELASTIC.E_a / (2 * (1 + ELASTIC.nu))
    driver = PointDriver(ELASTIC)
    err = 0.0
    for k in range(1, steps + 1):
        g = gamma_max * k / steps
        F = np.eye(3)
        F[0, 1] = g
        tau = driver.step(F, 1.0)
        exact = G * np.array([math.sin(g), 1 - math.cos(g), -(1 - math.cos(g))])
        err = max(err, np.abs(np.array([tau[0, 1], tau[0, 0], tau[1, 1]]) - exact).max() / G)
    return err


def test_elastic_simple_shear_matches_jaumann_closed_form():
    err_300, err_600 = shear_errors(300), shear_errors(600)
    assert err_300 < 1e-3
    assert err_300 / err_600 == pytest.approx(4.0, rel=0.1)  # second order in the increment


@pytest.mark.parametrize("dt_over_tc", [0.01, 0.1, 1.0])
def test_viscous_membrane_equal_biaxial_eq24(dt_over_tc):
    """sigma(t) = 3 mu eps_dot (1 - exp(-t/t_c)) [Eq. 24], incompressible equal-biaxial stretching."""
    E, mu = 1.0, 2.0 / 3.0
    shell = Shell(E_a=E, E_b=E, mu_a=mu, mu_b=mu, nu=0.49999)
    t_c = 3 * mu / (2 * E)
    eps_rate = 0.05 / t_c  # reaches eps = 0.25 at t = 5 t_c
    dt = dt_over_tc * t_c
    driver = PointDriver(shell)
    worst, t = 0.0, 0.0
    while t < 5 * t_c - 1e-12:
        t += dt
        lam = math.exp(eps_rate * t)
        tau = driver.step(np.diag([lam, lam, lam**-2]), dt)
        sigma = tau[0, 0] - tau[2, 2]  # membrane stress: thickness stress removed by incompressibility
        exact = viscous_membrane_stress(t, eps_rate, mu, E)
        worst = max(worst, abs(sigma - exact) / (3 * mu * eps_rate))
    assert worst < 1e-3


@pytest.mark.parametrize("mu", [math.inf, 0.5])
def test_pure_volumetric_response(mu):
    """tr tau = 3 K ln J for a spherical history, elastic or viscous (no deviator arises)."""
    shell = Shell(E_a=2.0, E_b=2.0, mu_a=mu, mu_b=mu, nu=0.45)
    K = shell.E_a / (3 * (1 - 2 * shell.nu))
    driver = PointDriver(shell)
    for lam in np.linspace(1.0, 1.6, 7)[1:]:
        tau = driver.step(lam * np.eye(3), 0.3)
        assert np.trace(tau) == pytest.approx(3 * K * math.log(lam**3), rel=1e-12)
        assert np.abs(tau - np.trace(tau) / 3 * np.eye(3)).max() < 1e-12


def rotated_invariants(steps: int, rotate: bool) -> np.ndarray:
    shell = Shell(E_a=1.0, E_b=1.0, mu_a=2 / 3, mu_b=2 / 3, nu=0.45)
    driver = PointDriver(shell)
    for k in range(1, steps + 1):
        t = 3.0 * k / steps
        F = np.array([[1 + 0.3 * t, 0.5 * t, 0], [0.1 * t, 1 - 0.1 * t, 0], [0, 0, 1 + 0.2 * t]])
        if rotate:  # superposed rigid rotation of 1.3 rad per time unit in the meridian plane
            a = 1.3 * t
            F = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]]) @ F
        tau = driver.step(F, 3.0 / steps)
    return np.linalg.eigvalsh(tau)


def test_superposed_rotation_leaves_invariants_unchanged():
    """The midpoint (Hughes-Winget) update is objective up to its second-order error, which vanishes."""
    diffs = []
    for n in (200, 400):
        plain = rotated_invariants(n, rotate=False)
        diffs.append(np.abs(rotated_invariants(n, rotate=True) - plain).max() / np.abs(plain).max())
    assert diffs[0] < 1e-4
    assert diffs[0] / diffs[1] > 3.5


def test_pure_rigid_rotation_rotates_stress_exactly():
    shell = Shell(E_a=1.0, E_b=1.0, mu_a=math.inf, mu_b=math.inf, nu=0.3)
    driver = PointDriver(shell)
    F0 = np.diag([1.2, 0.9, 1.1])
    tau0 = driver.step(F0, 1.0).copy()
    a = 0.7
    Q = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    tau1 = driver.step(Q @ F0, 1.0)
    assert np.allclose(tau1, Q @ tau0 @ Q.T, atol=1e-13)


#: the measures of Eqs. 10-11, each written from the principal stretch
STRAIN_OF_STRETCH = {"log": np.log, "nominal": lambda lam: lam - 1.0, "green": lambda lam: 0.5 * (lam**2 - 1.0)}


@pytest.mark.parametrize("measure", sorted(STRAIN_OF_STRETCH))
def test_stiffening_switch_changes_the_rate_not_the_stress(measure):
    """Equal triaxial stretch through eps_s = 0.1 in each strain measure: tr tau = 3K ln J with K_a until
    the step that starts beyond eps_s, K_b from there on (lagged switch), continuous in between."""
    shell = Shell(E_a=1.0, E_b=3.0, mu_a=math.inf, mu_b=math.inf, eps_s=0.1, nu=0.3, strain_measure=measure)
    driver = PointDriver(shell)
    K_a, K_b = 1.0 / (3 * 0.4), 3.0 / (3 * 0.4)
    stretches = np.exp(np.linspace(0, 0.2, 41))[1:]
    for lam in stretches:
        tau = driver.step(lam * np.eye(3), 1.0)
    # lagged switch: every step that starts beyond eps_s uses K_b
    eps = np.log(stretches)
    measured = STRAIN_OF_STRETCH[measure](np.concatenate([[1.0], stretches[:-1]]))
    n_a = int(np.sum(measured <= 0.1))
    assert 0 < n_a < len(stretches)
    increments = np.diff(np.concatenate([[0.0], 3 * eps]))
    expected = 3 * (K_a * increments[:n_a].sum() + K_b * increments[n_a:].sum())
    assert np.trace(tau) == pytest.approx(expected, rel=1e-12)
    assert principal_log_strains(driver.F)[-1] == pytest.approx(0.2)


@pytest.mark.parametrize("rule, modulus", [("reversible", 1.0), ("permanent", 3.0)])
def test_unloading_below_the_stiffening_strain(rule, modulus):
    """Stretched beyond eps_s and brought back below it, an elastic point unloads with E_a if the switch is
    reversible and with E_b if it is permanent: the stress increment of a small isochoric step is
    proportional to E (the same kinematics, the same state otherwise)."""
    def isochoric(lam):
        return np.diag([lam, lam**-0.5, lam**-0.5])

    increments = {}
    for E_a, key in ((1.0, "a"), (3.0, "b"), (1.0, rule)):  # E_a alone; 3 E_a alone; E_a stiffening to 3 E_a
        shell = Shell(E_a=E_a, E_b=3.0, mu_a=math.inf, mu_b=math.inf, eps_s=0.3 if key == rule else math.inf,
                      nu=0.45, stiffening=rule)
        driver = PointDriver(shell)
        for lam in (1.2, 1.4, 1.5, 1.2, 1.15):  # beyond 1.3 (nominal 0.3), then back below it
            before = driver.tau.copy()
            driver.step(isochoric(lam), 0.1)
        increments[key] = driver.tau[0, 0] - before[0, 0]
    assert increments["b"] == pytest.approx(3 * increments["a"], rel=1e-12)  # no spin: the increment is 2G D'
    assert increments[rule] == pytest.approx(modulus * increments["a"], rel=1e-12)
