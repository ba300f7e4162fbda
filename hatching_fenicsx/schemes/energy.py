"""The energy account of a run, the same columns for both schemes (docs/numerical_method.md, "Energy account").

Cumulative from t = 0, in E_i^a R_i^3, each term booked once per accepted step (at ``commit``):

    W_ext = sum (p_n + p_{n+1})/2 (V_{n+1} - V_n)                       work of the cavity pressure on the volume
    W_s   = sum int (tau_n + tau_{n+1})/2 : D 2piR dA                    stress work (D: Hughes-Winget increment)
    D_v   = sum dt/2 int (tau'_n:tau'_n + tau'_{n+1}:tau'_{n+1})/mu 2piR dA   viscous part of Eq. 9 (d_v = tau'/mu)
    D_c   = sum c [u] . M <v>                                            work of the medium's drag [Eq. 3]
    D_num = the time scheme's own dissipation (Newmark: implicit.py; central differences: 0)

and two functions of the state, the kinetic energy K = 1/2 rho v . M v and the springs' energy
E_k = 1/2 (K/delta_n) int phi <-g>^2 dS [Eqs. 4, 5], less its value at rest
([x] = x_{n+1} - x_n, <x> = (x_n + x_{n+1})/2).
The stored stress energy W_s - D_v is the stress work not dissipated: the law is hypoelastic, so it is no
potential of the state.  The balance error W_ext - (K + (W_s - D_v) + D_v + D_c + E_k + D_num) vanishes up to the
quadrature of the works in time (second order in dt) and, with ``contact.area = "current"``, the springs' work
that is not the change of their energy.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass


@dataclass
class EnergyAccount:
    """The cumulative terms of the energy account [E_i^a R_i^3] (module docstring)."""

    external_work: float = 0.0  #: W_ext, work done on the shells by the cavity pressure (> 0 while it inflates)
    stress_work: float = 0.0  #: W_s, work of the stress on the deformation (stored + viscous)
    viscous_dissipation: float = 0.0  #: D_v >= 0, the viscous law's dissipation
    medium_dissipation: float = 0.0  #: D_c, the medium's drag
    numerical_dissipation: float = 0.0  #: D_num, the time scheme's

    def book(self, pressures: tuple[float, float], volumes: tuple[float, float], stress_work: float,
             viscous: float, medium: float, numerical: float) -> None:
        """Add one step: the pressures (p_n, p_{n+1}) [E_i^a], cavity volumes (V_n, V_{n+1}) [R_i^3] and the
        step's increments of the other terms [E_i^a R_i^3]."""
        self.external_work += 0.5 * (pressures[0] + pressures[1]) * (volumes[1] - volumes[0])
        self.stress_work += stress_work
        self.viscous_dissipation += viscous
        self.medium_dissipation += medium
        self.numerical_dissipation += numerical

    def state(self) -> dict:
        """The accumulators (JSON-serialisable), for a checkpoint."""
        return asdict(self)

    def restore(self, state: dict) -> None:
        """Continue from :meth:`state`."""
        for name, value in state.items():
            setattr(self, name, value)

    def columns(self, kinetic: float, springs: float) -> dict:
        """The history columns, given the kinetic energy and the springs' energy of the state [E_i^a R_i^3]."""
        stored = self.stress_work - self.viscous_dissipation
        spent = kinetic + stored + self.viscous_dissipation + self.medium_dissipation + springs \
            + self.numerical_dissipation
        error = self.external_work - spent
        return {"kinetic_energy": kinetic, "external_work": self.external_work, "stress_work": self.stress_work,
                "stored_energy": stored, "viscous_dissipation": self.viscous_dissipation,
                "medium_dissipation": self.medium_dissipation, "spring_energy": springs,
                "numerical_dissipation": self.numerical_dissipation, "energy_error": error,
                "relative_energy_error": error / self.external_work if self.external_work != 0 else math.nan}
