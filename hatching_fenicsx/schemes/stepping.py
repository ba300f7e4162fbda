"""Adaptive time-step control: a PI controller on the local error, cuts after failures, requested times hit.

The local error indicator is the norm (``numerics.error_norm``: the largest
component or the root mean square over the nodes) of the difference between
the converged displacement and its explicit predictor (u_n + dt v_n
[+ dt^2/2 a_n]), divided by ``error_tolerance`` [R_i] (implicit.py).  It behaves as dt^k with
k = ``ERROR_ORDER`` = 2: measured on case 1 (46 x 3 mesh), a step retried
from the same state with a smaller dt had its error fall as dt^1.8 (median
of 72 retries; quartiles 1.7 and 2.0) -- not dt^3, because the Newmark
rates with gamma > 1/2 are first-order accurate and the motion is dominated
by the viscous terms.

After an accepted step the next one is (Gustafsson's PI controller, Hairer &
Wanner, Solving ODEs II, §IV.2)

    dt_{n+1} = dt_n * SAFETY * err_n^(-K_I / k) * (err_{n-1} / err_n)^(K_P / k)

bounded to [dt/5, 2 dt] and to [dt_min, dt_max]; the proportional part damps
the accept/reject cycling of a pure I controller around err = SAFETY^-k.  A
step that follows a rejection, or needed many Newton iterations, does not
grow dt; a rejected step is retried with dt * SAFETY * err^(-1/k) (at least
dt/5), or dt/2 after a failed solve.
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
#: the error indicator's power of dt (see the module docstring)
ERROR_ORDER = 2.0
#: proportional gain of the PI controller (Gustafsson's; the integral gain K_I is numerics.step_integral_gain)
K_P = 0.4
#: the smallest error the controller remembers: a near-exact step does not make the next ratio explode
ERROR_FLOOR = 1e-4


@dataclass
class StepController:
    """The step size between steps: the PI controller after accepted steps, cuts after failures (module docstring)."""
    numerics: Numerics
    dt: float = field(init=False)
    rejected: int = 0
    rejections: dict = field(default_factory=dict)  #: reason -> count
    _just_rejected: bool = False
    _previous_error: float | None = None  #: the error of the last accepted step (the PI controller's memory)

    def __post_init__(self):
        self.dt = self.numerics.dt_initial

    def state(self) -> dict:
        """What a checkpoint keeps of the controller (JSON-serialisable)."""
        return {"dt": self.dt, "rejected": self.rejected, "rejections": dict(self.rejections),
                "just_rejected": self._just_rejected, "previous_error": self._previous_error}

    def restore(self, state: dict) -> None:
        """Continue from :meth:`state`."""
        self.dt, self.rejected = state["dt"], state["rejected"]
        self.rejections, self._just_rejected = dict(state["rejections"]), state["just_rejected"]
        self._previous_error = state["previous_error"]

    def _bounded(self, dt: float) -> float:
        return min(max(dt, self.numerics.dt_min), self.numerics.dt_max)

    def accept(self, error: float, newton_iterations: int) -> None:
        """A step of size ``self.dt`` was accepted with error indicator ``error`` (<= 1)."""
        if error <= 0:
            factor = GROWTH_MAX
        else:
            factor = SAFETY * error ** (-self.numerics.step_integral_gain / ERROR_ORDER)
            if self._previous_error is not None and self._previous_error > 0:
                factor *= (self._previous_error / error) ** (K_P / ERROR_ORDER)
            factor = min(GROWTH_MAX, max(SHRINK_MIN, factor))
        if newton_iterations > HARD_NEWTON or self._just_rejected:
            factor = min(factor, 1.0)
        self._just_rejected = False
        self._previous_error = max(error, ERROR_FLOOR)
        self.dt = self._bounded(self.dt * factor)

    def reject(self, reason: str, error: float | None = None) -> bool:
        """Cut dt after a failed or inaccurate step; False once dt would fall below dt_min."""
        self.rejected += 1
        self._just_rejected = True
        self.rejections[reason] = self.rejections.get(reason, 0) + 1
        if error is not None and math.isfinite(error) and error > 1:
            factor = max(SHRINK_MIN, SAFETY * error ** (-1.0 / ERROR_ORDER))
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
