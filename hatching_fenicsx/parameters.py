"""Typed, immutable model parameters, their TOML form and their validation.

Everything is in the normalised units of docs/model.md §5: length R_i, stress
E_i^a (the blastocyst's small-strain Young's modulus), time
t_i = 3 mu_i^a / (2 E_i^a).  So the default blastocyst has E_a = 1 and
mu_a = 2/3.  :class:`Units` holds the physical scale used to report hours
(t_i = 20 min, E_i^a = 7 kPa) and to convert physical inputs
(:func:`from_physical`).

The keys of the TOML files and of ``--set section.key=value`` are the field
names below, e.g. ``geometry.theta0`` (degrees) or ``blastocyst.mu_a``.  A
viscosity ``inf`` means elastic; ``eps_s = inf`` means no stiffening.
"""

from __future__ import annotations

import csv
import dataclasses
import difflib
import functools
import math
import re
import stat
import sys
import tomllib
import typing
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from .errors import ParameterError
from .geometry.two_shells import fillet_end, rim_radius_fits


#: the largest whole number a parameter may hold (counts and step limits; beyond it is a typo)
MAX_WHOLE_NUMBER = 10**15


@dataclass(frozen=True)
class Geometry:
    """Reference geometry of the two shells (docs/model.md §1); lengths in units of R_i."""

    R_i: float = 1.0  #: inner radius of the blastocyst (pressure surface) [R_i]
    R_s: float = 1.2  #: interface radius (blastocyst outer = zona inner) [R_i]
    R_o: float = 1.4  #: outer radius of the zona [R_i]
    theta0: float = 47.0  #: half-angle of the zona opening around +z [degrees]
    #: radius of the rim's corner on the interface [R_i]: 0 sharp (the publication's), > 0 a circular fillet of
    #: that radius on every mesh (docs/model.md §8.17)
    rim_radius: float = 0.0
    with_zona: bool = True  #: False: the blastocyst alone (no zona, no contact)

    def check(self) -> None:
        """ParameterError for a radius or opening angle out of range (R_i is the unit of length: 1)."""
        _check("geometry.R_i", self.R_i, self.R_i == 1,
               "1: lengths are in units of R_i (divide R_s and R_o by R_i; units.R_i_um sets its size)")
        for key in ("R_s", "R_o"):
            _check_range(f"geometry.{key}", getattr(self, key), *RADIUS_RANGE, " R_i")
        _check("geometry.R_s", self.R_s, self.R_s >= self.R_i * (1 + MIN_THICKNESS),
               f"R_i < R_s < R_o, each shell at least {MIN_THICKNESS:g} R_i thick (R_i = {self.R_i})")
        _check("geometry.R_o", self.R_o, self.R_o >= self.R_s + MIN_THICKNESS * self.R_i,
               f"R_i < R_s < R_o, each shell at least {MIN_THICKNESS:g} R_i thick (R_s = {self.R_s})")
        _check("geometry.theta0", self.theta0, _finite(self.theta0) and 0 <= self.theta0 < 180,
               "0 <= theta0 < 180 degrees")
        _check("geometry.rim_radius", self.rim_radius, rim_radius_fits(self.R_s, self.R_o, self.rim_radius),
               f"0 (a sharp rim) to half the zona's thickness, {(self.R_o - self.R_s) / 2:g} R_i")


@dataclass(frozen=True)
class Shell:
    """Hypoelastic-viscous material of one shell (docs/model.md §4, Eqs. 9-11).

    Stresses in units of E_i^a, viscosities in units of E_i^a t_i.  The
    properties switch from ``*_a`` to ``*_b`` once the maximum principal
    strain, in the measure ``strain_measure``, exceeds ``eps_s`` [Eqs. 10, 11].
    """

    E_a: float = 1.0  #: Young's modulus before stiffening [E_i^a]
    E_b: float = 1.0  #: Young's modulus after stiffening [E_i^a]
    mu_a: float = 2.0 / 3.0  #: viscosity before stiffening [E_i^a t_i] (inf: elastic)
    mu_b: float = 2.0 / 3.0  #: viscosity after stiffening [E_i^a t_i] (inf: elastic)
    eps_s: float = math.inf  #: stiffening strain, in the measure strain_measure (inf: never)
    #: measure of the maximum principal strain compared with eps_s: "nominal" (lambda_max - 1),
    #: "log" (ln lambda_max) or "green" ((lambda_max^2 - 1)/2); see docs/validation.md for the default
    strain_measure: str = "nominal"
    #: "permanent": the *_b values hold once the strain has exceeded eps_s (the default: docs/model.md §8.15);
    #: "reversible": only while it exceeds eps_s (Eqs. 10-11 read literally: a point falling back returns to *_a)
    stiffening: str = "permanent"
    nu: float = 0.49  #: Poisson's ratio of the elastic part (not given in the publication)

    def check(self, body: str) -> None:
        """ParameterError for a modulus, viscosity, stiffening strain or Poisson's ratio of ``body`` out of range."""
        for key in ("E_a", "E_b"):
            _check_range(f"{body}.{key}", getattr(self, key), *MODULUS_RANGE, " E_i^a")
        for key in ("mu_a", "mu_b"):
            v = getattr(self, key)
            _check(f"{body}.{key}", v, not math.isnan(v) and v >= MIN_VISCOSITY,
                   f">= {MIN_VISCOSITY:g} E_i^a t_i (inf: elastic)")
        _check(f"{body}.eps_s", self.eps_s, not math.isnan(self.eps_s) and self.eps_s > 0, "> 0 (inf: no stiffening)")
        _check_choice(f"{body}.strain_measure", self.strain_measure, STRAIN_MEASURES)
        _check(f"{body}.nu", self.nu, _finite(self.nu) and 0 <= self.nu < 0.5, "0 <= nu < 0.5")
        _check_choice(f"{body}.stiffening", self.stiffening, STIFFENING_RULES)


#: the time integration schemes (run.scheme)
SCHEMES = ("implicit", "explicit")
#: readings of the "maximum principal strain" of Eqs. 10-11 (the publication does not name the measure)
STRAIN_MEASURES = ("nominal", "log", "green")
#: whether a stiffened point may return to the *_a values (Shell.stiffening)
STIFFENING_RULES = ("reversible", "permanent")
#: the contact's master surface, its facet at a free end, and the slave surface its springs act on
#: (Contact.facet, end_facet, area)
FACETS = ("smooth", "quadratic", "segment")
END_FACETS = ("vertices", "unrefined", "quadratic")
SPRING_AREAS = ("current", "reference")
#: the finite elements (numerics.element) and the norms of the local error (numerics.error_norm)
ELEMENTS = {"S": "serendipity", "Q": "Lagrange"}
ERROR_NORMS = ("max", "rms")


