"""Whether a run's committed state can be physical, checked on its history rows; a state that cannot is a
failure of the numerics ("failed", exit 3), never a physical stop (runner.py).

* energy: the shells cannot hold more than the cavity pressure gave them.  The only external load is the
  pressure, whose work is the energy account's ``external_work`` (int p dV, schemes/energy.py); the stress
  work W_s (elastic energy and viscous dissipation, >= 0) plus the kinetic energy E_k can only be less, by what
  the springs store and the drag and the time stepping dissipate.  Measured on case 1 (coarse, K/delta_n = 3):
  (W_s + E_k) / W_ext = 0.96 to 0.99 (0.9999 at K/delta_n = 1e3 and 1e4).  A state with
  W_s + E_k > (1 + ``ENERGY_TOLERANCE``) W_ext + ``ENERGY_FLOOR`` fails.  This is what a tau1 limit reached at
  a far too low pressure comes from (K/delta_n = 1e8: springs that chatter, tau_1 = 7 E_o at p = 4e-4 E_i^a,
  t = 1 t_i); no fixed time or pressure threshold is used, since how soon tau_1 may reach E depends on
  loading.pdot.
* volume: with loading.mode = "pressure" (p = pdot t rising from 0) the cavity cannot be smaller than at
  rest: V/V0 < 1 - ``VOLUME_TOLERANCE`` under p > 0 fails.
* the mesh: an element folded over (its quality, element_quality.py, at or below ``numerics.quality_limit``)
  no longer represents the body: "element folded (quality q in the body at theta deg)".
"""

from __future__ import annotations

import math

from .. import parameters as P

#: the stress work and kinetic energy may exceed the pressure's work by this fraction of it
ENERGY_TOLERANCE = 0.1
#: ... and by this much [E_i^a R_i^3] (the first steps' work is tiny; case 1 coarse: 1.4e-6 after 2 steps)
ENERGY_FLOOR = 1e-6
#: V/V0 may fall below 1 by this much under a positive pressure (the meshed volume at rest: 1 - 1e-6)
VOLUME_TOLERANCE = 1e-3


class Plausibility:
    """The checks of the module docstring on a history row."""

    def __init__(self, params: P.Parameters):
        self.pressure_mode = params.loading.mode == "pressure"
        self.quality_limit = params.numerics.quality_limit

    def check(self, row: dict) -> str | None:
        """The diagnosis of ``row``'s state if it cannot be physical, else None."""
        quality = row.get("element_quality", math.nan)
        if quality <= self.quality_limit:
            body, polar = row["element_quality_at"]
            return f"element folded (quality {quality:.3g} in the {body} at {polar:.1f} deg)"
        p, ratio = row["pressure"], row["volume_ratio"]
        where = f"unphysical state at t = {row['time']:.4g} t_i (p = {p:.3g} E_i^a, V/V0 = {ratio:.4f})"
        if self.pressure_mode and p > 0 and ratio < 1 - VOLUME_TOLERANCE:
            return f"{where}: the cavity shrank under a positive pressure"
        held, external = row["stress_work"] + row["kinetic_energy"], row["external_work"]
        if held > (1 + ENERGY_TOLERANCE) * external + ENERGY_FLOOR:
            return (f"{where}: the shells hold {held:.3g} E_i^a R_i^3 of stress work and kinetic energy, the "
                    f"pressure did {external:.3g} on them (energy made by the numerics)")
        return None
