"""How the cavity is driven (``loading.mode``, docs/model.md §2): the prescribed law of each mode.

* ``"pressure"``: p(t) = pdot t prescribed [E_i^a]; the volume follows.
* ``"volume"``: V(t)/V0 prescribed, 1 + vdot t or linear between the rows of
  ``loading.volume_table``; the pressure is the Lagrange multiplier of V(u) = V(t).
* ``"influx"``: fluid pumped in at the rate Q against a leak L p,
  dV/dt = Q - L p (V in units of V0, t in t_i, p in E_i^a); the pressure is the
  unknown that closes the balance of each step (backward Euler).  With a finite
  ``loading.collapse_stress`` the leak valve (valve.py) sets L: ``loading.leak`` sealed,
  ``loading.leak_open`` open.

Pure Python (no DOLFINx); the volume table is read and checked by parameters.py, before any work.
"""

from __future__ import annotations

import math

import numpy as np

from ..parameters import Loading, Units, read_volume_table
from .valve import LeakValve

class CavityDrive:
    """The prescribed law of ``loading.mode`` at a time t [t_i]."""

    def __init__(self, loading: Loading, units: Units):
        self.mode = loading.mode
        self.loading = loading
        self.table = read_volume_table(loading.volume_table, units) if loading.volume_table else None
        #: the stress-triggered leak valve (None: the leak is loading.leak throughout)
        self.valve = LeakValve(loading) if math.isfinite(loading.collapse_stress) else None

    @property
    def prescribed_pressure(self) -> bool:
        """Whether the pressure is prescribed (mode "pressure") rather than an unknown."""
        return self.mode == "pressure"

    def pressure(self, t: float) -> float:
        """p(t) = pdot t [E_i^a] (mode "pressure")."""
        return self.loading.pdot * t

    @property
    def leak(self) -> float:
        """The leak conductance L of the influx law now [V0 / (E_i^a t_i)]: the valve's, else loading.leak."""
        return self.valve.leak if self.valve is not None else self.loading.leak

    def volume_ratio(self, t: float) -> float:
        """Prescribed V(t)/V0 (mode "volume"): linear in the table's rows, or 1 + vdot t."""
        if self.table is not None:
            return float(np.interp(t, *self.table))
        return 1.0 + self.loading.vdot * t

    def step_law(self, t_new: float, dt: float, volume_ratio_n: float) -> tuple[float, float]:
        """(v_target, c) of the implicit step's law V(u)/V0 - v_target + c p = 0 (bordered.py): mode "volume"
        V(t_new)/V0 and 0; mode "influx" dV/dt = Q - L p by backward Euler, V_n/V0 + dt Q and dt L."""
        if self.mode == "volume":
            return self.volume_ratio(t_new), 0.0
        return volume_ratio_n + dt * self.loading.influx, dt * self.leak

    def influx_pressure(self, rate: float, rate_per_pressure: float) -> float:
        """The p [E_i^a] for which a volume rate d(V/V0)/dt = ``rate`` + ``rate_per_pressure`` p obeys the
        influx law d(V/V0)/dt = Q - L p (the explicit scheme's step)."""
        return (self.loading.influx - rate) / (rate_per_pressure + self.leak)

    def end_time(self) -> float:
        """Time at which the prescribed history ends [t_i]: the table's last time, else inf."""
        return float(self.table[0][-1]) if self.table is not None else math.inf

    def must_hit_times(self) -> list[float]:
        """Times the stepper lands on exactly: the rows of a volume table (its kinks) [t_i]."""
        return [float(t) for t in self.table[0][1:]] if self.table is not None else []

    def time_at_pressure(self, p: float) -> float | None:
        """When the prescribed pressure reaches p [t_i]; None when the pressure is not prescribed."""
        if not self.prescribed_pressure or self.loading.pdot <= 0:
            return None
        return p / self.loading.pdot