def _zona_default() -> Shell:
    return Shell(E_a=4.286, E_b=4.286, mu_a=8 * 2.0 / 3.0, mu_b=8 * 2.0 / 3.0)


@dataclass(frozen=True)
class Medium:
    """Surrounding medium: viscous body force f_v = c v (Eq. 3)."""

    c: float = 0.0  #: normalised viscosity c_N = c R_i^2 / (E_i^a t_i)

    def check(self) -> None:
        """ParameterError for a viscosity outside 0 to MAX_MEDIUM_VISCOSITY."""
        _check_range("medium.c", self.c, 0, MAX_MEDIUM_VISCOSITY, " (0: no medium)")


@dataclass(frozen=True)
class Contact:
    """Penalty springs on the interface (Eqs. 4-5)."""

    penalty: float = 3.0  #: K / delta_n in units of E_i^a / R_i
    two_pass: bool = True  #: both shells' points (each pass weighted 1/2); False: blastocyst points only
    points_per_facet: int = 3  #: Gauss points per interface facet
    rim: bool = False  #: add the zona's opening rim face to the contact surface
    coupling: bool = True  #: keep the Jacobian blocks coupling the shells (False only to compare)
    #: springs fade out over this many facet lengths of the unrefined mesh (mesh.refine = 1) beyond the rim corner
    #: (0: at once): a rounded corner of a fixed length, the same on every refinement level
    end_rounding: float = 1.0
    #: master surface: "smooth" (the facets' quartics with shared vertex tangents: C1), "quadratic" (the
    #: element's facets) or "segment" (straight, as in the publication)
    facet: str = "smooth"
    #: the quadratic facet at a surface's free end (the zona's rim corner): "vertices" (its rest shape carried
    #: by its two vertices; the mid-side node carries no spring force), "unrefined" (the same for the unrefined
    #: mesh's end facet: the last mesh.refine facets merged into one, so that the corner is the same on every
    #: level; at refine 1 "vertices" exactly) or "quadratic" (as the others)
    end_facet: str = "vertices"
    #: slave surface the springs are integrated over: "current" (deformed, as Eq. 4) or "reference"
    area: str = "current"

    def check(self) -> None:
        """ParameterError for a penalty, facet kind, area, rounding or rule out of range."""
        _check_range("contact.penalty", self.penalty, *PENALTY_RANGE, " E_i^a / R_i")
        _check_choice("contact.facet", self.facet, FACETS)
        _check_choice("contact.end_facet", self.end_facet, END_FACETS)
        _check_choice("contact.area", self.area, SPRING_AREAS)
        _check("contact.end_rounding", self.end_rounding,
               _finite(self.end_rounding) and 0 <= self.end_rounding <= 5, "0 to 5 facet lengths")
        _check("contact.points_per_facet", self.points_per_facet, 1 <= self.points_per_facet <= 10, "1 to 10")


@dataclass(frozen=True)
class Loading:
    """What drives the cavity (follower pressure on rho = R_i), see loading.py and docs/usage.md "Loading modes"."""

    #: "pressure": p = pdot t prescribed; "volume": V/V0 prescribed (1 + vdot t or volume_table), p its
    #: Lagrange multiplier; "influx": dV/dt = influx - leak p, p an unknown of each step
    mode: str = "pressure"
    pdot: float = 0.375e-3  #: pressure rate in units of E_i^a / t_i (mode "pressure")
    vdot: float = 0.0  #: rate of V/V0 in units of 1/t_i: V/V0 = 1 + vdot t (mode "volume" without a table)
    #: CSV file with columns t_hours (hours) or t (t_i) and V/V0, from t = 0 at V/V0 = 1 (mode "volume")
    volume_table: str = ""
    influx: float = 0.0  #: pumped fluid Q in units of V0 / t_i (mode "influx")
    leak: float = 0.0  #: leak conductance L in units of V0 / (E_i^a t_i): outflow L p (mode "influx")
    #: the stress-triggered leak valve (mode "influx", mechanics/valve.py, docs/model.md §9): it opens when the
    #: largest tau_1 of the blastocyst's stress points rises through collapse_stress [E_i^a] (inf: no valve) ...
    collapse_stress: float = math.inf
    #: ... the leak conductance is then leak_open [V0 / (E_i^a t_i)] (> leak) ...
    leak_open: float = 0.0
    #: ... until the cavity's excess over its stress-free volume, V/V0 - 1, has fallen to collapse_to x its value
    #: at the opening [-], where it seals again ...
    collapse_to: float = 0.5
    #: ... or until it has been open for open_time [t_i] (the junctions reseal; inf: no limit)
    open_time: float = math.inf

    def check(self) -> None:
        """ParameterError for a negative or infinite rate (the mode's own needs: :func:`validate`)."""
        _check("loading.pdot", self.pdot, _finite(self.pdot) and self.pdot >= 0, "a finite number >= 0")


