"""The distortion of the deformed elements: how far the mesh is from failing the discretisation.

For a cell with reference coordinates xi, its current map is x(xi) = X(xi) + u(X(xi)), with Jacobian

    J_x = (I + grad u) J_X                 (the in-plane 2 x 2 part; J_X that of the reference cell)

* ``quality``: min det J_x / max det J_x over the cell's 3 x 3 Gauss points (1: an affine cell, -> 0: one side
  collapsing, < 0: the cell has folded over);
* ``smallest angle``: the smallest interior angle between the two edges leaving a vertex, from the tangent
  vectors J_x e_1, J_x e_2 at the four vertices of the reference cell [degrees] (90 on a rectangle).

The worst cell of the committed state (the lowest quality; where it is: body, reference polar angle from +z)
goes to the history; its per-cell values to fields.bp.  Collective.

Neither measure sees the bowing of the element edges that the 2 x 2 rule of the stress work leaves unresisted
(docs/numerical_method.md, "Discretisation"): on a surface it shows as a zigzag of the node polyline (vertex,
mid-side node, vertex, ...), measured by :func:`zigzag`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import basix
import dolfinx.fem as fem
import numpy as np
import ufl
from mpi4py import MPI

from .state import MechanicsState

#: Gauss points per direction at which the Jacobian determinant is compared
GAUSS_POINTS = 3
#: the reference cell's vertices and, at each, the sign of e_1 . e_2 that gives the interior angle
VERTICES = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
VERTEX_SIGNS = np.array([1.0, -1.0, 1.0, -1.0])


@dataclass
class WorstElement:
    """The worst cell of a state: its quality, smallest angle [deg], body and reference polar angle [deg]."""
    quality: float
    smallest_angle: float
    body: str
    polar_angle: float


class ElementQuality:
    """Quality and smallest angle of every cell of the committed state u_n (module docstring)."""

    def __init__(self, state: MechanicsState):
        sm = state.shell_mesh
        msh = sm.mesh
        self.comm = sm.comm
        self.owned = state.stress_points.owned_cells  #: body -> this rank's owned cells
        Jx = ufl.dot(ufl.Identity(2) + ufl.grad(state.u_n), ufl.Jacobian(msh))
        gauss, _ = basix.make_quadrature(basix.CellType.quadrilateral, 2 * GAUSS_POINTS - 1)
        self._determinant = fem.Expression(ufl.det(Jx), gauss)
        self._tangents = fem.Expression(Jx, VERTICES)
        self._midpoint = fem.Expression(ufl.SpatialCoordinate(msh), np.array([[0.5, 0.5]]))
        self.msh = msh

    def cell_values(self, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(quality, smallest angle [deg]) of the given local cells."""
        if len(cells) == 0:
            return np.zeros(0), np.zeros(0)
        det = self._determinant.eval(self.msh, cells).reshape(len(cells), -1)
        top = det.max(axis=1)
        quality = det.min(axis=1) / np.where(top > 0, top, 1.0)
        quality[top <= 0] = -1.0  # folded everywhere
        J = self._tangents.eval(self.msh, cells).reshape(len(cells), len(VERTICES), 2, 2)
        e1, e2 = J[..., :, 0], J[..., :, 1]
        cosine = VERTEX_SIGNS * (e1 * e2).sum(-1) / (np.linalg.norm(e1, axis=-1) * np.linalg.norm(e2, axis=-1))
        angle = np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0)))
        return quality, angle.min(axis=1)

    def worst(self) -> WorstElement:
        """The cell of the lowest quality over every body and rank (the smallest angle over all cells)."""
        best = (math.inf, "", 0.0)
        smallest = math.inf
        for body, cells in self.owned.items():
            quality, angle = self.cell_values(cells)
            if len(cells) == 0:
                continue
            smallest = min(smallest, float(angle.min()))
            k = int(quality.argmin())
            if quality[k] < best[0]:
                R, Z = self._midpoint.eval(self.msh, cells[k:k + 1]).reshape(2)
                best = (float(quality[k]), body, math.degrees(math.atan2(R, Z)))
        worst = min(self.comm.allgather(best), key=lambda item: item[0])
        return WorstElement(worst[0], self.comm.allreduce(smallest, MPI.MIN), worst[1], worst[2])


def zigzag(polyline: np.ndarray) -> np.ndarray:
    """(N - 4,) [deg] the zigzag of a node polyline (N, 2) at each run of three successive interior nodes.

    With t_k the turning angle at node k (the change of direction between its two chords), the zigzag of the
    run (k - 1, k, k + 1) is min(|t_k-1|, |t_k|, |t_k+1|) where the turns alternate in sign along it, else 0:
    0 on any smoothly curved stretch, at a lone kink (a corner) and at an inflection (the zona's convex fillet
    meeting its concave interface), 2 atan(d / c) where every second node stands d off a straight line of node
    spacing c.
    """
    chords = np.diff(np.asarray(polyline, dtype=float), axis=0)
    t = np.degrees(np.diff(np.unwrap(np.arctan2(chords[:, 1], chords[:, 0]))))
    alternating = (t[:-2] * t[1:-1] < 0) & (t[1:-1] * t[2:] < 0)
    least = np.minimum(np.minimum(np.abs(t[:-2]), np.abs(t[1:-1])), np.abs(t[2:]))
    return np.where(alternating, least, 0.0)
