"""Observables shared by every scheme: cavity volume, energies, tau_1 and strain extremes, the escaped fraction.

All values are global (reduced over MPI ranks) and in normalised units.
"""

from __future__ import annotations

from dataclasses import dataclass

import dolfinx.fem as fem
import numpy as np
import ufl
from mpi4py import MPI

from . import kinematics as kin
from .forms import VirtualWork
from .state import MechanicsState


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
        self.stress_points = sp = state.stress_points
        self.comm = state.shell_mesh.comm
        msh = state.shell_mesh.mesh
        self.V0 = forms.reference_cavity_volume()
        self._volume = fem.form(forms.cavity_volume(state.u_n))
        self._trial_volume = fem.form(forms.cavity_volume(state.u))
        p = state.params
        self._kinetic = fem.form(forms.kinetic_energy(max(p.numerics.rho, 0.0), state.v_n))
        self._points_X = fem.Expression(ufl.SpatialCoordinate(msh), sp.points)
        #: body -> (owned cells, points, 2) reference positions (R, Z) of the stress points [R_i]
        self.reference_points = {b: self._points_X.eval(msh, c).reshape(-1, sp.npts, 2)
                                 for b, c in sp.owned_cells.items()}
        self._points_x = fem.Expression(ufl.SpatialCoordinate(msh) + state.u, sp.points)
        self._volume_weights = fem.Expression(kin.weight(msh) * abs(ufl.JacobianDeterminant(msh)), sp.points)
        self.point_volumes = {b: self._volume_weights.eval(msh, c).reshape(-1, sp.npts)
                              for b, c in sp.owned_cells.items()}  # 2 pi R |J|: weights up to the rule's

    def _sum(self, form) -> float:
        return self.comm.allreduce(fem.assemble_scalar(form), MPI.SUM)

    def volume(self) -> float:
        """V of the cavity in the committed state ``u_n`` [R_i^3]."""
        return self._sum(self._volume)

    def volume_ratio(self) -> float:
        """V/V0 of the cavity, committed state."""
        return self.volume() / self.V0

    def trial_volume(self) -> float:
        """V of the cavity in the trial state ``u`` (before a step is committed) [R_i^3]."""
        return self._sum(self._trial_volume)

    def trial_volume_ratio(self) -> float:
        """V/V0 of the cavity in the trial state ``u`` (before a step is committed)."""
        return self.trial_volume() / self.V0

    def peak_tau1(self, body: str) -> float:
        """The largest tau_1 over the stress points of ``body`` in the committed state [E_i^a]."""
        return self._global_max(self.stress_points.tau1(self.stress_points.owned_cells[body]))

    def trial_peak_tau1(self, body: str) -> float:
        """The largest tau_1 over the stress points of ``body`` in the trial state tau_{n+1}(u) [E_i^a]."""
        return self._global_max(self.stress_points.trial_tau1(body, self.stress_points.owned_cells[body]))

    def _global_max(self, values: np.ndarray) -> float:
        return float(self.comm.allreduce(values.max(initial=-np.inf), MPI.MAX))

    def kinetic_energy(self) -> float:
        """Kinetic energy of the committed state (1/2) int rho v_n.v_n 2piR dA = 1/2 rho v_n . M v_n with the
        consistent mass M [E_i^a R_i^3]."""
        return self._sum(self._kinetic)

    def current_points(self, body: str) -> np.ndarray:
        """(owned cells, points, 2) current positions of the stress points of ``u``."""
        msh = self.state.shell_mesh.mesh
        sp = self.stress_points
        return self._points_x.eval(msh, sp.owned_cells[body]).reshape(-1, sp.npts, 2)

    def escaped_fraction(self) -> float:
        """Fraction of the blastocyst's material volume outside the zona's current outer sphere.

        The sphere is centred on the axis at the zona's mean current z (its rigid
        drift) with radius R_o times the zona's mean radial stretch (current over
        reference distance from that centre, volume-weighted).  Material can only
        get there through the opening, so this is the part that has hatched.
        """
        if "zona" not in self.stress_points.owned_cells:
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
        """Stress and strain extremes of a body in the committed state (tau_n, the flags, u_n)."""
        sp = self.stress_points
        cells = sp.owned_cells[body]
        tau1 = sp.tau1(cells)
        eps = sp.max_log_strain(cells)
        local_max = tau1.max() if tau1.size else -np.inf
        local_at = tuple(self.reference_points[body][np.unravel_index(tau1.argmax(), tau1.shape)]) \
            if tau1.size else (np.nan, np.nan)
        gathered = self.comm.allgather((local_max, local_at))
        best = max(gathered, key=lambda item: item[0])
        ratio = (tau1 / sp.young_modulus(body, cells)).max() if tau1.size else -np.inf
        return BodyExtremes(
            tau1=float(best[0]),
            tau1_ratio=float(self.comm.allreduce(ratio, MPI.MAX)),
            tau1_at=(float(best[1][0]), float(best[1][1])),
            eps_max=float(self.comm.allreduce(eps.max() if eps.size else -np.inf, MPI.MAX)),
            stiffened_fraction=sp.stiffened_fraction(body),
        )