@dataclass(frozen=True)
class Numerics:
    """Discretisation and time stepping."""

    rho: float = 9.14e-3  #: normalised density rho_N (0: quasi-static)
    element: str = "S"  #: "S": 8-node serendipity (publication), "Q": 9-node Lagrange
    stress_points: int = 2  #: Gauss points per direction for the stress work
    mass_points: int = 3  #: Gauss points per direction for inertia and viscous force
    pressure_points: int = 4  #: Gauss points per pressure facet
    drag_regularisation: float = 1e-6  #: drag added when c = 0 and rho = 0 (removes rigid z motion)
    newmark_beta: float = 0.3025  #: Newmark beta of the implicit dynamic scheme ((gamma + 1/2)^2 / 4)
    newmark_gamma: float = 0.6  #: Newmark gamma (> 1/2 damps the contact's high-frequency chatter)
    dt_initial: float = 0.5  #: first time step [t_i]
    dt_min: float = 1e-7  #: smallest allowed time step [t_i]
    dt_max: float = 2.0  #: largest allowed time step [t_i]
    error_tolerance: float = 1e-3  #: local error tolerance on the displacement increment [R_i]
    #: the norm of the local error over the nodes: "max" (the largest component) or "rms" (the root mean square of
    #: the nodes' vectors; docs/numerical_method.md)
    error_norm: str = "max"
    #: integral gain K_I of the PI step controller (schemes/stepping.py; Gustafsson's 0.7 rejects 3x more steps)
    step_integral_gain: float = 0.3
    max_newton_iterations: int = 12  #: Newton iterations before a step is cut
    #: Newton rebuilds the Jacobian and its LU at every jacobian_lag-th iteration of a step, the first included, and
    #: reuses it in between (1: full Newton; > 1: modified Newton, a failed solve retried with full Newton;
    #: docs/numerical_method.md)
    jacobian_lag: int = 2
    #: Newton: residual norm relative to the step's first residual, together with newton_update_fraction
    newton_rtol: float = 1e-3
    #: ... once the last Newton update's largest component is below this fraction of error_tolerance (inf: the
    #: residual alone; schemes/newton.py, docs/numerical_method.md)
    newton_update_fraction: float = 0.03
    newton_atol: float = 1e-10  #: Newton: absolute residual norm
    newton_stol: float = 1e-10  #: Newton: update norm relative to the solution norm (roundoff floor at tiny dt)
    #: stop when tau_1 in a shell exceeds this times its current E (1: the publication's end; inf, the default:
    #: no such stop, the run ends at its escape or a failure, docs/instability.md)
    tau1_limit: float = math.inf
    #: a state whose worst element quality (element_quality.py: min/max det J over a cell) is at or below this
    #: ends the run as a failure ("element folded"): the discretisation no longer represents the body
    quality_limit: float = 0.0
    #: a run has stalled (and ends, "failed") when this many accepted steps advance the time by less than stall_time
    stall_steps: int = 1000
    stall_time: float = 0.01  #: see stall_steps [t_i] (implicit; the explicit scheme: schemes/explicit.py)
    #: the lowest eigenvalues of the quasi-static tangent at every stability_every-th step (0: never; implicit
    #: scheme; schemes/stability.py, docs/instability.md)
    stability_every: int = 0

    def check(self) -> None:
        """ParameterError for a density, element, rule, Newmark pair, step, tolerance or limit out of range."""
        _check_range("numerics.rho", self.rho, 0, MAX_DENSITY, " (0: quasi-static)")
        _check_choice("numerics.element", self.element, ELEMENTS)
        _check_choice("numerics.error_norm", self.error_norm, ERROR_NORMS)
        for key in ("stress_points", "mass_points", "pressure_points"):
            v = getattr(self, key)
            _check(f"numerics.{key}", v, 1 <= v <= 6, "1 to 6")
        _check("numerics.drag_regularisation", self.drag_regularisation,
               _finite(self.drag_regularisation) and self.drag_regularisation > 0, "a finite number > 0")
        gamma, beta = self.newmark_gamma, self.newmark_beta
        _check("numerics.newmark_gamma", gamma, 0.5 <= gamma <= 1.0, "0.5 <= gamma <= 1")
        _check("numerics.newmark_beta", beta, gamma / 2 - 1e-12 <= beta <= 1.0 if _finite(beta) else False,
               f"gamma/2 = {gamma / 2:g} <= beta <= 1 (unconditionally stable)")
        for key in ("dt_initial", "dt_min", "dt_max"):
            _check_range(f"numerics.{key}", getattr(self, key), *STEP_RANGE, " t_i")
        for key, (low, high, unit) in NUMERICS_RANGES.items():
            _check_range(f"numerics.{key}", getattr(self, key), low, high, unit)
        _check("numerics.step_integral_gain", self.step_integral_gain,
               _finite(self.step_integral_gain) and 0 < self.step_integral_gain <= 1, "0 < gain <= 1")
        _check("numerics.newton_update_fraction", self.newton_update_fraction,
               not math.isnan(self.newton_update_fraction) and self.newton_update_fraction > 0,
               "> 0, a fraction of error_tolerance (inf: no condition on the update)")
        _check("numerics.dt_max", self.dt_max, self.dt_max >= self.dt_min, f"dt_max >= dt_min = {self.dt_min}")
        _check("numerics.dt_initial", self.dt_initial, self.dt_min <= self.dt_initial <= self.dt_max,
               f"dt_min = {self.dt_min} <= dt_initial <= dt_max = {self.dt_max}")
        _check("numerics.stall_steps", self.stall_steps, 10 <= self.stall_steps <= MAX_WHOLE_NUMBER, "10 to 1e15")
        _check("numerics.stall_time", self.stall_time, not math.isnan(self.stall_time) and self.stall_time >= 0,
               ">= 0 t_i (0: never stalled)")
        _check("numerics.max_newton_iterations", self.max_newton_iterations, 1 <= self.max_newton_iterations <= 200,
               "1 to 200")
        _check("numerics.quality_limit", self.quality_limit, _finite(self.quality_limit) and -1 <= self.quality_limit < 1,
               "-1 <= quality_limit < 1 (0: a folded element; -1: never)")
        _check("numerics.stability_every", self.stability_every, 0 <= self.stability_every <= MAX_WHOLE_NUMBER,
               "0 (never) to 1e15 steps")
        _check("numerics.jacobian_lag", self.jacobian_lag, 1 <= self.jacobian_lag <= self.max_newton_iterations,
               f"1 to max_newton_iterations = {self.max_newton_iterations} (1: full Newton)")


@dataclass(frozen=True)
class Mesh:
    """Structured mesh of 9-node quadrilaterals (docs/model.md §1)."""

    n_thickness: int = 5  #: elements through each shell's thickness
    n_meridian: int = 92  #: elements from pole to pole
    n_meridian_zona: int = 0  #: the zona's own count for non-matching interfaces (0: n_meridian)
    refine: int = 1  #: multiplies both counts

    def check(self) -> None:
        """ParameterError for an element count out of range, or a mesh too large for this machine's memory
        (named by the count furthest above its default)."""
        for key in ("n_thickness", "n_meridian", "refine"):
            v = getattr(self, key)
            _check(f"mesh.{key}", v, v >= 1, "a whole number >= 1")
        _check("mesh.n_meridian", self.n_meridian, self.n_meridian >= 4, "a whole number >= 4")
        _check("mesh.n_meridian_zona", self.n_meridian_zona, self.n_meridian_zona == 0 or self.n_meridian_zona >= 4,
               "0 (same as n_meridian) or a whole number >= 4")
        cells = self.n_thickness * (self.n_meridian + (self.n_meridian_zona or self.n_meridian)) * self.refine ** 2
        need, have = cells * BYTES_PER_CELL, 0.5 * _physical_memory()
        default = Mesh()
        growth = {"refine": self.refine ** 2, "n_thickness": self.n_thickness / default.n_thickness,
                  "n_meridian": self.n_meridian / default.n_meridian,
                  "n_meridian_zona": self.n_meridian_zona / default.n_meridian}
        largest = max(growth, key=growth.get)
        _check(f"mesh.{largest}", getattr(self, largest), need <= have,
               f"a mesh that fits in memory: {cells:.3g} cells would need about {need / 1e9:.3g} GB "
               f"(estimate {BYTES_PER_CELL / 1e3:.0f} kB per cell), half this machine's memory is {have / 1e9:.3g} GB")


