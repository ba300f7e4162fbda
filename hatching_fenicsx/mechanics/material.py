"""Hypoelastic-viscous Kirchhoff stress law (docs/model.md §4, Eqs. 6-11) and its incremental update.

Rate form [Eq. 9], with tau' the deviator of the Kirchhoff stress tau and
hat(tau) its Jaumann rate:

    hat(tau)' = 2G (d' - tau'/mu),     tr hat(tau) = 3K tr d,
    2G = E/(1+nu),  K = E/(3(1-2nu)),  relaxation time t_r = mu/(2G).

One step n -> n+1 (``kirchhoff_update``), objective by construction:

* Hughes-Winget midpoint kinematics: L dt ~ (F_{n+1} - F_n) F_{n+1/2}^{-1},
  strain increment D = sym(L dt), spin W = skew(L dt), rotation
  Q = (I - W/2)^{-1} (I + W/2) (exactly orthogonal); the midpoint D is
  rotated by the second half-step, Q_h = (I - W/4)^{-1} (I + W/4), which makes
  the update second-order accurate in rotating flows (e.g. simple shear).
* Deviatoric part integrated exactly for constant d over the step
  (exponential Maxwell relaxation, stable for any dt/t_r):
      tau'_{n+1} = e^{-x} Q tau'_n Q^T + 2G phi(x) Q_h D' Q_h^T,  x = dt/t_r,
      phi(x) = (1 - e^{-x})/x   (x = 0, phi = 1 for mu = inf: elastic).
* Volumetric part with the exact increment of ln J:
      tr tau_{n+1} = tr tau_n + 3K ln(J_{n+1}/J_n),
  so tr tau = 3K ln J whenever K has not changed.

Stiffening [Eqs. 10, 11]: E, mu switch from the *_a to the *_b values at a
material point while its maximum principal strain eps_mx exceeds eps_s (``Shell.stiffening`` "reversible":
back to *_a when it falls below, the equations read literally; "permanent": *_b once beyond).  The
publication does not name the strain measure; ``Shell.strain_measure`` chooses
it.  All three readings are increasing functions of the largest principal
stretch lambda_max, so the switch is a threshold on ln lambda_max
(``log_strain_threshold``):

    nominal: lambda_max - 1 > eps_s      <=>  ln lambda_max > ln(1 + eps_s)
    log:     ln lambda_max > eps_s
    green:   (lambda_max^2 - 1)/2 > eps_s <=>  ln lambda_max > ln(1 + 2 eps_s)/2

The switch is *lagged*: the strain of the last converged step decides the
moduli of the next step (``PointDriver`` here; the stress points of the solver
in stress_points.py).

The update is written once, against a small algebra namespace, and runs on
UFL expressions (the solver: the Jacobian is its exact derivative) or on NumPy
3x3 arrays (``PointDriver``: the material-point tests).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from ..parameters import Shell


@dataclass(frozen=True)
class StepModuli:
    """The constants of one step of one branch (a or b) of the law."""

    two_G: float  #: 2G = E/(1+nu)
    K: float  #: bulk modulus E/(3(1-2nu))
    decay: float  #: e^{-dt/t_r}
    phi: float  #: (1 - e^{-x})/x with x = dt/t_r


def step_moduli(E: float, mu: float, nu: float, dt: float) -> StepModuli:
    """Moduli of a step of length ``dt`` [t_i] for Young's modulus E, viscosity mu (inf: elastic)."""
    two_G = E / (1.0 + nu)
    K = E / (3.0 * (1.0 - 2.0 * nu))
    x = 0.0 if math.isinf(mu) else dt * two_G / mu
    phi = 1.0 if x == 0.0 else -math.expm1(-x) / x
    return StepModuli(two_G, K, math.exp(-x), phi)


def shell_moduli(shell: Shell, dt: float, stiff: bool) -> StepModuli:
    """Moduli of a shell in its small-strain (a) or stiffened (b) state."""
    if stiff:
        return step_moduli(shell.E_b, shell.mu_b, shell.nu, dt)
    return step_moduli(shell.E_a, shell.mu_a, shell.nu, dt)


def log_strain_threshold(shell: Shell) -> float:
    """The stiffening strain eps_s of ``shell`` as a threshold on ln lambda_max [Eqs. 10, 11]."""
    return _LOG_THRESHOLD[shell.strain_measure](shell.eps_s)


