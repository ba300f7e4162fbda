"""The contract between a time scheme and the simulation that steps it.

A step from the committed state (u_n, v_n, a_n, tau_n, flags at t_n) to t_{n+1}:

1. ``limit_dt(dt)``: the step the scheme can take of the size proposed (its stability limit);
2. ``solve_step(t_{n+1}, dt)``: the trial state into ``u`` (and the scheme's own trial values); the
   committed state is untouched, so a trial can be thrown away;
3. either ``reject()``: back to the committed state (u <- u_n), or ``commit(dt, step)``: the trial becomes the
   committed state, accepted step number ``step`` (the simulation owns the one step counter), its step booked
   into the energy account (``book_step``, energy.py).

Between steps: ``checkpoint_state()``/``restore_state()`` (JSON-serialisable counters and accumulators,
the energy account's among them; the fields are checkpointed by the simulation),
``checkpoint_arrays()``/``restore_arrays()`` (this rank's arrays of the scheme's own state), ``energies()``
(the history columns of the energy account, the one writer of those columns),
``cavity_pressure`` (p of the committed state), ``drive`` (the cavity's load law) and the counters
``newton_iterations``, ``residual_assemblies``, ``full_newton_retries``.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np

from ..mechanics.contact.interface import ContactInterface
from ..mechanics.forms import VirtualWork
from ..mechanics.loading import CavityDrive
from ..mechanics.observables import Observables
from ..mechanics.state import MechanicsState
from ..timing import Timings
from .energy import EnergyAccount


@dataclass
class StepOutcome:
    """What a trial step gave: converged or not and why, Newton iterations, the error indicator, residuals."""
    converged: bool
    reason: str  #: SNES converged reason name (or a domain error)
    newton_iterations: int
    error: float = np.inf  #: local error indicator (<= 1 acceptable)
    residuals: list = field(default_factory=list)  #: residual norm per Newton iteration


class TimeScheme(abc.ABC):
    """A time scheme on the shared mechanics (module docstring: the step contract)."""

    name: str
    #: default spacing of the history rows [t_i] when ``run.history_interval`` = 0 (0: a row every step)
    history_interval: float = 0.0

    def __init__(self, state: MechanicsState, forms: VirtualWork, observables: Observables,
                 interface: ContactInterface | None = None, timings: Timings | None = None):
        self.state, self.forms, self.observables, self.interface = state, forms, observables, interface
        self.timings = timings if timings is not None else Timings()
        self.drive = CavityDrive(state.params.loading, state.params.units)
        self.cavity_pressure = 0.0  #: p of the committed state [E_i^a]
        self.newton_iterations = 0  #: over the run, rejected trials included
        self.residual_assemblies = 0  #: over the run, rejected trials included
        self.full_newton_retries = 0  #: over the run, failed modified-Newton solves tried again with full Newton
        self.energy = EnergyAccount()  #: the cumulative terms of the energy account (energy.py)
        #: the springs' energy at rest [E_i^a R_i^3] (the surfaces touch at rest, gaps of ~1e-6 R_i): the account
        #: books its change
        self.rest_spring_energy = interface.spring_energy() if interface is not None else 0.0

    @abc.abstractmethod
    def limit_dt(self, dt: float) -> float:
        """The step size [t_i] taken when ``dt`` is proposed."""

    @abc.abstractmethod
    def solve_step(self, t_new: float, dt: float) -> StepOutcome:
        """Try the step to ``t_new`` [t_i]: the trial state into ``u``, the committed state untouched."""

    def reject(self) -> None:
        """Return to the committed state after a failed or inaccurate trial (u <- u_n)."""
        self.state.u.x.array[:] = self.state.u_n.x.array

    @abc.abstractmethod
    def commit(self, dt: float, step: int) -> None:
        """Accept the trial state of the step ``dt`` [t_i] as accepted step number ``step`` (the simulation's
        count, 1 for the first) and book it into the energy account."""

    def book_step(self, dt: float, pressures: tuple[float, float], medium: float, numerical: float) -> None:
        """Book the trial step of ``dt`` [t_i] into the energy account, before the stress points' commit and
        u_n <- u: the pressures (p_n, p_{n+1}) [E_i^a], the medium's and the scheme's dissipation over the step
        [E_i^a R_i^3]; the cavity volumes, the stress work and the viscous dissipation from the state."""
        sp = self.state.stress_points
        volumes = (self.observables.volume(), self.observables.trial_volume())
        self.energy.book(pressures, volumes, sp.work_increment(), sp.viscous_dissipation_increment(dt), medium,
                         numerical)

    @abc.abstractmethod
    def checkpoint_state(self) -> dict:
        """The counters and accumulators a checkpoint keeps (JSON-serialisable)."""

    @abc.abstractmethod
    def restore_state(self, state: dict) -> None:
        """Continue from :meth:`checkpoint_state`."""

    def checkpoint_arrays(self) -> dict[str, np.ndarray]:
        """This rank's arrays a checkpoint keeps besides the fields (none unless the scheme has some)."""
        return {}

    def restore_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        """Continue from :meth:`checkpoint_arrays` (after :meth:`restore_state`); collective."""

    @abc.abstractmethod
    def kinetic_energy(self) -> float:
        """1/2 rho v . M v of the committed state with the scheme's mass M [E_i^a R_i^3]."""

    def energies(self) -> dict:
        """History columns of the energy account of the committed state [E_i^a R_i^3] (energy.py)."""
        springs = self.interface.spring_energy() - self.rest_spring_energy if self.interface is not None else 0.0
        return self.energy.columns(self.kinetic_energy(), springs)

    def close(self) -> None:
        """Free what the scheme holds outside Python (collective; the scheme cannot step afterwards)."""

    def stall_threshold(self, numerics) -> tuple[float, str]:
        """(time [t_i], what it is): a run has stalled when ``numerics.stall_steps`` accepted steps advance
        the time by less (0: never).  Here ``numerics.stall_time``: adaptive steps that no longer grow."""
        return numerics.stall_time, "numerics.stall_time"