@dataclass(frozen=True)
class Run:
    """What to compute and when to stop."""

    t_end: float = math.inf  #: stop at this time [t_i]
    #: stop at this time in hours (units.t_i_minutes: t_i = 20 min, the publication's, unless set); the run ends at
    #: the earlier of t_end and t_end_hours (:func:`end_time`)
    t_end_hours: float = math.inf
    p_end: float = math.inf  #: stop at this pressure [E_i^a]
    volume_end: float = math.inf  #: stop at this V/V0
    max_steps: int = 100_000_000  #: stop after this many accepted steps (a safety net)
    output_interval: float = 0.0  #: time between field outputs [t_i] (0: every recorded step)
    history_interval: float = 0.0  #: time between history rows [t_i] (0: every implicit step, 0.05 explicit)
    checkpoint_steps: int = 100  #: write a checkpoint every this many accepted steps
    checkpoint_minutes: float = 10.0  #: ... and at least this often [wall-clock minutes]
    #: "implicit" (Newton, adaptive steps) or "explicit" (central differences, the publication's scheme)
    scheme: str = "implicit"
    #: stop when the blastocyst has escaped: separated from the zona, touching it at most at its rim
    #: ("escaped"; the escape_complete event, simulation/events.py released)
    stop_when_escaped: bool = True

    def check(self) -> None:
        """ParameterError for an end criterion, scheme, checkpoint cadence or interval out of range."""
        for key in ("t_end", "t_end_hours", "p_end"):
            v = getattr(self, key)
            _check(f"run.{key}", v, not math.isnan(v) and v > 0, "> 0 (inf: no limit)")
        _check("run.volume_end", self.volume_end, not math.isnan(self.volume_end) and self.volume_end > 1,
               "> 1, a V/V0 above the initial one (inf: no limit)")
        _check("run.max_steps", self.max_steps, self.max_steps >= 1, "a whole number >= 1")
        _check_choice("run.scheme", self.scheme, SCHEMES)
        _check("run.checkpoint_steps", self.checkpoint_steps, self.checkpoint_steps >= 1, "a whole number >= 1")
        _check("run.checkpoint_minutes", self.checkpoint_minutes, self.checkpoint_minutes > 0, "> 0")
        for key in ("history_interval", "output_interval"):
            v = getattr(self, key)
            _check(f"run.{key}", v, _finite(v) and v >= 0, "a finite number >= 0")


@dataclass(frozen=True)
class Units:
    """Physical scale for reporting and conversion (docs/model.md §5)."""

    t_i_minutes: float = 20.0  #: the time unit t_i in minutes
    E_kPa: float = 7.0  #: the stress unit E_i^a in kPa
    R_i_um: float = 50.0  #: the length unit R_i in micrometres (not given in the publication)

    def check(self) -> None:
        """ParameterError for a unit outside UNIT_RANGE (a physical scale, not a number for its own sake)."""
        for key in ("t_i_minutes", "E_kPa", "R_i_um"):
            _check_range(f"units.{key}", getattr(self, key), *UNIT_RANGE)


@dataclass(frozen=True)
class Parameters:
    """All parameters of one run."""

    name: str = "custom"
    description: str = ""
    geometry: Geometry = field(default_factory=Geometry)
    blastocyst: Shell = field(default_factory=Shell)
    zona: Shell = field(default_factory=_zona_default)
    medium: Medium = field(default_factory=Medium)
    contact: Contact = field(default_factory=Contact)
    loading: Loading = field(default_factory=Loading)
    numerics: Numerics = field(default_factory=Numerics)
    mesh: Mesh = field(default_factory=Mesh)
    run: Run = field(default_factory=Run)
    units: Units = field(default_factory=Units)
    #: extra PETSc options of the implicit solver (prefix hatching_), e.g. snes_linesearch_type = "bt"
    petsc: dict = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The parameters as nested dicts (the TOML layout)."""
        return dataclasses.asdict(self)


TOP_LEVEL_KEYS = ("name", "description")
FREE_SECTION = "petsc"  # any key, values str / number / bool
SECTIONS = tuple(f.name for f in fields(Parameters) if f.name not in TOP_LEVEL_KEYS)


# ---------------------------------------------------------------- presets

def preset_names() -> list[str]:
    """Names of the presets shipped with the package."""
    files = resources.files("hatching_fenicsx.presets")
    return sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml"))


def preset_descriptions() -> dict[str, str]:
    """Each preset's name and its description."""
    return {name: load(name).description for name in preset_names()}


def _read_toml_text(source: str) -> tuple[str, str]:
    """Return (text, label) for a preset name or a TOML path."""
    if source in preset_names():
        text = resources.files("hatching_fenicsx.presets").joinpath(f"{source}.toml").read_text()
        return text, f"preset {source}"
    path = Path(source)
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        mode = None
    except (OSError, ValueError) as exc:  # a symbolic link loop, a name too long, a NUL in it
        raise ParameterError(f"parameter file {source!r} cannot be read ({getattr(exc, 'strerror', None) or exc})") \
            from None
    if path.suffix == ".toml" or mode is not None:
        if mode is None:
            raise ParameterError(f"parameter file {source!r} does not exist")
        if not stat.S_ISREG(mode):
            kind = "a folder" if stat.S_ISDIR(mode) else "a named pipe" if stat.S_ISFIFO(mode) else \
                "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else "not a regular file"
            raise ParameterError(f"parameter file {source!r} is {kind}: valid is a TOML file")
        try:
            return path.read_bytes().decode("utf-8"), str(path)
        except UnicodeDecodeError as exc:
            raise ParameterError(f"parameter file {source!r} is not UTF-8 text (byte {exc.object[exc.start]:#04x} "
                                 f"at position {exc.start})") from None
        except OSError as exc:
            raise ParameterError(f"parameter file {source!r} cannot be read ({exc.strerror or exc})") from None
    hint = difflib.get_close_matches(source, preset_names(), n=1)
    extra = f" (did you mean {hint[0]!r}?)" if hint else ""
    raise ParameterError(
        f"{source!r} is neither a preset ({', '.join(preset_names())}) nor a TOML file{extra}"
    )


def load(source: str, overrides: list[str] | tuple[str, ...] = ()) -> Parameters:
    """Parameters from a preset name or TOML path, with ``section.key=value`` overrides, validated."""
    text, label = _read_toml_text(source)
    return loads(text, label, overrides)


def loads(text: str, label: str = "input", overrides: list[str] | tuple[str, ...] = ()) -> Parameters:
    """Parameters from TOML text (``label`` names it in messages), with overrides, validated."""
    return _from_toml_data(_parse_toml(text, label), label, overrides)


