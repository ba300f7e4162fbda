"""Axisymmetric finite-deformation kinematics in the meridian half-plane (docs/model.md §2).

Components are ordered (r, z, theta).  For u = (u_r, u_z):

    F = [[1 + du_r/dR, du_r/dZ, 0], [du_z/dR, 1 + du_z/dZ, 0], [0, 0, 1 + u_r/R]]

and every volume or surface integral carries the factor 2 pi R of the
reference radius.
"""

from __future__ import annotations

import math

import ufl


def radius(mesh):
    """Reference radius R (UFL)."""
    return ufl.SpatialCoordinate(mesh)[0]


def weight(mesh):
    """The axisymmetric weight 2 pi R."""
    return 2.0 * math.pi * radius(mesh)


def gradient(u, mesh):
    """The 3x3 axisymmetric gradient Grad u of a vector field u = (u_r, u_z) (with the hoop term u_r/R)."""
    R = radius(mesh)
    g = ufl.grad(u)
    return ufl.as_tensor([[g[0, 0], g[0, 1], 0.0], [g[1, 0], g[1, 1], 0.0], [0.0, 0.0, u[0] / R]])


def deformation_gradient(u, mesh):
    """F = I + Grad u (3x3, axisymmetric)."""
    return ufl.Identity(3) + gradient(u, mesh)


def stress_tensor(t):
    """3x3 symmetric tensor from its 4 axisymmetric components (rr, zz, theta-theta, rz)."""
    return ufl.as_tensor([[t[0], t[3], 0.0], [t[3], t[1], 0.0], [0.0, 0.0, t[2]]])


def stress_components(T):
    """The 4 stored components (rr, zz, theta-theta, rz) of a 3x3 symmetric tensor."""
    return ufl.as_vector([T[0, 0], T[1, 1], T[2, 2], T[0, 1]])


def in_plane(v):
    """3-vector (r, z, 0) from a 2-vector."""
    return ufl.as_vector([v[0], v[1], 0.0])
