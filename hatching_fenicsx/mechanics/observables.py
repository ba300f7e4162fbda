"""Observables shared by every scheme: cavity volume, principal stresses and strains, energies.

All values are global (reduced over MPI ranks) and in normalised units.
"""

from __future__ import annotations

from dataclasses import dataclass

import dolfinx.fem as fem
import numpy as np
import ufl
from mpi4py import MPI

from . import kinematics as kin
from .forms import VirtualWork, body_cells
from .material import log_strain_threshold
from .state import MechanicsState


def in_plane_principal(t: np.ndarray) -> np.ndarray:
    """Principal values of stored (rr, zz, tt, rz) tensors, shape (..., 3): the in-plane pair and the hoop value."""
    mean = 0.5 * (t[..., 0] + t[..., 1])
    radius = np.hypot(0.5 * (t[..., 0] - t[..., 1]), t[..., 3])
    return np.stack([mean - radius, mean + radius, t[..., 2]], axis=-1)


@dataclass
class BodyExtremes:
    """One body's largest tau_1 [E_i^a] (where; over its current E), largest strain, stiffened fraction."""
    tau1: float  #: max principal Kirchhoff stress [E_i^a]
    tau1_ratio: float  #: max of tau_1 / (current E at that point)
    tau1_at: tuple[float, float]  #: reference (R, Z) of the maximum
    eps_max: float  #: max principal logarithmic strain
    stiffened_fraction: float  #: fraction of stress points beyond eps_s