def _from_toml_data(data: dict[str, Any], label: str, overrides) -> Parameters:
    """:func:`loads` of an already parsed TOML document."""
    if not data:
        raise ParameterError(f"{label} sets no parameter: give at least a name, e.g. name = \"my-case\" "
                             "(hatching show case1 prints every parameter)")
    params = from_dict(data, label)
    if overrides:
        params = apply_overrides(params, overrides)
    validate(params)
    return params


def flat(params: Parameters) -> dict:
    """``section.key`` -> value (top-level keys and the petsc table as one value each)."""
    out = {}
    for section, values in params.to_dict().items():
        if isinstance(values, dict) and section != FREE_SECTION:
            out.update({f"{section}.{key}": value for key, value in values.items()})
        else:
            out[section] = values
    return out


def differences(old: Parameters, new: Parameters) -> list[str]:
    """"key: old -> new" for every parameter that differs."""
    a, b = flat(old), flat(new)
    return [f"{key}: {a.get(key)!r} -> {b.get(key)!r}" for key in sorted(set(a) | set(b)) if a.get(key) != b.get(key)]


#: the implicit solver's own parameters, which the explicit scheme never reads (schemes/explicit.py; it takes the
#: stable step and reports no error, so the step controller's gain and tolerance do nothing there either)
IMPLICIT_SOLVER_KEYS = (FREE_SECTION, *(f"numerics.{key}" for key in (
    "newmark_beta", "newmark_gamma", "error_tolerance", "error_norm", "step_integral_gain", "max_newton_iterations",
    "jacobian_lag", "newton_rtol", "newton_update_fraction", "newton_atol", "newton_stol")))


def computes_the_same(a: Parameters, b: Parameters) -> bool:
    """Whether runs of ``a`` and ``b`` compute the same: equal parameters, but for those their scheme does not
    read (``IMPLICIT_SOLVER_KEYS`` when both run the explicit scheme)."""
    unread = IMPLICIT_SOLVER_KEYS if a.run.scheme == b.run.scheme == "explicit" else ()
    return all(d.partition(":")[0] in unread for d in differences(a, b))


#: parameters added after runs could be stored, each with the value that reproduces a run stored without it
#: (a fully resolved parameter set written before the key existed ran with that value, not today's default)
VALUE_BEFORE_ADDED = {"contact.end_facet": "quadratic", "numerics.step_integral_gain": 0.7, "numerics.jacobian_lag": 1,
                      "numerics.newton_update_fraction": math.inf, "numerics.stability_every": 0,
                      "blastocyst.stiffening": "reversible", "zona.stiffening": "reversible",
                      "run.stop_when_escaped": False, "numerics.quality_limit": -1.0, "run.t_end_hours": math.inf,
                      "geometry.rim_radius": 0.0}


def loads_stored(text: str, label: str) -> Parameters:
    """Parameters from a fully resolved set an earlier run stored (``to_toml``: a checkpoint's): a key added since
    takes its ``VALUE_BEFORE_ADDED``, so that the run continues as it was computed."""
    data = _parse_toml(text, label)
    missing = [f"{key}={str(value).lower() if isinstance(value, bool) else value}"
               for key, value in VALUE_BEFORE_ADDED.items()
               if isinstance(data.get(key.partition(".")[0]), dict)  # else from_dict names the section
               and key.partition(".")[2] not in data[key.partition(".")[0]]]
    return _from_toml_data(data, label, missing)


def load_stored(path: str) -> Parameters:
    """:func:`loads_stored` of a run folder's config.toml."""
    text, label = _read_toml_text(path)
    return loads_stored(text, label)


#: the refusal of a value too deeply nested for the TOML reader (Python's recursion limit)
NESTED_TOO_DEEPLY = "arrays or inline tables nested too deeply to be read (valid: a parameter is a number, string " \
    "or boolean)"


def _parse_toml(text: str, label: str) -> dict[str, Any]:
    """The TOML document as a dict; a syntax error names its line and quotes it."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        match = re.search(r"line (\d+)", str(exc))
        lines = text.splitlines()
        if match and 0 < int(match.group(1)) <= len(lines):
            quoted = lines[int(match.group(1)) - 1].strip()
            raise ParameterError(f"malformed TOML in {label}, line {match.group(1)} "
                                 f"({_shown(quoted)}): {exc}") from None
        raise ParameterError(f"malformed TOML in {label}: {exc}") from None
    except ValueError as exc:  # an integer beyond Python's 4300-digit conversion limit
        raise ParameterError(f"malformed TOML in {label}: {exc}".split("; use")[0]) from None
    except RecursionError:
        raise ParameterError(f"malformed TOML in {label}: {NESTED_TOO_DEEPLY}") from None


def _shown(value: Any, limit: int = 60) -> str:
    """``repr(value)``, shortened to ``limit`` characters for messages."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit - 15]}...({len(text)} characters)"


def from_dict(data: dict[str, Any], label: str = "input") -> Parameters:
    """Build parameters from a nested dict (TOML layout); unknown keys are errors."""
    params = Parameters()
    for key, value in data.items():
        if key in TOP_LEVEL_KEYS:
            params = replace(params, **{key: _coerce(key, value, str)})
        elif key in SECTIONS:
            if not isinstance(value, dict):
                raise ParameterError(f"{key} in {label} must be a table [{key}], got {_shown(value)}")
            for sub, subvalue in value.items():
                params = set_value(params, f"{key}.{sub}", subvalue)
        else:
            raise ParameterError(f"unknown section {key!r} in {label}{_suggest(key, list(SECTIONS) + list(TOP_LEVEL_KEYS))}")
    return params


def _suggest(word: str, choices: list[str]) -> str:
    hint = difflib.get_close_matches(word, choices, n=1)
    return f" (did you mean {hint[0]!r}?)" if hint else ""


def _coerce(key: str, value: Any, kind: type) -> Any:
    if kind is bool:
        if isinstance(value, bool):
            return value
        raise ParameterError(f"{key} = {_shown(value)}: expected true or false")
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(f"{key} = {_shown(value)}: expected a whole number")
        if abs(value) > MAX_WHOLE_NUMBER:
            raise ParameterError(f"{key} = {_shown(value)}: expected a whole number of at most {MAX_WHOLE_NUMBER:.0e}")
        return value
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f"{key} = {_shown(value)}: expected a number")
        try:
            number = float(value)
        except OverflowError:
            raise ParameterError(f"{key} = {_shown(value)}: expected a number of magnitude below 1.8e308") from None
        if 0 < abs(number) < sys.float_info.min:
            raise ParameterError(f"{key} = {_shown(value)}: a subnormal number, expected 0 or a magnitude of at "
                                 f"least {sys.float_info.min:.3g}")
        return number
    if kind is str:
        if not isinstance(value, str):
            raise ParameterError(f"{key} = {_shown(value)}: expected a string")
        return value
    raise TypeError(kind)


