"""The principle of virtual work [Eq. 2] in UFL, shared by the implicit and explicit schemes.

    R(u; du) =  sum_bodies  int tau : (dF F^{-1}) 2piR dA          stress work
              + int (c v + rho a) . du 2piR dA                      viscous medium [Eq. 3], inertia (M (c v + rho a))
              + int p J F^{-T} N . du 2piR dS_p                     follower pressure
              - (interface springs, see contact/)                 [Eqs. 4, 5]

Sign: N is the outward normal of the blastocyst on rho = R_i (pointing into
the cavity), so the pressure pushes the shell outwards.  The stress tau is
either the update tau_{n+1}(u) (implicit: its derivative is the consistent
tangent) or the committed tau_n (explicit), both from stress_points.py.  Each
measure has its Gauss rule set explicitly: stress work ``stress_points``^2 (the
rule of the stress points), inertia and viscous force ``mass_points``^2,
pressure ``pressure_points`` per facet.
"""

from __future__ import annotations

import math

import dolfinx.fem as fem
import numpy as np
import ufl

from . import kinematics as kin
from .state import MechanicsState


class VirtualWork:
    """UFL forms and the constants they depend on (dt, p); the stresses and their rule from ``state.stress_points``."""

    def __init__(self, state: MechanicsState):
        self.state = state
        self.stress_points = state.stress_points
        p = state.params
        sm = state.shell_mesh
        msh = sm.mesh
        self.mesh = msh
        self.bodies = self.stress_points.bodies
        self.dt = fem.Constant(msh, 1.0)  #: the step [t_i] of the rates
        self.pressure = fem.Constant(msh, 0.0)  #: the cavity pressure p [E_i^a]
        self.w = kin.weight(msh)
        n = p.numerics
        self.dx_mass = sm.dx(None, n.mass_points)
        self.ds_pressure = sm.ds("pressure", n.pressure_points)
        self.du = ufl.TestFunction(state.V)
        self.set_time_step(n.dt_initial)

    def set_time_step(self, dt: float) -> None:
        """Set dt [t_i] and the step moduli of the stress points (the relaxation factors depend on dt)."""
        self.dt.value = dt
        self.stress_points.set_time_step(dt)

    def F(self, u):
        """The deformation gradient of the displacement ``u`` (3x3, axisymmetric)."""
        return kin.deformation_gradient(u, self.mesh)

    # --------------------------------------------------------------- forms
    def stress_work(self, stresses: dict, u):
        """sum_b int tau_b : (dF F^{-1}) 2piR dA, with ``stresses[b]`` the Kirchhoff stress of body b."""
        dF = kin.gradient(self.du, self.mesh)
        Finv = ufl.inv(self.F(u))
        dx = self.stress_points.dx
        return sum(ufl.inner(stresses[b], ufl.dot(dF, Finv)) * self.w * dx[b] for b in self.bodies)

    def pressure_work(self, u, pressure=None):
        """int p J F^{-T} N . du 2piR dS on rho = R_i (follower load); p the constant ``self.pressure``
        unless ``pressure`` is given (1.0: the load vector per unit pressure)."""
        F = self.F(u)
        N = kin.in_plane(ufl.FacetNormal(self.mesh))
        p = self.pressure if pressure is None else pressure
        traction = p * ufl.det(F) * ufl.dot(ufl.inv(F).T, N)
        return ufl.dot(traction, kin.in_plane(self.du)) * self.w * self.ds_pressure

    def mass(self, trial):
        """int trial . du 2piR dA with the rule of the inertia and viscous force: the mass matrix M (rho = 1), by
        which both schemes write those terms, M (c v + rho a) [Eqs. 2, 3] (schemes/mass_terms.py, explicit.py)."""
        return ufl.dot(trial, self.du) * self.w * self.dx_mass

    def cavity_volume(self, u):
        """Volume enclosed by the deformed pressure surface: -(1/3) int x . (J F^{-T} N) 2piR dS."""
        F = self.F(u)
        N = kin.in_plane(ufl.FacetNormal(self.mesh))
        x = kin.in_plane(ufl.SpatialCoordinate(self.mesh) + u)
        return -ufl.dot(x, ufl.det(F) * ufl.dot(ufl.inv(F).T, N)) / 3.0 * self.w * self.ds_pressure

    def cavity_volume_derivative(self, u):
        """dV/du . du: the exact derivative of the discrete ``cavity_volume`` (a linear form)."""
        return ufl.derivative(self.cavity_volume(u), u, self.du)

    def kinetic_energy(self, rho: float, v):
        """(1/2) int rho v.v 2piR dA [E_i^a R_i^3] of the velocity ``v``."""
        return 0.5 * rho * ufl.dot(v, v) * self.w * self.dx_mass

    def reference_cavity_volume(self) -> float:
        """V0 = 4 pi R_i^3 / 3 [R_i^3], the cavity of the reference sphere."""
        return 4.0 * math.pi * self.state.params.geometry.R_i ** 3 / 3.0


def axis_condition(state: MechanicsState) -> fem.DirichletBC:
    """u_r = 0 on the symmetry axis r = 0 of both shells (a zero Function: S2 dofs are not point values)."""
    sm = state.shell_mesh
    facets = np.concatenate([sm.facets("axis_blastocyst"), sm.facets("axis_zona")])
    V0, _ = state.V.sub(0).collapse()
    zero = fem.Function(V0)
    dofs = fem.locate_dofs_topological((state.V.sub(0), V0), 1, facets)
    return fem.dirichletbc(zero, dofs, state.V.sub(0))

