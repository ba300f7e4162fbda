"""One body's contact surface gathered on every rank: its facets ordered along the surface, its slave points.

Each facet is a quadratic curve in its parameter xi (0 at its first vertex, 1 at
its second), given by its values at xi = 0, 1/2, 1: the reference position and the
values of the basis functions of its 3 nodes (vertex, vertex, edge).  With
``contact.facet = "segment"`` the mid-point values become the vertex average (the
chord; the mid-side node carries no spring force).  With ``contact.end_facet =
"vertices"`` (the default) the quadratic facet at a free end keeps its rest shape and
moves with its two vertices only (the mid-point's basis values become the vertex
average): beyond a free end the facet continues along its end tangent, which on a
quadratic facet turns with the mid-side node four times as fast as the node moves
(docs/model.md §8.5).  With ``contact.facet = "smooth"`` the surface a master presents is
made of the facets' quartics with shared vertex tangents (smooth.py), through their
vertices.  The facets are ordered along the
surface (by polar angle; the opening rim's face after the zona's interface, by
radius) and oriented so that the second vertex of one is the first of the next.
The data are identical on every rank (a few hundred facets), so that the projection
needs no communication.
"""

from __future__ import annotations

import math

import basix
import dolfinx.fem as fem
import numpy as np

from ..state import MechanicsState
from .projection import MasterCurve, lagrange, rot90
from .smooth import smooth_facets