def set_value(params: Parameters, dotted: str, value: Any) -> Parameters:
    """A copy of ``params`` with ``section.key`` set to ``value`` (type-checked, not range-checked)."""
    section, _, key = dotted.partition(".")
    if section in TOP_LEVEL_KEYS and not key:
        return replace(params, **{section: _coerce(section, value, str)})
    if section not in SECTIONS or not key:
        raise ParameterError(
            f"unknown parameter {dotted!r}: expected section.key with section one of "
            f"{', '.join(SECTIONS)}{_suggest(section, list(SECTIONS))}"
        )
    if section == FREE_SECTION:
        if not isinstance(value, (str, int, float, bool)):
            raise ParameterError(f"{dotted} = {_shown(value)}: expected a string, number or boolean")
        if isinstance(value, int) and abs(value) > MAX_WHOLE_NUMBER:
            raise ParameterError(f"{dotted} = {_shown(value)}: expected a whole number of at most {MAX_WHOLE_NUMBER:.0e}")
        return replace(params, petsc={**params.petsc, key: value})
    group = getattr(params, section)
    hints = typing.get_type_hints(type(group))
    if key not in hints:
        choices = [f"{section}.{k}" for k in hints]
        raise ParameterError(f"unknown parameter {dotted!r}{_suggest(dotted, choices)}")
    new_group = replace(group, **{key: _coerce(dotted, value, hints[key])})
    return replace(params, **{section: new_group})


def parse_override(text: str) -> tuple[str, Any]:
    """Split ``section.key=value``; the value is read as a TOML value, else as a bare string."""
    if "=" not in text:
        raise ParameterError(f"--set {text!r}: expected section.key=value")
    key, _, raw = text.partition("=")
    key, raw = key.strip(), raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except ValueError:  # not a TOML value (TOMLDecodeError), or an integer beyond 4300 digits
        value = raw
    except RecursionError:
        raise ParameterError(f"{key} = {_shown(raw)}: {NESTED_TOO_DEEPLY}") from None
    return key, value


def apply_overrides(params: Parameters, overrides) -> Parameters:
    """``params`` with each ``section.key=value`` override applied (type-checked, not range-checked)."""
    for text in overrides:
        key, value = parse_override(text)
        params = set_value(params, key, value)
    return params


# ------------------------------------------------------------- validation

def _check(name: str, value, ok: bool, valid: str) -> None:
    if not ok:
        raise ParameterError(f"{name} = {_shown(value)} is out of range: valid is {valid}")


def _check_choice(name: str, value: str, choices: tuple[str, ...] | dict[str, str]) -> None:
    """ParameterError unless ``value`` is one of ``choices`` (a dict: each with what it means), which the
    message lists."""
    shown = [f'"{c}" ({choices[c]})' if isinstance(choices, dict) else f'"{c}"' for c in choices]
    _check(name, value, value in choices, " or ".join(shown) if len(shown) < 3 else
           f"{', '.join(shown[:-1])} or {shown[-1]}")


def _check_range(name: str, value: float, low: float, high: float, unit: str = "") -> None:
    """ParameterError unless ``low <= value <= high`` (which excludes NaN and, for a finite ``high``, inf)."""
    _check(name, value, low <= value <= high, f"{low:g} to {high:g}{unit}")


def _finite(x: float) -> bool:
    return math.isfinite(x)


def validate(p: Parameters) -> None:
    """Raise :class:`ParameterError` for the first out-of-range or inconsistent parameter: each section's own
    ranges (its ``check``), then what ties sections together."""
    _check("name", p.name, 0 < len(p.name) <= 100 and p.name not in (".", "..") and p.name.isprintable()
           and p.name == p.name.strip() and not any(c in p.name for c in "/\\"),
           "1 to 100 printable characters without / or \\, not starting or ending with a space (a folder name)")
    p.geometry.check()
    for body in ("blastocyst", "zona"):
        getattr(p, body).check(body)
    for section in (p.medium, p.contact, p.loading, p.numerics, p.mesh, p.run, p.units):
        section.check()
    g, n, r = p.geometry, p.numerics, p.run
    if g.with_zona:
        n_open = opening_elements(p)
        _check("geometry.theta0", g.theta0, n_open < zona_meridian_elements(p),
               "an opening that leaves at least one zona element")
        element = 180.0 / zona_meridian_elements(p)
        _check("geometry.theta0", g.theta0, g.theta0 == 0 or n_open >= 1,
               f"0 (a closed zona) or at least half a zona element, {element / 2:.4g} deg on this mesh "
               "(the opening is a whole number of elements)")
        _check("geometry.rim_radius", g.rim_radius, g.rim_radius == 0 or p.mesh.n_thickness >= 3,
               f"0 (a sharp rim) with mesh.n_thickness = {p.mesh.n_thickness} (a rounded rim needs >= 3: two "
               "elements across its corner and one beside it)")
        _check("geometry.rim_radius", g.rim_radius, g.rim_radius == 0 or n_open >= 1,
               "0 with a closed zona (geometry.theta0 = 0 has no rim)")
        fillet_deg = math.degrees(fillet_end(g.R_s, math.radians(meshed_theta0(p)), g.rim_radius))
        _check("geometry.rim_radius", g.rim_radius, fillet_deg <= 180.0 - element,
               f"a fillet that leaves at least one zona element beyond it: it ends at {fillet_deg:.4g} deg "
               f"(geometry.theta0 = {g.theta0:g} deg), the zona's last element begins at {180.0 - element:.4g} deg")
    if g.with_zona:
        stiffest = penalty_range(p)[1]
        _check("contact.penalty", p.contact.penalty, p.contact.penalty <= stiffest,
               f"<= {stiffest:.4g} E_i^a/R_i on this mesh ({PENALTY_STIFFNESS_MAX:g} x the softest E over the "
               "element size: stiffer springs hold the shells no better, they only shrink the time steps)")
    _check("run.t_end", r.t_end, r.t_end >= n.dt_min, f">= numerics.dt_min = {n.dt_min:g} t_i (inf: no limit)")
    _check("run.t_end_hours", r.t_end_hours, end_time(p) >= n.dt_min,
           f">= numerics.dt_min = {n.dt_min:g} t_i = {hours(n.dt_min, p.units):.3g} h (inf: no limit)")
    if r.scheme == "explicit":
        _check("numerics.rho", n.rho, n.rho > 0, '> 0 with run.scheme = "explicit" (central differences need a mass)')
        _check("loading.mode", p.loading.mode, p.loading.mode != "volume",
               '"pressure" or "influx" with run.scheme = "explicit" (a prescribed volume needs "implicit")')
        _check("numerics.stability_every", n.stability_every, n.stability_every == 0,
               '0 with run.scheme = "explicit" (the tangent analysed is the implicit scheme\'s)')
    _validate_drive(p)


