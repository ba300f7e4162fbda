"""The mechanics of the two shells, independent of how time is stepped: mesh, kinematics, the
hypoelastic-viscous material and its stress points, the virtual-work forms, the cavity's load law,
the contact springs, the observables and the closed forms they are checked against.

Imports only the package's bottom modules (parameters, timing, geometry)."""
