"""Wall-clock accounting of the phases of a run (assembly, linear solve, stress update, ...)."""

from __future__ import annotations

import contextlib
import time
from collections import defaultdict


class Timings:
    """Wall seconds and calls per named phase: ``with timings("assemble jacobian"): ...``."""
    def __init__(self):
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)

    @contextlib.contextmanager
    def __call__(self, phase: str):
        start = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[phase] += time.perf_counter() - start
            self.calls[phase] += 1

    def as_dict(self) -> dict:
        """{phase: {"seconds", "calls"}}, for summary.json."""
        return {k: {"seconds": round(v, 6), "calls": self.calls[k]} for k, v in sorted(self.seconds.items())}


#: the parts of a Newton iteration's cost (``iteration_split``): a name each and its phase in the timings
ITERATION_PARTS = {"jacobian": "assemble jacobian", "residual": "assemble residual",
                   "contact J": "contact jacobian", "contact R": "contact residual"}


def iteration_split(timings: dict, newton_iterations: int) -> dict[str, float]:
    """Milliseconds per Newton iteration of each of ``ITERATION_PARTS``, then "rest" (everything else inside
    the Newton solves: LU factorisation and triangular solves, SNES, the line search) and "total", from a
    summary.json's ``timings`` ({phase: {"seconds", "calls"}}) and its Newton iterations."""
    its = max(newton_iterations, 1)
    seconds = {name: timings.get(phase, {}).get("seconds", 0.0) for name, phase in ITERATION_PARTS.items()}
    newton = timings.get("newton (all)", {}).get("seconds", 0.0)
    ms = {name: 1e3 * value / its for name, value in seconds.items()}
    ms["rest"] = 1e3 * (newton - sum(seconds.values())) / its
    ms["total"] = 1e3 * newton / its
    return ms


#: the columns of ``iteration_split`` that add up to its "total", in the order a table prints them
ITERATION_COLUMNS = (*ITERATION_PARTS, "rest")


def iteration_columns(ms: dict[str, float] | None = None) -> str:
    """The ``ITERATION_COLUMNS`` of a table of milliseconds per iteration: their names (``ms`` None) or the
    values of ``ms`` (``iteration_split``), each 9 characters wide."""
    return " ".join(f"{name:>9s}" if ms is None else f"{ms[name]:9.2f}" for name in ITERATION_COLUMNS)