MODES = ("pressure", "volume", "influx")
#: accepted time columns of a volume table and their unit in t_i (given the units)
TIME_COLUMNS = ("t_hours", "t")
VOLUME_COLUMN = "V/V0"
#: the first row of a table must be the stress-free reference state V/V0 = 1 to this tolerance (a measured
#: history is normalised by its first volume; the mesh's own V/V0 at rest differs from 1 by its geometry error)
TABLE_START_TOLERANCE = 1e-3


def read_volume_table(path: str, units: Units) -> tuple[np.ndarray, np.ndarray]:
    """(times [t_i], V/V0) of a CSV volume history, checked; one-line ParameterError otherwise.

    Columns: ``t_hours`` (hours) or ``t`` (t_i) and ``V/V0``; times strictly increasing from 0,
    the first V/V0 = 1 (the stress-free reference), all V/V0 finite and > 0.
    """
    name = "loading.volume_table"
    try:
        readable = Path(path).is_file()
    except (OSError, ValueError):  # a name too long for the file system, or with a NUL
        readable = False
    if not readable:
        raise ParameterError(f"{name} = {path!r}: no such file")
    file = Path(path)
    try:
        with open(file, newline="") as f:
            reader = csv.DictReader(f)
            header = [h.strip() for h in (reader.fieldnames or [])]
            rows = [{k.strip(): v for k, v in row.items() if k is not None} for row in reader]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ParameterError(f"{name} = {path!r}: unreadable CSV ({exc})") from None
    time_column = next((c for c in TIME_COLUMNS if c in header), None)
    if time_column is None or VOLUME_COLUMN not in header:
        raise ParameterError(f"{name} = {path!r}: columns {header} must include {VOLUME_COLUMN!r} and one of "
                             f"{' or '.join(repr(c) for c in TIME_COLUMNS)}")
    try:
        t = np.array([float(r[time_column]) for r in rows])
        v = np.array([float(r[VOLUME_COLUMN]) for r in rows])
    except (TypeError, ValueError):
        raise ParameterError(f"{name} = {path!r}: every row needs numbers in {time_column!r} and "
                             f"{VOLUME_COLUMN!r}") from None
    if time_column == "t_hours":
        t = t * 60.0 / units.t_i_minutes
    if len(t) < 2:
        raise ParameterError(f"{name} = {path!r}: {len(t)} rows, valid is at least 2")
    if not (np.isfinite(t).all() and np.isfinite(v).all()):
        raise ParameterError(f"{name} = {path!r}: a time or V/V0 is not finite")
    if t[0] != 0.0 or np.any(np.diff(t) <= 0):
        raise ParameterError(f"{name} = {path!r}: times must start at 0 and increase strictly")
    if abs(v[0] - 1.0) > TABLE_START_TOLERANCE or np.any(v <= 0):
        raise ParameterError(f"{name} = {path!r}: V/V0 must start at 1 (the stress-free reference, "
                             f"got {v[0]:g}) and stay > 0")
    return t, v


def _validate_drive(p: Parameters) -> None:
    """loading.* of the chosen mode (and its volume table, read here: before any work)."""
    ld, r = p.loading, p.run
    _check_choice("loading.mode", ld.mode, MODES)
    for key in ("vdot", "influx", "leak"):
        v = getattr(ld, key)
        _check(f"loading.{key}", v, _finite(v) and v >= 0, "a finite number >= 0")
    if ld.mode == "pressure":
        _check("loading.pdot", ld.pdot, ld.pdot > 0 or math.isfinite(end_time(p)),
               "> 0, or 0 with a finite run.t_end or run.t_end_hours (a constant zero pressure never ends by itself)")
    if ld.mode == "volume":
        _check("loading.vdot", ld.vdot, (ld.vdot > 0) != bool(ld.volume_table),
               '> 0 with loading.volume_table = "", or 0 with a table (mode "volume")')
        if ld.volume_table:
            read_volume_table(ld.volume_table, p.units)
        else:
            _check("run.t_end", r.t_end, math.isfinite(end_time(p)) or math.isfinite(r.volume_end),
                   "finite (or run.t_end_hours), or a finite run.volume_end (a volume rising for ever never ends by "
                   "itself)")
    elif ld.volume_table:
        _check("loading.volume_table", ld.volume_table, False, '"" (a table needs loading.mode = "volume")')
    if ld.mode == "influx":
        _check("loading.influx", ld.influx, ld.influx > 0, '> 0 (mode "influx")')
        _check("run.t_end", r.t_end, math.isfinite(end_time(p)) or math.isfinite(r.volume_end),
               'finite (or run.t_end_hours), or a finite run.volume_end (mode "influx" tends to a steady state, '
               'p = influx/leak)')
    _validate_valve(ld)


def _validate_valve(ld: Loading) -> None:
    """loading.collapse_stress, leak_open and collapse_to of the stress-triggered leak valve (mode "influx")."""
    _check("loading.collapse_stress", ld.collapse_stress, ld.collapse_stress > 0,
           "> 0 E_i^a (inf: no valve)")
    if math.isinf(ld.collapse_stress):
        return
    _check("loading.collapse_stress", ld.collapse_stress, ld.mode == "influx",
           'inf (no valve) unless loading.mode = "influx" (the valve changes the leak of the influx law)')
    _check("loading.leak_open", ld.leak_open, _finite(ld.leak_open) and ld.leak_open > ld.leak,
           f"finite and > loading.leak = {ld.leak:g} V0/(E_i^a t_i) (the open valve leaks more)")
    _check("loading.collapse_to", ld.collapse_to, 0 < ld.collapse_to < 1,
           "0 < collapse_to < 1 (a fraction of the excess volume V/V0 - 1 at the opening)")
    _check("loading.open_time", ld.open_time, ld.open_time > 0, "> 0 t_i (inf: sealed by the volume alone)")


#: contact.penalty's bound: the springs of an interface facet of length l, K/delta_n x l, at most this many times as
#: stiff as the element layer under it, about E l / L with L = min(element thickness, l) [see penalty_range]
PENALTY_STIFFNESS_MAX = 100.0


