"""Observables shared by every scheme: cavity volume, energies, tau_1 and strain extremes, the escaped fraction.

All values are global (reduced over MPI ranks) and in normalised units.
"""

from __future__ import annotations

from dataclasses import dataclass

import basix
import dolfinx.fem as fem
import numpy as np
import ufl
from mpi4py import MPI

from . import kinematics as kin
from . import opening
from .forms import VirtualWork
from .state import MechanicsState


#: Gauss points per direction at which the blastocyst's volume is split by the zona's envelope (an indicator
#: function: the rule's points sample it; on the published mesh 4 x 4 meets the closed-form cap of the shell at
#: rest and lifted by 0.3 R_i within 1e-4 of the blastocyst's volume, 2 x 2 within 1e-3: tests/test_opening.py)
ESCAPE_GAUSS_POINTS = 4
#: reference points of a cell whose current positions span the zona's envelope: its 9 nodes (Q2 geometry)
CELL_NODES = np.array([[a, b] for a in (0.0, 0.5, 1.0) for b in (0.0, 0.5, 1.0)])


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
        current = ufl.SpatialCoordinate(msh) + state.u_n
        self._zona_nodes = fem.Expression(current, CELL_NODES)
        self._envelope_cells = self._zona_surface_cells(state)
        gauss, rule_weights = basix.make_quadrature(basix.CellType.quadrilateral, 2 * ESCAPE_GAUSS_POINTS - 1)
        self._blastocyst_x = fem.Expression(current, gauss)
        volume = fem.Expression(kin.weight(msh) * abs(ufl.JacobianDeterminant(msh)), gauss)
        #: (points,) reference volumes 2 pi R |J| w at the blastocyst's points of that rule [R_i^3]
        self._blastocyst_volumes = (volume.eval(msh, sp.owned_cells["blastocyst"]).reshape(-1, len(rule_weights))
                                    * rule_weights).reshape(-1)

    @staticmethod
    def _zona_surface_cells(state: MechanicsState) -> np.ndarray:
        """The zona's owned cells on its outer surface or its rim face: their nodes span its envelope (the
        inner surface lies within)."""
        sm = state.shell_mesh
        topology = sm.mesh.topology
        topology.create_connectivity(1, 2)
        facet_cells = topology.connectivity(1, 2)
        facets = np.concatenate([sm.facets("zona_outer"), sm.facets("opening_rim")])
        cells = np.unique(np.concatenate([facet_cells.links(f) for f in facets])) if len(facets) else facets
        return np.intersect1d(cells, state.stress_points.owned_cells.get("zona", np.zeros(0, np.int32)))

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

    def escaped_fraction(self) -> float:
        """Fraction of the blastocyst's material volume outside the zona's current envelope (opening.py: its
        convex hull, whose top is the plane through the free edge of the opening) in the committed state: the
        part that has passed through the opening.  NaN without a zona."""
        if "zona" not in self.stress_points.owned_cells:
            return float("nan")
        comm, msh = self.comm, self.state.shell_mesh.mesh
        zona = self._zona_nodes.eval(msh, self._envelope_cells).reshape(-1, 2)
        local_hull = opening.envelope(zona) if len(zona) else zona
        hull = local_hull if comm.size == 1 else opening.convex_hull(np.concatenate(comm.allgather(local_hull)))
        x = self._blastocyst_x.eval(msh, self.stress_points.owned_cells["blastocyst"]).reshape(-1, 2)
        w = self._blastocyst_volumes
        beyond = float(w[opening.outside(x, hull)].sum()) if len(x) else 0.0
        return comm.allreduce(beyond, MPI.SUM) / comm.allreduce(float(w.sum()), MPI.SUM)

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
