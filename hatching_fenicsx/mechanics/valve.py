"""The stress-triggered leak valve of the pumped cavity (``loading.collapse_stress``, docs/model.md §9): an
extension of the publication's model, its expansion-collapse cycles.

Under ``loading.mode = "influx"`` the cavity obeys dV/dt = Q - L p with a leak conductance L that the valve sets:

* sealed: L = ``loading.leak``; the valve opens when the blastocyst's largest tau_1 (over its stress points)
  rises through ``loading.collapse_stress`` [E_i^a] (a crossing from below: a stress still above it when the
  valve seals does not open it again until it has fallen below and risen once more);
* open: L = ``loading.leak_open``; the valve seals when the cavity's excess over its stress-free volume has
  fallen to ``loading.collapse_to`` x its value at the opening, V/V0 - 1 = collapse_to (V_open/V0 - 1), or once
  it has been open for ``loading.open_time`` (the junctions reseal), whichever comes first.  (The
  excess, not V itself: below V0 the wall would have to be sucked in, which an outflow L p >= 0 cannot do, so
  collapse_to x V_open would never be reached by an opening early in the expansion; and a criterion on the
  pressure would hold at once: at the opening the wall's inertia keeps the volume rate, and p falls at once
  to where the outflow L_open p balances it, 8e-5 E_i^a on case 4 with L_open = 250.  A relaxed viscous wall
  may not push the cavity down to the volume at all: then only ``open_time`` seals it.)

Each criterion is a level g of the state that the switch waits for, g >= 0 (the stress criterion
g = tau_1 / collapse_stress - 1, the sealing g = max(1 - (V/V0 - 1) / (collapse_to (V_open/V0 - 1)),
(t - t_open) / open_time - 1)); the
simulation lands a step on g's crossing (to its ``LANDING_TOLERANCE``) and then calls :meth:`LeakValve.switch`,
so the cycles' times do not depend on the step size.  Pure Python: the valve's state is the run's history
(checkpointed, written to history.csv and summary.json).
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass

from ..parameters import Loading

log = logging.getLogger(__name__)


@dataclass
class ValveCycle:
    """One opening of the valve: when [t_i], the volume V/V0, the stress tau_1 [E_i^a] that opened it and the
    pressure [E_i^a], and when, at which V/V0 and pressure it sealed again (None while it is open)."""
    open_time: float
    open_volume_ratio: float
    open_stress: float
    open_pressure: float
    close_time: float | None = None
    close_volume_ratio: float | None = None
    close_pressure: float | None = None


class LeakValve:
    """The valve's state (sealed or open, its cycles) and its switch criteria (module docstring)."""

    def __init__(self, loading: Loading):
        self.loading = loading
        self.cycles: list[ValveCycle] = []  #: every opening so far, the last one open while ``is_open``

    @property
    def is_open(self) -> bool:
        """Whether the valve is open (its last cycle not sealed yet)."""
        return bool(self.cycles) and self.cycles[-1].close_time is None

    @property
    def leak(self) -> float:
        """The leak conductance L of the influx law now [V0 / (E_i^a t_i)]."""
        return self.loading.leak_open if self.is_open else self.loading.leak

    def level(self, t: float, stress: float, volume_ratio: float) -> float:
        """g of the switch the valve waits for at a state at time t [t_i] of blastocyst tau_1 max ``stress``
        [E_i^a] and V/V0 ``volume_ratio``: it switches once g >= 0 (module docstring)."""
        ld = self.loading
        if not self.is_open:
            return stress / ld.collapse_stress - 1.0
        opened = self.cycles[-1]
        volume = 1.0 - (volume_ratio - 1.0) / (ld.collapse_to * (opened.open_volume_ratio - 1.0))
        return max(volume, (t - opened.open_time) / ld.open_time - 1.0)

    def switch(self, t: float, stress: float, volume_ratio: float, pressure: float) -> None:
        """Open or seal the valve at the state reached at time t [t_i] (tau_1 max ``stress`` [E_i^a], V/V0
        ``volume_ratio``, ``pressure`` [E_i^a]), which lies on the crossing of :meth:`level`."""
        if self.is_open:
            cycle = self.cycles[-1]
            cycle.close_time, cycle.close_volume_ratio, cycle.close_pressure = t, volume_ratio, pressure
            log.info("leak valve sealed at t = %.6g t_i, V/V0 = %.5g, p = %.5g E_i^a", t, volume_ratio, pressure)
        else:
            self.cycles.append(ValveCycle(t, volume_ratio, stress, pressure))
            log.info("leak valve opened at t = %.6g t_i, V/V0 = %.5g, tau_1 = %.5g E_i^a", t, volume_ratio, stress)

    def state(self) -> list[dict]:
        """What a checkpoint keeps: the cycles (JSON-serialisable)."""
        return [asdict(c) for c in self.cycles]

    def restore(self, state: list[dict]) -> None:
        """Continue from :meth:`state`."""
        self.cycles = [ValveCycle(**c) for c in state]
