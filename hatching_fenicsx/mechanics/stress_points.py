"""The material state at the stress points, and its one owner: spaces, tau_n, stiffening flags, update, commit.

The stress points are the Gauss points of the stress work: ``numerics.stress_points``^2 per cell, the rule of
degree 2 stress_points - 1, the same rule for the quadrature spaces and for the measure ``dx`` of the stress
work.  The Kirchhoff stress lives there as an internal variable:

* ``tau_n``: (rr, zz, theta-theta, rz) of the last accepted step [E_i^a];
* ``stiff_n``: 1 where the stiffened moduli (E_b, mu_b) apply, 0 where (E_a, mu_a) do [Eqs. 10, 11].

Lifecycle of a step:

1. ``set_time_step(dt)``: the step moduli of both branches (a, b) of every shell (the relaxation factors
   depend on dt);
2. ``trial_stress[body]``: tau_{n+1}(u) in UFL [Eq. 9 integrated, ``material.kirchhoff_update``], from the
   committed F_n, tau_n and the branch each point's flag chooses; ``work_increment()`` its work over the step,
   ``viscous_dissipation_increment(dt)`` the part of it the viscous law dissipates.
   Nothing here changes while a step is tried (a rejected step leaves the state as it was);
3. ``commit()`` once a step is accepted, before u_n <- u: tau_n <- tau_{n+1}(u), then the flags from the
   strain of u (the switch below);
4. the committed state as output: stored and principal stresses, tau_1, the max principal log strain, the
   stiffened fraction.

Stiffening switch [Eqs. 10, 11]: a point takes the b moduli while its maximum principal strain eps_mx, in its
shell's ``strain_measure``, exceeds eps_s, i.e. while ln lambda_max > ``material.log_strain_threshold`` (the
measures are stated there).  lambda_max^2 is the largest eigenvalue of b = F F^T; in the meridian plane
b = [[b_rr, b_rz, 0], [b_rz, b_zz, 0], [0, 0, b_tt]], whose eigenvalues are its in-plane pair and b_tt
(``in_plane_principal``).  The switch is lagged: ``commit`` sets the flags from the strain of the accepted step
and they choose the moduli of the next one, which keeps the Newton Jacobian smooth; the stress is continuous
across the switch (only its rate changes).  A shell with eps_s = inf never switches (its flags stay 0).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import basix.ufl
import dolfinx.fem as fem
import numpy as np
import ufl
from mpi4py import MPI

from . import kinematics as kin
from .material import kinematic_increment, kirchhoff_update, log_strain_threshold, shell_moduli, ufl_algebra
from .mesh import ShellMesh
from ..parameters import Parameters


def in_plane_principal(t: np.ndarray) -> np.ndarray:
    """Principal values of stored (rr, zz, tt, rz) tensors, shape (..., 3): the in-plane pair and the hoop value."""
    mean = 0.5 * (t[..., 0] + t[..., 1])
    radius = np.hypot(0.5 * (t[..., 0] - t[..., 1]), t[..., 3])
    return np.stack([mean - radius, mean + radius, t[..., 2]], axis=-1)


class StressPoints:
    """The stress-point state of both shells (module docstring): its spaces and rule, tau_n and the stiffening
    flags, the step moduli, tau_{n+1}(u) and its work, the commit, and the committed state's output values.

    ``u`` is the displacement being solved for, ``u_n`` that of the last accepted step [R_i]; arrays of values
    per point are (cells, points) with the cells' local indices (owned, then ghosts)."""

    def __init__(self, shell_mesh: ShellMesh, params: Parameters, u: fem.Function, u_n: fem.Function):
        msh = shell_mesh.mesh
        self.shell_mesh, self.params = shell_mesh, params
        self.degree = 2 * params.numerics.stress_points - 1  #: degree of the Gauss rule
        cell = msh.basix_cell()
        self.Q = fem.functionspace(msh, basix.ufl.quadrature_element(
            cell, value_shape=(4,), scheme="default", degree=self.degree))  #: the stored stress components
        self.Q_scalar = fem.functionspace(msh, basix.ufl.quadrature_element(
            cell, value_shape=(), scheme="default", degree=self.degree))  #: one value per point
        self.tau_n = fem.Function(self.Q, name="kirchhoff_stress")  #: committed tau (rr, zz, tt, rz) [E_i^a]
        self.stiff_n = fem.Function(self.Q_scalar, name="stiffened")  #: committed flags, 0 or 1
        self.points = self.Q.element.interpolation_points  #: reference coordinates of the points in a cell
        self.npts = self.points.shape[0]  #: points per cell
        self.bodies = shell_mesh.bodies()  #: the bodies the mesh holds
        self.cells = {b: shell_mesh.cells(b) for b in self.bodies}  #: owned and ghost cells per body
        topology = msh.topology.index_map(msh.topology.dim)
        self.owned_cells = {b: c[c < topology.size_local] for b, c in self.cells.items()}
        self.local_cells = np.arange(topology.size_local + topology.num_ghosts, dtype=np.int32)
        self.dx = {b: shell_mesh.dx(b, params.numerics.stress_points) for b in self.bodies}  #: the rule per body
        #: per body: rows (a, b), columns (2G, K, decay, phi) of the step
        self.moduli = {b: fem.Constant(msh, np.zeros((2, 4))) for b in self.bodies}
        #: per body: 1/mu of the branches (a, b) [1 / (E_i^a t_i)] (0: elastic)
        self.inverse_viscosity = {b: fem.Constant(msh, np.array([1.0 / getattr(params, b).mu_a,
                                                                 1.0 / getattr(params, b).mu_b]))
                                  for b in self.bodies}
        self.set_time_step(params.numerics.dt_initial)
        algebra = ufl_algebra()
        F_n, F = kin.deformation_gradient(u_n, msh), kin.deformation_gradient(u, msh)
        self.committed_stress = kin.stress_tensor(self.tau_n)  #: tau_n as a 3x3 UFL tensor [E_i^a]
        #: body -> tau_{n+1}(u), 3x3 UFL [E_i^a]
        self.trial_stress = {b: kirchhoff_update(F_n, F, self.committed_stress, self._step_moduli(b), algebra)
                             for b in self.bodies}
        self._trial_values = {b: fem.Expression(kin.stress_components(self.trial_stress[b]), self.points)
                              for b in self.bodies}
        self._tau_new = fem.Function(self.Q)
        D, _ = kinematic_increment(F_n, F, algebra)
        w = kin.weight(msh)
        self._work = fem.form(sum(ufl.inner(0.5 * (self.committed_stress + self.trial_stress[b]), D) * w * self.dx[b]
                                  for b in self.bodies))
        self._viscous_rate = fem.form(sum(0.5 * (self._dissipation_rate(self.committed_stress, b)
                                                 + self._dissipation_rate(self.trial_stress[b], b)) * w * self.dx[b]
                                          for b in self.bodies))
        self._trial_stretch = fem.Expression(kin.stress_components(ufl.dot(F, F.T)), self.points)  # b = F F^T of u
        self._committed_stretch = fem.Expression(kin.stress_components(ufl.dot(F_n, F_n.T)), self.points)  # of u_n

    @property
    def committed(self) -> list[fem.Function]:
        """The committed fields (tau_n, stiffening flags), in checkpoint order."""
        return [self.tau_n, self.stiff_n]

    # ------------------------------------------------------------ the step
    def set_time_step(self, dt: float) -> None:
        """The step moduli of every shell for a step of ``dt`` [t_i] (both branches: a and b)."""
        for body in self.bodies:
            shell = getattr(self.params, body)
            rows = [shell_moduli(shell, dt, stiff) for stiff in (False, True)]
            self.moduli[body].value[:] = [[m.two_G, m.K, m.decay, m.phi] for m in rows]

    def _step_moduli(self, body: str) -> SimpleNamespace:
        """Moduli of the step at each point (UFL): the a or b row chosen by the lagged stiffening flag."""
        c, s = self.moduli[body], self.stiff_n
        two_G, K, decay, phi = (c[0, i] + s * (c[1, i] - c[0, i]) for i in range(4))
        return SimpleNamespace(two_G=two_G, K=K, decay=decay, phi=phi)

    def _dissipation_rate(self, tau, body: str):
        """tau' : tau' / mu [E_i^a / t_i]: the dissipation rate tau : d_v of Eq. 9 (d_v = tau'/mu), per reference
        volume (tau is the Kirchhoff stress), with mu of the branch the point's flag chooses."""
        c, s = self.inverse_viscosity[body], self.stiff_n
        return ufl.inner(ufl.dev(tau), ufl.dev(tau)) * (c[0] + s * (c[1] - c[0]))

    def viscous_dissipation_increment(self, dt: float) -> float:
        """Viscous dissipation of the trial step of ``dt`` [t_i], dt/2 int (tau'_n:tau'_n + tau'_{n+1}:tau'_{n+1})/mu
        2piR dA [E_i^a R_i^3] (trapezoidal), before ``commit``."""
        return dt * self.shell_mesh.comm.allreduce(fem.assemble_scalar(self._viscous_rate), MPI.SUM)

    def work_increment(self) -> float:
        """Stress work of the trial step, int (tau_n + tau_{n+1})/2 : D 2piR dA [E_i^a R_i^3] (D the Hughes-Winget
        strain increment), before ``commit``."""
        return self.shell_mesh.comm.allreduce(fem.assemble_scalar(self._work), MPI.SUM)

    def commit(self) -> None:
        """tau_n <- tau_{n+1}(u) at every point; then the flags from the strain of u [Eqs. 10, 11] (before
        u_n <- u)."""
        for body, cells in self.cells.items():
            self._tau_new.interpolate(self._trial_values[body], cells0=cells)
        self.tau_n.x.array[:] = self._tau_new.x.array
        flags = self.stiff_n.x.array.reshape(-1, self.npts)
        for body, cells in self.cells.items():
            shell = getattr(self.params, body)
            if len(cells) and math.isfinite(shell.eps_s):
                new = self.stiffening_flags(body, cells)
                flags[cells] = np.maximum(flags[cells], new) if shell.stiffening == "permanent" else new

    def stiffening_flags(self, body: str, cells: np.ndarray) -> np.ndarray:
        """(cells, points) 0/1: whether the max principal strain of ``u``, in the body's ``strain_measure``,
        exceeds its eps_s [Eqs. 10, 11] (module docstring)."""
        eps = self._max_log_strain(self._trial_stretch, cells)
        return (eps > log_strain_threshold(getattr(self.params, body))).astype(float)

    # ------------------------------------------------ the committed state
    def stress_values(self, cells: np.ndarray | None = None) -> np.ndarray:
        """(cells, points, 4) stored components (rr, zz, tt, rz) of tau_n [E_i^a] (a view; all local cells
        without ``cells``)."""
        tau = self.tau_n.x.array.reshape(-1, self.npts, 4)
        return tau if cells is None else tau[cells]

    def principal_stresses(self, cells: np.ndarray | None = None) -> np.ndarray:
        """(cells, points, 3) principal values of tau_n [E_i^a]: the in-plane pair (ascending), then the hoop."""
        return in_plane_principal(self.stress_values(cells))

    def tau1(self, cells: np.ndarray | None = None) -> np.ndarray:
        """(cells, points) tau_1, the max principal Kirchhoff stress of tau_n [E_i^a]."""
        return self.principal_stresses(cells).max(axis=-1)

    def trial_tau1(self, body: str, cells: np.ndarray) -> np.ndarray:
        """(cells, points) tau_1 of the trial stress tau_{n+1}(u) of ``body`` [E_i^a] (before ``commit``)."""
        if not len(cells):
            return np.zeros((0, self.npts))
        tau = self._trial_values[body].eval(self.shell_mesh.mesh, cells).reshape(-1, self.npts, 4)
        return in_plane_principal(tau).max(axis=-1)

    def max_log_strain(self, cells: np.ndarray | None = None) -> np.ndarray:
        """(cells, points) ln lambda_max, the max principal logarithmic strain of ``u_n`` [-]."""
        return self._max_log_strain(self._committed_stretch, self.local_cells if cells is None else cells)

    def _max_log_strain(self, stretch: fem.Expression, cells: np.ndarray) -> np.ndarray:
        if not len(cells):
            return np.zeros((0, self.npts))
        b = stretch.eval(self.shell_mesh.mesh, cells).reshape(-1, self.npts, 4)
        return 0.5 * np.log(np.maximum(in_plane_principal(b), 1e-300)).max(axis=-1)

    def stiffened(self, cells: np.ndarray) -> np.ndarray:
        """(cells, points) the committed stiffening flags, 0 or 1."""
        return self.stiff_n.x.array.reshape(-1, self.npts)[cells]

    def young_modulus(self, body: str, cells: np.ndarray) -> np.ndarray:
        """(cells, points) Young's modulus of the branch each point is on: E_a or E_b of the body [E_i^a]."""
        shell = getattr(self.params, body)
        return shell.E_a + self.stiffened(cells) * (shell.E_b - shell.E_a)

    def stiffened_fraction(self, body: str) -> float:
        """Fraction of the body's stress points on the stiffened branch (all ranks, each point counted once)."""
        comm = self.shell_mesh.comm
        stiff = self.stiffened(self.owned_cells[body])
        count = comm.allreduce(stiff.size, MPI.SUM)
        return comm.allreduce(float(stiff.sum()), MPI.SUM) / max(count, 1)