#: eps_s of each strain measure as a threshold on ln lambda_max (see the module docstring)
_LOG_THRESHOLD = {"nominal": math.log1p, "log": lambda eps_s: eps_s, "green": lambda eps_s: 0.5 * math.log1p(2 * eps_s)}


def _sym(A, ops):
    return 0.5 * (A + ops.transpose(A))


def _skew(A, ops):
    return 0.5 * (A - ops.transpose(A))


def _dev(A, ops):
    return A - ops.tr(A) / 3.0 * ops.identity


def kinematic_increment(F_n, F_new, ops):
    """Hughes-Winget strain increment D = sym(dF F_mid^{-1}) and spin W = skew(dF F_mid^{-1})."""
    L_dt = ops.dot(F_new - F_n, ops.inv(0.5 * (F_n + F_new)))
    return _sym(L_dt, ops), _skew(L_dt, ops)


def kirchhoff_update(F_n, F_new, tau_n, m, ops):
    """Kirchhoff stress tau_{n+1} from the committed (F_n, tau_n) and the trial F_{n+1}.

    ``m`` has attributes two_G, K, decay, phi (floats or UFL expressions);
    ``ops`` is ``ufl_algebra()`` or ``NUMPY_ALGEBRA``.
    """
    I = ops.identity
    D, W = kinematic_increment(F_n, F_new, ops)
    tau_rot = _rotate(tau_n, _cayley(W, 1.0, ops), ops)  # tau_n rotated to n+1
    D_rot = _rotate(D, _cayley(W, 0.5, ops), ops)  # midpoint D rotated by the second half-step
    mean = ops.tr(tau_n) / 3.0 + m.K * ops.ln(ops.det(F_new) / ops.det(F_n))
    return m.decay * _dev(tau_rot, ops) + m.two_G * m.phi * _dev(D_rot, ops) + mean * I


def _cayley(W, fraction, ops):
    """Orthogonal rotation of ``fraction`` of the step's spin: (I - fW/2)^{-1} (I + fW/2)."""
    I = ops.identity
    return ops.dot(ops.inv(I - 0.5 * fraction * W), I + 0.5 * fraction * W)


def _rotate(A, Q, ops):
    return ops.dot(ops.dot(Q, A), ops.transpose(Q))


NUMPY_ALGEBRA = SimpleNamespace(
    identity=np.eye(3), dot=np.dot, inv=np.linalg.inv, det=np.linalg.det, tr=np.trace,
    transpose=np.transpose, ln=np.log,
)


def ufl_algebra():
    """The same algebra on UFL expressions."""
    import ufl

    return SimpleNamespace(identity=ufl.Identity(3), dot=ufl.dot, inv=ufl.inv, det=ufl.det, tr=ufl.tr,
                           transpose=ufl.transpose, ln=ufl.ln)


def principal_log_strains(F: np.ndarray) -> np.ndarray:
    """Principal logarithmic strains (ascending) of axisymmetric 3x3 F arrays, shape (..., 3)."""
    b = np.einsum("...ij,...kj->...ik", F, F)
    return 0.5 * np.log(np.linalg.eigvalsh(b))


def principal_stresses(tau: np.ndarray) -> np.ndarray:
    """Principal values (ascending) of symmetric 3x3 stress arrays, shape (..., 3)."""
    return np.linalg.eigvalsh(tau)


class PointDriver:
    """The stress update at one material point on a prescribed F(t) history (NumPy).

    >>> driver = PointDriver(shell)
    >>> for F in history: tau = driver.step(F, dt)
    """

    def __init__(self, shell: Shell):
        self.shell = shell
        self.F = np.eye(3)
        self.tau = np.zeros((3, 3))
        self.stiff = False

    def step(self, F_new: np.ndarray, dt: float) -> np.ndarray:
        """One step of size dt [t_i] to the deformation gradient F_new: tau [E_i^a] updated and returned."""
        m = shell_moduli(self.shell, dt, self.stiff)
        self.tau = kirchhoff_update(self.F, F_new, self.tau, m, NUMPY_ALGEBRA)
        self.F = np.array(F_new, dtype=float)
        beyond = bool(principal_log_strains(self.F)[-1] > log_strain_threshold(self.shell))
        self.stiff = beyond or (self.stiff and self.shell.stiffening == "permanent")
        return self.tau