def penalty_range(p: Parameters) -> tuple[float, float]:
    """(softest meaningful, stiffest allowed) contact.penalty [E_i^a / R_i] for these shells and this mesh.

    Softest: the zona's membrane stiffness against a uniform push on its inner face, E_o h_o / R_s^2; softer
    springs overlap the shells by more than the zona expands (warned about).  The publication's 3 and 6 are
    5 and 10 times it.  Stiffest: ``PENALTY_STIFFNESS_MAX`` E_min / L, L = min(h / n_thickness, pi R_s / n) of
    either shell (E_min the softest modulus, n its meridian elements); stiffer springs hold the shells no better
    (they already overlap by less than 1/100 of what the element under them gives) but only shrink the time
    steps, and far beyond chatter into nonsense (refused; docs/model.md section 3).  The publication's mesh: 2500.
    """
    g, m = p.geometry, p.mesh
    moduli = [p.blastocyst.E_a, p.blastocyst.E_b, p.zona.E_a, p.zona.E_b]
    thickness = min(g.R_s - g.R_i, g.R_o - g.R_s) / (m.n_thickness * m.refine)
    facet = math.pi * g.R_s / max(m.n_meridian * m.refine, zona_meridian_elements(p))
    softest = min(p.zona.E_a, p.zona.E_b) * (g.R_o - g.R_s) / g.R_s ** 2
    return softest, PENALTY_STIFFNESS_MAX * min(moduli) / min(thickness, facet)


def zona_meridian_elements(p: Parameters) -> int:
    """The zona's meridian element count (n_meridian_zona or n_meridian, times refine)."""
    return (p.mesh.n_meridian_zona or p.mesh.n_meridian) * p.mesh.refine


#: radii allowed [R_i] (Gmsh's geometry tolerance is relative to the model size) and the thinnest shell [R_i]
RADIUS_RANGE = (1e-3, 1e3)
MIN_THICKNESS = 1e-3
#: the ranges of a meaningful value (beyond them a typo, or a number the solver's arithmetic overflows on):
#: Young's moduli [E_i^a], the smallest viscosity [E_i^a t_i], the penalty [E_i^a / R_i], the medium's
#: viscosity c_N and the density rho_N (normalised), time steps [t_i], the physical units (minutes, kPa, um)
MODULUS_RANGE = (1e-6, 1e6)
MIN_VISCOSITY = 1e-9
PENALTY_RANGE = (1e-6, 1e9)
MAX_MEDIUM_VISCOSITY = 1e9
MAX_DENSITY = 1e6
STEP_RANGE = (1e-15, 1e6)
UNIT_RANGE = (1e-9, 1e9)
#: numerics.KEY: (low, high, unit) of the tolerances and the stress limit
NUMERICS_RANGES = {
    "error_tolerance": (1e-12, 0.1, " R_i (a local error on the displacement increment)"),
    "newton_rtol": (1e-14, 0.5, " (a fraction of the step's first residual)"),
    "newton_atol": (1e-30, 1e-3, " (a residual norm, E_i^a R_i^2)"),
    "newton_stol": (1e-30, 1e-3, " (an update norm relative to the solution norm)"),
    "tau1_limit": (1e-6, math.inf, " (times the shell's current E; inf: no such stop, the default)"),
}
#: rough memory of one cell in a run: Jacobian, MUMPS factors, quadrature fields, forms [bytes]
BYTES_PER_CELL = 60e3


def _physical_memory() -> float:
    import os

    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 8e9


def opening_elements(p: Parameters) -> int:
    """Number of zona meridian elements in the opening: round(theta0 / (180 / n))."""
    n = zona_meridian_elements(p)
    return int(round(p.geometry.theta0 / (180.0 / n)))


def meshed_theta0(p: Parameters) -> float:
    """The opening angle the mesh actually has [degrees] (a whole number of elements)."""
    return opening_elements(p) * 180.0 / zona_meridian_elements(p)


# ----------------------------------------------------------------- output

def to_toml(p: Parameters) -> str:
    """The fully resolved parameters as TOML (``inf`` kept), readable by :func:`load`, each key with its
    meaning and unit as a comment above it (from the ``#:`` comments of the dataclasses here)."""
    data = p.to_dict()
    lines = [tomli_w.dumps({key: data[key]}).strip() for key in TOP_LEVEL_KEYS]
    for section in SECTIONS:
        group = getattr(p, section)
        lines += ["", f"[{section}]"]
        if section == FREE_SECTION:
            lines.insert(len(lines) - 1, "# free PETSc options of the implicit solver (prefix hatching_)")
            lines += [tomli_w.dumps({k: v}).strip() for k, v in data[section].items()]
            continue
        meanings = field_meanings(type(group))
        for key, value in data[section].items():
            if key in meanings:
                lines.append(f"# {meanings[key]}")
            lines.append(tomli_w.dumps({key: value}).strip())
    return "\n".join(lines) + "\n"


@functools.cache
def field_meanings(cls: type) -> dict[str, str]:
    """Field name -> its ``#:`` comment (the comment after the field or on the lines just above it; read from
    the source once per class; read only)."""
    import inspect

    meanings, pending = {}, []
    for line in inspect.getsource(cls).splitlines():
        text = line.strip()
        if text.startswith("#:"):
            pending.append(text[2:].strip())
            continue
        match = re.match(r"(\w+)\s*:\s*[^=]+=.*?(?:#:\s*(.*))?$", text)
        if match and not text.startswith(("def ", "return ")):
            comment = match.group(2) or " ".join(pending)
            if comment:
                meanings[match.group(1)] = comment
        pending = []
    return meanings


def from_physical(E_kPa: float, mu_kPa_min: float, units: Units = Units()) -> tuple[float, float]:
    """Convert a physical modulus [kPa] and viscosity [kPa min] to normalised units."""
    return E_kPa / units.E_kPa, mu_kPa_min / (units.E_kPa * units.t_i_minutes)


def hours(time: float, units: Units) -> float:
    """Normalised time [t_i] in hours."""
    return time * units.t_i_minutes / 60.0


def time_from_hours(h: float, units: Units) -> float:
    """A time in hours as normalised time [t_i] (the inverse of :func:`hours`)."""
    return h * 60.0 / units.t_i_minutes


def end_time(p: Parameters) -> float:
    """When the run ends at the latest by its time criteria [t_i]: the earlier of run.t_end and run.t_end_hours
    (inf: neither is set)."""
    return min(p.run.t_end, time_from_hours(p.run.t_end_hours, p.units))


def kilopascals(stress: float, units: Units) -> float:
    """A normalised stress or pressure [E_i^a] in kPa."""
    return stress * units.E_kPa


def micrometres(length: float, units: Units) -> float:
    """A normalised length [R_i] in um."""
    return length * units.R_i_um


def picolitres(volume: float, units: Units) -> float:
    """A normalised volume [R_i^3] in pL (1 pL = 1000 um^3)."""
    return volume * units.R_i_um ** 3 * 1e-3
