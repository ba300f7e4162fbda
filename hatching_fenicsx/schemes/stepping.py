"""Adaptive time-step control: grow after easy steps, cut after failures, hit requested times.

The local error indicator is the largest difference between the converged
displacement and its explicit predictor (u_n + dt v_n [+ dt^2/2 a_n]),
divided by ``error_tolerance`` [R_i].  It is O(dt^2), so the proposal is
dt * 0.9 / sqrt(error), bounded to [dt/5, 2 dt] and to [dt_min, dt_max]; a step
that follows a rejection, or needed many Newton iterations, does not grow dt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..parameters import Numerics

GROWTH_MAX = 2.0
SHRINK_MIN = 0.2
SAFETY = 0.9
CUT_ON_FAILURE = 0.5
#: Newton iterations above which a converged step does not let dt grow
HARD_NEWTON = 8


@dataclass
class StepController:
    """The step size between steps: grows after easy steps, cuts after failures (module docstring)."""
    numerics: Numerics
    dt: float = field(init=False)
    rejected: int = 0
    rejections: dict = field(default_factory=dict)  #: reason -> count
    _just_rejected: bool = False

    def __post_init__(self):
        self.dt = self.numerics.dt_initial

    def state(self) -> dict:
        """What a checkpoint keeps of the controller (JSON-serialisable)."""
        return {"dt": self.dt, "rejected": self.rejected, "rejections": dict(self.rejections),
                "just_rejected": self._just_rejected}

    def restore(self, state: dict) -> None:
        """Continue from :meth:`state`."""
        self.dt, self.rejected = state["dt"], state["rejected"]
        self.rejections, self._just_rejected = dict(state["rejections"]), state["just_rejected"]

    def _bounded(self, dt: float) -> float:
        return min(max(dt, self.numerics.dt_min), self.numerics.dt_max)

    def accept(self, error: float, newton_iterations: int) -> None:
        """A step of size ``self.dt`` was accepted with error indicator ``error`` (<= 1)."""
        factor = GROWTH_MAX if error <= 0 else min(GROWTH_MAX, max(SHRINK_MIN, SAFETY / math.sqrt(error)))
        if newton_iterations > HARD_NEWTON or self._just_rejected:
            factor = min(factor, 1.0)
        self._just_rejected = False
        self.dt = self._bounded(self.dt * factor)

    def reject(self, reason: str, error: float | None = None) -> bool:
        """Cut dt after a failed or inaccurate step; False once dt would fall below dt_min."""
        self.rejected += 1
        self._just_rejected = True
        self.rejections[reason] = self.rejections.get(reason, 0) + 1
        if error is not None and math.isfinite(error) and error > 1:
            factor = max(SHRINK_MIN, SAFETY / math.sqrt(error))
        else:
            factor = CUT_ON_FAILURE
        new_dt = self.dt * factor
        if new_dt < self.numerics.dt_min * (1 - 1e-12):
            return False
        self.dt = min(new_dt, self.numerics.dt_max)
        return True

    def step_to(self, t: float, targets: list[float]) -> float:
        """The next step size from time t, shortened to land exactly on the next target time."""
        dt = self.dt
        upcoming = [s for s in targets if s > t * (1 + 1e-14) + 1e-14]
        if upcoming:
            gap = min(upcoming) - t
            if dt >= gap * (1 - 1e-9):
                return gap
            if dt > 0.5 * gap:  # avoid a sliver step before the target
                return 0.5 * gap
        return dt