class Surface:
    """Gathered facet data of one body's contact surface (identical on every rank), its slave points (the
    Gauss points of a ``q``-point rule on each facet) and the surface it presents as a master (``smooth``:
    smooth.py; else the facets themselves)."""

    def __init__(self, seg_nodes, seg_X, seg_basis, seg_sign, free_start: bool, free_end: bool, q: int,
                 smooth: bool = False):
        self.seg_nodes = seg_nodes  #: (S, 3) global nodes (vertex, vertex, edge), ordered along the surface
        self.seg_X = seg_X  #: (S, 3, 2) reference positions at xi = 0, 1/2, 1 [R_i]
        self.seg_basis = seg_basis  #: (S, 3, 3) [point j, node b] basis values at xi = 0, 1/2, 1
        self.seg_sign = seg_sign  #: (S,) +1/-1: outward normal = sign * rot90(dx/dxi) / |dx/dxi|
        self.free_start, self.free_end = free_start, free_end  #: whether the surface's ends are free edges
        s, w = basix.make_quadrature(basix.CellType.interval, 2 * q - 1)
        L, dL = lagrange(s[:, 0])
        S = len(seg_nodes)
        self.points_X = np.einsum("qj,sjc->sqc", L, seg_X).reshape(-1, 2)  #: (P, 2) Gauss points at rest [R_i]
        self.point_facet = np.repeat(np.arange(S), len(w))  #: (P,) the facet of each point
        self.point_nodes = seg_nodes[self.point_facet]  #: (P, 3) nodes of each point's facet
        self.point_basis = np.einsum("qj,sjb->sqb", L, seg_basis).reshape(-1, 3)  #: (P, 3) basis values
        self.point_dbasis = np.einsum("qj,sjb->sqb", dL, seg_basis).reshape(-1, 3)  #: (P, 3) their d/dxi
        self.points_dX = np.einsum("qj,sjc->sqc", dL, seg_X).reshape(-1, 2)  #: (P, 2) dX/dxi at rest [R_i]
        self.rule_weights = np.tile(w, S)  #: (P,) weights of the facet rule on 0 <= xi <= 1
        #: (P,) quadrature weight x |dX/dxi| x 2 pi R (reference) [R_i^2]
        self.weights = self.rule_weights * np.linalg.norm(self.points_dX, axis=-1) * 2 * math.pi * self.points_X[:, 0]
        if smooth:
            master = smooth_facets(seg_nodes, seg_X, seg_basis)
        else:
            master = seg_nodes, seg_X, seg_basis
        #: the master facets: (S, n) their nodes, (S, K, 2) their control vectors at rest [R_i] and
        #: (S, K, n) the control vectors' basis values (K = 3 points, n = 3 nodes; smooth: K = 5, n = 7)
        self.master_nodes, self.master_X, self.master_basis = master
        self.point_rows = self.seg_rows = self.master_rows = None  #: rows in the gathered displacements (``index``)

    def index(self, nodes: np.ndarray) -> None:
        """Locate this surface's nodes among the sorted interface ``nodes`` (rows of the gathered displacements)."""
        self.point_rows = np.searchsorted(nodes, self.point_nodes)
        self.seg_rows = np.searchsorted(nodes, self.seg_nodes)
        self.master_rows = np.searchsorted(nodes, self.master_nodes)

    def current_points(self, u_nodes: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Current positions (len(points), 2) [R_i] of the slave points ``points``; u_nodes: gathered displacements."""
        return self.points_X[points] + np.einsum("pa,pac->pc", self.point_basis[points], u_nodes[self.point_rows[points]])

    def current_polyline(self, u_nodes: np.ndarray) -> np.ndarray:
        """(2 S + 1, 2) [R_i] the surface's facet points at xi = 0, 1/2 (each facet) and 1 (the last) in order:
        its vertices and mid-side nodes, current."""
        x = self.seg_X + np.einsum("sjb,sbc->sjc", self.seg_basis, u_nodes[self.seg_rows])  # (S, 3, 2)
        return np.concatenate([x[:, :2].reshape(-1, 2), x[-1:, 2]])

    def current_curve(self, u_nodes: np.ndarray, end_rounding: float) -> MasterCurve:
        """The surface as a master in its current configuration."""
        y = self.master_X + np.einsum("sjb,sbc->sjc", self.master_basis, u_nodes[self.master_rows])  # (S, K, 2)
        return MasterCurve(y, self.seg_sign, self.free_start, self.free_end, end_rounding)


class InterfaceNodes:
    """The nodes of all contact surfaces (sorted global indices) and the gathering of their displacements."""

    def __init__(self, state: MechanicsState, surfaces):
        imap = state.V.dofmap.index_map
        self.comm, n0 = state.shell_mesh.comm, imap.local_range[0]
        self.state = state
        self.nodes = np.unique(np.concatenate([s.seg_nodes.ravel() for s in surfaces]))  #: sorted global nodes
        owned = self.nodes[(self.nodes >= n0) & (self.nodes < n0 + imap.size_local)]
        self._owned_local = (owned - n0).astype(np.int32)
        self._gather_order = np.searchsorted(self.nodes, np.concatenate(self.comm.allgather(owned)))
        for surface in surfaces:
            surface.index(self.nodes)

    def displacements(self) -> np.ndarray:
        """Current displacements (len(nodes), 2) [R_i] of all interface nodes, gathered on every rank."""
        u = self.state.u.x.array.reshape(-1, 2)
        out = np.empty((len(self.nodes), 2))
        out[self._gather_order] = np.concatenate(self.comm.allgather(u[self._owned_local]))
        return out


def axis_nodes(state: MechanicsState) -> set:
    """Global indices of the nodes on the symmetry axis (of both bodies), on every rank."""
    sm, V = state.shell_mesh, state.V
    imap, comm = V.dofmap.index_map, sm.comm
    facets = np.concatenate([sm.facets("axis_blastocyst"), sm.facets("axis_zona")]).astype(np.int32)
    dofs = fem.locate_dofs_topological(V, 1, facets)
    local = dofs[dofs < imap.size_local].astype(np.int32)
    return set(np.concatenate(comm.allgather(imap.local_to_global(local))).tolist())


def _local_facets(state: MechanicsState, facet_names: list[str]):
    """This rank's facets of the named surfaces: (nodes, X, basis, sign, ordering key) per facet, unordered.

    The ordering key is the facet's polar angle (from the z axis), or for the opening
    rim's face theta0 - (radius - R_s), which puts the rim after the zona's interface."""
    sm, V = state.shell_mesh, state.V
    msh, imap = sm.mesh, V.dofmap.index_map
    facets = np.concatenate([sm.facets(n) for n in facet_names]).astype(np.int32)
    rim_facets = sm.facets("opening_rim") if "opening_rim" in facet_names else np.zeros(0, np.int32)
    pairs = np.asarray(fem.compute_integration_domains(
        fem.IntegralType.exterior_facet, msh.topology, facets)).reshape(-1, 2)  # owned facets only
    c_to_f = msh.topology.connectivity(2, 1)
    ref_vertices = basix.geometry(basix.CellType.quadrilateral)
    facet_vertices = basix.topology(basix.CellType.quadrilateral)[1]
    layout = V.dofmap.dof_layout
    scalar = V.element.basix_element
    cmap = msh.geometry.cmaps[0]
    geometry_element = basix.create_element(basix.ElementFamily.P, basix.CellType.quadrilateral,
                                            cmap.degree, basix.LagrangeVariant(cmap.variant))
    x_geom = msh.geometry.x[:, :2]
    gdofs = msh.geometry.dofmaps[0]
    theta0 = math.radians(sm.theta0_deg)
    R_s = state.params.geometry.R_s
    xi = np.array([0.0, 0.5, 1.0])
    nodes, X, B, sign, key = [], [], [], [], []
    for cell, lf in pairs:
        v0, v1 = facet_vertices[lf]
        ref = ref_vertices[v0][None, :] + xi[:, None] * (ref_vertices[v1] - ref_vertices[v0])[None, :]
        closure = layout.entity_closure_dofs(1, lf)  # the facet's vertex, vertex, edge dofs
        cx = x_geom[gdofs[cell]]
        Xf = geometry_element.tabulate(0, ref)[0, :, :, 0] @ cx
        nodes.append(imap.local_to_global(V.dofmap.cell_dofs(cell)[closure].astype(np.int32)))
        X.append(Xf)
        B.append(scalar.tabulate(0, ref)[0, :, :, 0][:, closure])
        sign.append(1.0 if np.dot(rot90(Xf[2] - Xf[0]), Xf[1] - cx.mean(axis=0)) > 0 else -1.0)
        rim = c_to_f.links(cell)[lf] in rim_facets
        key.append(theta0 - (np.hypot(*Xf[1]) - R_s) if rim else math.atan2(Xf[1, 0], Xf[1, 1]))
    return nodes, X, B, sign, key


def gather_surface(state: MechanicsState, facet_names: list[str], q: int, facet: str, end_by_vertices: bool,
                   on_axis: set, end_facets: int = 1) -> Surface:
    """The facets of the named surfaces, gathered on every rank, ordered and oriented along the surface.

    ``q`` slave points per facet; ``facet``: "quadratic", "segment" (straight facets) or "smooth"
    (the master surface of smooth.py); ``end_by_vertices``: the facet at
    each free end moved by its two vertices only, after the last ``end_facets`` facets there were
    merged into one (``merge_end``); ``on_axis``: the nodes on the symmetry axis
    (an end there is not free: the surface continues by symmetry)."""
    comm, chord = state.shell_mesh.comm, facet == "segment"

    def gather(items, shape, dtype=float):
        local = np.array(items, dtype=dtype).reshape(-1, *shape) if items else np.zeros((0, *shape), dtype)
        return np.concatenate(comm.allgather(local))

    nodes, X, B, sign, key = _local_facets(state, facet_names)
    nodes, X, B = gather(nodes, (3,), np.int64), gather(X, (3, 2)), gather(B, (3, 3))
    sign, key = gather(sign, ()), gather(key, ())
    order = np.argsort(key, kind="stable")
    nodes, X, B, sign = nodes[order], X[order], B[order], sign[order]
    for k in range(len(nodes)):  # orient along the surface: the 2nd vertex of one is the 1st of the next
        nxt = nodes[k + 1, :2] if k + 1 < len(nodes) else ()
        prv = nodes[k - 1, :2] if k > 0 else ()
        if nodes[k, 0] in nxt or nodes[k, 1] in prv:
            nodes[k] = nodes[k, [1, 0, 2]]
            X[k] = X[k, ::-1]
            B[k] = B[k, ::-1][:, [1, 0, 2]]
            sign[k] = -sign[k]
    free_start = len(nodes) > 0 and int(nodes[0, 0]) not in on_axis
    free_end = len(nodes) > 0 and int(nodes[-1, 1]) not in on_axis
    if end_facets > 1 and free_end:
        nodes, X, B, sign = merge_end(nodes, X, B, sign, end_facets)
    if end_facets > 1 and free_start:
        nodes, X, B, sign = _reversed(*merge_end(*_reversed(nodes, X, B, sign), end_facets))
    by_vertices = np.full(len(nodes), chord)  # facets whose mid-side node carries no spring force
    if end_by_vertices and len(nodes):
        by_vertices[0] |= free_start
        by_vertices[-1] |= free_end
    B[by_vertices, 1] = 0.5 * (B[by_vertices, 0] + B[by_vertices, 2])
    if chord:  # straight facets: the mid-point's position becomes the vertex average too
        X[:, 1] = 0.5 * (X[:, 0] + X[:, 2])
    return Surface(nodes, X, B, sign, free_start, free_end, q, smooth=facet == "smooth")


def _reversed(nodes, X, B, sign):
    """The chain of facets in the opposite order and orientation (each facet's vertices swapped)."""
    return (nodes[::-1][:, [1, 0, 2]], X[::-1][:, ::-1], B[::-1][:, ::-1][:, :, [1, 0, 2]], -sign[::-1])


def merge_end(nodes, X, B, sign, n: int):
    """The chain with its last ``n`` facets (the unrefined mesh's end facet at mesh.refine = n) merged into
    one: vertices the first one's first and the last one's second vertex, its rest shape the quadratic
    through their rest points and the group's middle point, its mid-point moving as the vertex average
    (so its third node, the group's middle node, carries no spring force).  Beyond the free end the facet
    continues along its end tangent, which then turns with the vertices' relative displacement over the
    unrefined facet's length on every level, not over one facet of the refined mesh (docs/model.md §8.5)."""
    n = min(n, len(nodes))
    if n <= 1:
        return nodes, X, B, sign
    first, last = len(nodes) - n, len(nodes) - 1
    middle = first + n // 2
    if n % 2:  # the middle facet's mid-point
        mid_node, mid_X = nodes[middle, 2], X[middle, 1]
    else:  # the vertex between the two middle facets
        mid_node, mid_X = nodes[middle, 0], X[middle, 0]
    merged_nodes = np.array([[nodes[first, 0], nodes[last, 1], mid_node]])
    merged_X = np.stack([X[first, 0], mid_X, X[last, 2]])[None]
    merged_B = np.array([[[1.0, 0.0, 0.0], [0.5, 0.5, 0.0], [0.0, 1.0, 0.0]]])
    keep = slice(0, first)
    return (np.concatenate([nodes[keep], merged_nodes]), np.concatenate([X[keep], merged_X]),
            np.concatenate([B[keep], merged_B]), np.concatenate([sign[keep], sign[last:]]))