class Observables:
    """Scalar results of a state (volume, energies, tau_1 and strain extremes, escaped fraction), alike on all ranks."""
    def __init__(self, state: MechanicsState, forms: VirtualWork):
        self.state, self.forms = state, forms
        self.comm = state.shell_mesh.comm
        msh = state.shell_mesh.mesh
        self.V0 = forms.reference_cavity_volume()
        self._volume = fem.form(forms.cavity_volume(state.u_n))
        self._trial_volume = fem.form(forms.cavity_volume(state.u))
        p = state.params
        self._kinetic = fem.form(forms.kinetic_energy(max(p.numerics.rho, 0.0), state.v_n))
        F = forms.F(state.u)
        points = state.Q.element.interpolation_points
        self._left_cauchy_green = fem.Expression(kin.stress_components(ufl.dot(F, F.T)), points)
        self._points_X = fem.Expression(ufl.SpatialCoordinate(msh), points)
        n_owned = msh.topology.index_map(2).size_local
        self.cells = {b: body_cells(state, b) for b in forms.bodies}
        self.owned_cells = {b: c[c < n_owned] for b, c in self.cells.items()}
        self.npts = points.shape[0]
        self.reference_points = {b: self._points_X.eval(msh, c).reshape(-1, self.npts, 2)
                                 for b, c in self.owned_cells.items()}
        self._points_x = fem.Expression(ufl.SpatialCoordinate(msh) + state.u, points)
        self._volume_weights = fem.Expression(kin.weight(msh) * abs(ufl.JacobianDeterminant(msh)), points)
        self.point_volumes = {b: self._volume_weights.eval(msh, c).reshape(-1, self.npts)
                              for b, c in self.owned_cells.items()}  # 2 pi R |J|: weights up to the rule's

    def _sum(self, form) -> float:
        return self.comm.allreduce(fem.assemble_scalar(form), MPI.SUM)

    def volume_ratio(self) -> float:
        """V/V0 of the cavity, committed state."""
        return self._sum(self._volume) / self.V0

    def trial_volume_ratio(self) -> float:
        """V/V0 of the cavity in the trial state ``u`` (before a step is committed)."""
        return self._sum(self._trial_volume) / self.V0

    def kinetic_energy(self) -> float:
        """Kinetic energy of the trial state (1/2) int rho v.v 2piR dA [E_i^a R_i^3]."""
        return self._sum(self._kinetic)

    def principal_log_strains(self, body: str) -> np.ndarray:
        """(owned cells, points, 3) principal log strains of the trial state ``u``."""
        msh = self.state.shell_mesh.mesh
        b = self._left_cauchy_green.eval(msh, self.owned_cells[body]).reshape(-1, self.npts, 4)
        return 0.5 * np.log(np.maximum(in_plane_principal(b), 1e-300))

    def stiffening_flags(self, body: str, cells: np.ndarray) -> np.ndarray:
        """0/1 per stress point of ``cells``: the max principal strain of ``u`` (in the body's
        ``strain_measure``) above its eps_s [Eqs. 10, 11]."""
        msh = self.state.shell_mesh.mesh
        b = self._left_cauchy_green.eval(msh, cells).reshape(-1, self.npts, 4)
        eps = 0.5 * np.log(np.maximum(in_plane_principal(b), 1e-300)).max(axis=-1)
        return (eps > log_strain_threshold(getattr(self.state.params, body))).astype(float)

    def current_points(self, body: str) -> np.ndarray:
        """(owned cells, points, 2) current positions of the stress points of ``u``."""
        msh = self.state.shell_mesh.mesh
        return self._points_x.eval(msh, self.owned_cells[body]).reshape(-1, self.npts, 2)

    def escaped_fraction(self) -> float:
        """Fraction of the blastocyst's material volume outside the zona's current outer sphere.

        The sphere is centred on the axis at the zona's mean current z (its rigid
        drift) with radius R_o times the zona's mean radial stretch (current over
        reference distance from that centre, volume-weighted).  Material can only
        get there through the opening, so this is the part that has hatched.
        """
        if "zona" not in self.owned_cells:
            return float("nan")
        comm = self.comm
        xz, wz = self.current_points("zona"), self.point_volumes["zona"]
        Xz = self.reference_points["zona"]
        total_w = comm.allreduce(float(wz.sum()), MPI.SUM)
        z_c = comm.allreduce(float((wz * (xz[..., 1] - Xz[..., 1])).sum()), MPI.SUM) / total_w
        stretch = comm.allreduce(float((wz * np.hypot(xz[..., 0], xz[..., 1] - z_c)
                                        / np.hypot(Xz[..., 0], Xz[..., 1])).sum()), MPI.SUM) / total_w
        radius = self.state.params.geometry.R_o * stretch
        xb, wb = self.current_points("blastocyst"), self.point_volumes["blastocyst"]
        outside = np.hypot(xb[..., 0], xb[..., 1] - z_c) > radius
        return comm.allreduce(float(wb[outside].sum()), MPI.SUM) / comm.allreduce(float(wb.sum()), MPI.SUM)

    def extremes(self, body: str) -> BodyExtremes:
        """Stress and strain extremes of a body in the committed state (after ``commit``: u == u_n)."""
        shell = getattr(self.state.params, body)
        cells = self.owned_cells[body]
        tau = self.state.tau_n.x.array.reshape(-1, self.npts, 4)[cells]
        stiff = self.state.stiff_n.x.array.reshape(-1, self.npts)[cells]
        tau1 = in_plane_principal(tau).max(axis=-1)
        E_point = shell.E_a + stiff * (shell.E_b - shell.E_a)
        eps = self.principal_log_strains(body).max(axis=-1) if len(cells) else np.zeros((0, self.npts))
        local_max = tau1.max() if tau1.size else -np.inf
        local_at = tuple(self.reference_points[body][np.unravel_index(tau1.argmax(), tau1.shape)]) \
            if tau1.size else (np.nan, np.nan)
        gathered = self.comm.allgather((local_max, local_at))
        best = max(gathered, key=lambda item: item[0])
        count = self.comm.allreduce(stiff.size, MPI.SUM)
        return BodyExtremes(
            tau1=float(best[0]),
            tau1_ratio=float(self.comm.allreduce((tau1 / E_point).max() if tau1.size else -np.inf, MPI.MAX)),
            tau1_at=(float(best[1][0]), float(best[1][1])),
            eps_max=float(self.comm.allreduce(eps.max() if eps.size else -np.inf, MPI.MAX)),
            stiffened_fraction=self.comm.allreduce(float(stiff.sum()), MPI.SUM) / max(count, 1),
        )
