"""Frictionless penalty springs between the two shells with large sliding [docs/model.md §3, Eqs. 4-5].

Geometry of one pass (slave points of one body against the other body, the master)::

        slave point x_s (Gauss point of a slave facet, current position)
             *
             |  g = (x_s - x_m(xi)) . n      (g < 0: interpenetration)
    x_1 o----+------------o x_2         master facet x_m(xi), 0 <= xi <= 1 (quadratic: the
             x_m(xi)                    element's own facet, or its chord with contact.facet = "segment")
             n: unit normal at x_m(xi) pointing OUT of the master body

Traction on the slave T = -(K/delta_n) g n for g <= 0, 0 otherwise, and its
virtual work [Eq. 4] per pass w_pass * int T . d[u] dS over the slave's
*current* interface (``contact.area = "current"``: dS = 2 pi r |dx/dxi| dxi, as
the publication writes it) or over its *reference* interface (``"reference"``:
2 pi R |dX/dxi| dxi, which makes the springs the gradient of the energy
w_pass * int 1/2 (K/delta_n) <-g>^2 dS).  The Jacobian is the exact derivative
(the normal and the projection xi move with the master's nodes, which couples
the shells and keeps Newton quadratic while they slide; with the current area
the weight moves with the slave's nodes too, which makes it unsymmetric).
The symmetric two-pass scheme (default) runs blastocyst -> zona and zona ->
blastocyst with w_pass = 1/2 each, so the penalty means the same in one- and
two-pass runs; one-pass uses the blastocyst's points only (w_pass = 1).

The master facet is by default the element's own quadratic facet (so the two
meshes' surfaces coincide at rest); ``contact.facet = "segment"`` uses the
straight chord between its vertices as the publication did, for both roles of
a surface: its slave points lie on the chords and move with the two vertices
(the mid-side nodes carry no spring force), so matching meshes coincide at
rest (measured gap 3e-11 R_i on the published mesh) and non-matching ones
overlap by up to the sagitta l^2/(8R).  Chords have no curvature, so the
closest point is unique however deep a point penetrates; quadratic facets
are the more accurate surface (closed-zona checks, patch test) but their
projection becomes ill-posed where a point penetrates as deep as the facet's
radius of curvature (see the presets case2, case4, case6).

Large sliding: the closest facet is searched at every residual evaluation
from the current positions: the closest point is projected onto every
candidate facet curve (Newton's method, Gauss-Newton where the distance is not
convex in xi, i.e. far from a strongly curved facet) and the closest facet wins.  At the start of each step the candidate facets
of every point are fixed (a window of ``WINDOW`` facets on each side of its
current closest facet along the master surface) and the Jacobian's sparsity
pattern is enlarged for them; if a point's closest facet leaves its window
during the step, the step is rejected (and retried smaller).  A point whose
projection falls beyond a free end of the master surface (the zona's rim
corner at theta0) slides off through the opening: its spring fades out over
``contact.end_rounding`` facet lengths (a rounded corner, see ``_end_factor``;
0 releases it at once, which makes the residual discontinuous); there the end
facet is continued by its tangent line (a quadratic extrapolated that far may
curl back on a distorted corner element).
With ``contact.rim = true`` the zona's opening rim face belongs to the zona's
contact surface, so the blastocyst cannot pass through the rim corner.  At the
symmetry axis the surface continues by symmetry: points there stay paired.

Vertices: the facets' normals jump at a vertex (by the small angle between
two quadratic facets), so a point whose closest point is a vertex would flip
between the two facets from one Newton iterate to the next and the residual
would stall at (spring force x kink angle), ~1e-8 here: on non-matching meshes
points sit exactly at vertices by symmetry.  Within a step a point therefore
keeps the facet of its previous evaluation while its parameter stays within
``VERTEX_HYSTERESIS`` beyond the facet's ends (the quadratic continued by a
thousandth of a facet), and changes facet only past that.  A point that has
penetrated a kink of the master surface (the zona's crushed rim corner,
measured: normals 40 deg apart, penetration 0.03 R_i) projects beyond the ends of
both facets, by a quarter facet each; it keeps its facet while no other facet
contains its projection (up to ``KINK_HYSTERESIS``), otherwise Newton cycles
between the two normals (measured: residual 2e-7 -> 2e-2 and back).

Parallel: the interface data (a few hundred points) are gathered on every
rank once; the interface displacements are gathered at each evaluation; each
rank adds the contributions to its own rows of the residual and Jacobian.
"""

from __future__ import annotations

import logging
import math

import basix
import dolfinx.fem as fem
import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from .state import MechanicsState
from ..timing import Timings

log = logging.getLogger(__name__)

#: candidate facets on each side of a point's closest facet, fixed within a step
WINDOW = 4
#: a point is a candidate when closer than this to the master surface at the step start [R_i]
SEARCH_RADIUS = 0.1
#: tolerance on xi at the free ends of a master surface
END_TOLERANCE = 1e-6
#: Newton iterations of the closest-point projection on the candidate facets (to choose one) ...
SELECTION_ITERATIONS = 3
#: ... and at most on the chosen facet (to roundoff)
PROJECTION_ITERATIONS = 10
#: a point keeps its facet while its parameter stays within [-h, 1 + h] (hysteresis at vertices)
VERTEX_HYSTERESIS = 1e-3
#: ... and within [-h, 1 + h] with this h while no other facet contains its projection (inside a kink)
KINK_HYSTERESIS = 0.5
#: a zona point counts as touching the blastocyst while its gap is below this [R_i] (5 % of the zona's
#: thickness): with the viscous medium the shells stay a hair apart in places (gaps ~1e-4 R_i) long before
#: they separate
TOUCHING_GAP = 0.01


def _rot90(v):
    return np.stack([-v[..., 1], v[..., 0]], axis=-1)


_SECOND_DERIVATIVE = np.array([4.0, -8.0, 4.0])


def _lagrange(xi):
    """Quadratic Lagrange basis on the nodes 0, 1/2, 1 and its first derivative, (..., 3) each."""
    xi = np.asarray(xi, dtype=float)[..., None]
    L = np.concatenate([2 * (xi - 0.5) * (xi - 1), -4 * xi * (xi - 1), 2 * xi * (xi - 0.5)], axis=-1)
    dL = np.concatenate([4 * xi - 3, 4 - 8 * xi, 4 * xi - 1], axis=-1)
    return L, dL


def _facet_basis(xi, linear):
    """Basis of a facet curve at xi and its first and second xi-derivatives, (..., 3) each.

    The quadratic Lagrange basis, except where ``linear``: there the facet is continued
    beyond its nearer end by its tangent line at that end (C1; used beyond a free end).
    """
    xi = np.asarray(xi, dtype=float)
    end = np.minimum(np.maximum(xi, 0.0), 1.0)  # (np.clip is several times slower on small arrays)
    L, dL = _lagrange(np.where(linear, end, xi))
    lin = np.asarray(linear)[..., None]
    L = np.where(lin, L + (xi - end)[..., None] * dL, L)
    d2L = np.where(lin, 0.0, np.broadcast_to(_SECOND_DERIVATIVE, L.shape))
    return L, dL, d2L


class _Surface:
    """Gathered facet data of one body's contact surface (identical on every rank).

    Each facet is a quadratic curve in its parameter xi (0 at its first vertex, 1
    at its second), given by its values at xi = 0, 1/2, 1: reference position
    ``seg_X`` and the values ``seg_basis`` of the basis functions of its 3 nodes.
    """

    def __init__(self, seg_nodes, seg_X, seg_basis, seg_sign, free_start, free_end, q: int):
        self.seg_nodes = seg_nodes  #: (S, 3) global nodes (vertex, vertex, edge), ordered along the surface
        self.seg_X = seg_X  #: (S, 3, 2) reference positions at xi = 0, 1/2, 1
        self.seg_basis = seg_basis  #: (S, 3, 3) [point j, node b] basis values at xi = 0, 1/2, 1
        self.seg_sign = seg_sign  #: (S,) +1/-1: outward normal = sign * rot90(dx/dxi) / |dx/dxi|
        self.free_start, self.free_end = free_start, free_end  #: whether the surface's ends are free edges
        s, w = basix.make_quadrature(basix.CellType.interval, 2 * q - 1)
        L, dL = _lagrange(s[:, 0])
        S = len(seg_nodes)
        self.points_X = np.einsum("qj,sjc->sqc", L, seg_X).reshape(-1, 2)  #: (P, 2) Gauss points at rest
        self.point_nodes = np.repeat(seg_nodes, len(w), axis=0)  #: (P, 3) nodes of each point's facet
        self.point_basis = np.einsum("qj,sjb->sqb", L, seg_basis).reshape(-1, 3)  #: (P, 3) basis values
        self.point_dbasis = np.einsum("qj,sjb->sqb", dL, seg_basis).reshape(-1, 3)  #: (P, 3) their d/dxi
        self.points_dX = np.einsum("qj,sjc->sqc", dL, seg_X).reshape(-1, 2)  #: (P, 2) dX/dxi at rest
        self.rule_weights = np.tile(w, S)  #: (P,) weights of the facet rule on 0 <= xi <= 1
        #: (P,) quadrature weight x |dX/dxi| x 2 pi R (reference)
        self.weights = self.rule_weights * np.linalg.norm(self.points_dX, axis=-1) * 2 * math.pi * self.points_X[:, 0]


class PenaltyInterface:
    """The penalty springs between the shells' interfaces [Eqs. 4-5]: their residual, Jacobian and observables."""
    def __init__(self, state: MechanicsState, timings: Timings | None = None):
        self.state = state
        self.timings = timings if timings is not None else Timings()
        p = state.params
        self.penalty = p.contact.penalty
        self.coupling = p.contact.coupling
        self.end_rounding = p.contact.end_rounding
        self.current_area = p.contact.area == "current"
        self.comm = state.shell_mesh.comm
        self.R_i = p.geometry.R_i
        self.imap = state.V.dofmap.index_map
        self.n0 = self.imap.local_range[0]
        self.n_owned = self.imap.size_local
        self.on_axis = self._axis_nodes()
        zona_facets = ["interface_zona"] + (["opening_rim"] if p.contact.rim else [])
        q, chord = p.contact.points_per_facet, p.contact.facet == "segment"
        self.surfaces = {
            "blastocyst": self._gather_surface(["interface_blastocyst"], q, chord),
            "zona": self._gather_surface(zona_facets, q, chord),
        }
        if p.contact.two_pass:
            self.passes = [("blastocyst", "zona", 0.5), ("zona", "blastocyst", 0.5)]
        else:
            self.passes = [("blastocyst", "zona", 1.0)]
        self.nodes = np.unique(np.concatenate([s.seg_nodes.ravel() for s in self.surfaces.values()]))
        owned = self.nodes[(self.nodes >= self.n0) & (self.nodes < self.n0 + self.n_owned)]
        self._owned_local = (owned - self.n0).astype(np.int32)
        self._gather_order = np.searchsorted(self.nodes, np.concatenate(self.comm.allgather(owned)))
        for surface in self.surfaces.values():  # rows of the gathered displacements
            surface.point_rows = np.searchsorted(self.nodes, surface.point_nodes)
            surface.seg_rows = np.searchsorted(self.nodes, surface.seg_nodes)
        self.candidates: dict = {}
        self.held: dict = {}  #: (slave, master) -> facet of each candidate point at its last evaluation
        self.pairing_escaped = False
        self._bc_dofs = None
        self._pattern_key = None
        self._matrix = None
        self._install = None

    # ------------------------------------------------------------ set-up
    def _gather_surface(self, facet_names: list[str], q: int, chord: bool) -> _Surface:
        """The facets of a contact surface, gathered on every rank and ordered along the surface."""
        sm, V = self.state.shell_mesh, self.state.V
        msh = sm.mesh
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
        R_s = self.state.params.geometry.R_s
        xi = np.array([0.0, 0.5, 1.0])
        nodes, X, B, sign, key = [], [], [], [], []
        for cell, lf in pairs:
            v0, v1 = facet_vertices[lf]
            ref = ref_vertices[v0][None, :] + xi[:, None] * (ref_vertices[v1] - ref_vertices[v0])[None, :]
            closure = layout.entity_closure_dofs(1, lf)  # the facet's vertex, vertex, edge dofs
            cx = x_geom[gdofs[cell]]
            Xf = geometry_element.tabulate(0, ref)[0, :, :, 0] @ cx
            nodes.append(self.imap.local_to_global(V.dofmap.cell_dofs(cell)[closure].astype(np.int32)))
            X.append(Xf)
            B.append(scalar.tabulate(0, ref)[0, :, :, 0][:, closure])
            sign.append(1.0 if np.dot(_rot90(Xf[2] - Xf[0]), Xf[1] - cx.mean(axis=0)) > 0 else -1.0)
            rim = c_to_f.links(cell)[lf] in rim_facets
            key.append(theta0 - (np.hypot(*Xf[1]) - R_s) if rim else math.atan2(Xf[1, 0], Xf[1, 1]))

        def gather(items, shape, dtype=float):
            local = np.array(items, dtype=dtype).reshape(-1, *shape) if items else np.zeros((0, *shape), dtype)
            return np.concatenate(self.comm.allgather(local))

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
        if chord:  # straight facets: the mid-point values become the vertex average
            X[:, 1] = 0.5 * (X[:, 0] + X[:, 2])
            B[:, 1] = 0.5 * (B[:, 0] + B[:, 2])
        free_start = len(nodes) > 0 and int(nodes[0, 0]) not in self.on_axis
        free_end = len(nodes) > 0 and int(nodes[-1, 1]) not in self.on_axis
        return _Surface(nodes, X, B, sign, free_start, free_end, q)

    def _axis_nodes(self) -> set:
        sm, V = self.state.shell_mesh, self.state.V
        facets = np.concatenate([sm.facets("axis_blastocyst"), sm.facets("axis_zona")]).astype(np.int32)
        dofs = fem.locate_dofs_topological(V, 1, facets)
        local = dofs[dofs < self.n_owned].astype(np.int32)
        return set(np.concatenate(self.comm.allgather(self.imap.local_to_global(local))).tolist())

    # ------------------------------------------------------- evaluation
    def _interface_displacements(self) -> np.ndarray:
        """Displacements (len(nodes), 2) of all interface nodes, gathered on every rank."""
        u = self.state.u.x.array.reshape(-1, 2)
        out = np.empty((len(self.nodes), 2))
        out[self._gather_order] = np.concatenate(self.comm.allgather(u[self._owned_local]))
        return out

    def _evaluate(self, s: _Surface, m: _Surface, u_nodes: np.ndarray, points=None, candidates=None,
                  held=None) -> dict:
        """Closest point, gap and normal of the points ``points`` of ``s`` on the master surface ``m``.

        ``candidates``: (P, C) facet indices to search (default: all facets).  On every
        candidate facet curve xi is found by Newton's method on (x_s - x_m(xi)) . x_m'(xi) = 0;
        the closest facet (its curve point at xi clipped to [0, 1]) is chosen.  ``held``:
        (P,) facet of each point's previous evaluation, kept near its ends
        (``VERTEX_HYSTERESIS``).  Beyond a free end the end facet continues as its tangent line.
        """
        idx = np.arange(len(s.points_X)) if points is None else points
        x_s = s.points_X[idx] + np.einsum("pa,pac->pc", s.point_basis[idx], u_nodes[s.point_rows[idx]])
        y = m.seg_X + np.einsum("sjb,sbc->sjc", m.seg_basis, u_nodes[m.seg_rows])  # (S, 3, 2) current
        S = len(m.seg_nodes)
        cand = np.broadcast_to(np.arange(S), (len(x_s), S)) if candidates is None else candidates
        rows = np.arange(len(x_s))
        # the closest chord and its two neighbours (and the held facet) are projected on
        x1, x2 = y[cand, 0], y[cand, 2]  # chords (P, C, 2)
        t = x2 - x1
        chord_xi = np.einsum("pci,pci->pc", x_s[:, None, :] - x1, t) / np.einsum("pci,pci->pc", t, t)
        chord_dist = np.linalg.norm(x_s[:, None, :] - (x1 + np.clip(chord_xi, 0, 1)[..., None] * t), axis=-1)
        nearest = np.argmin(chord_dist - 1e-12 * ((chord_xi >= 0) & (chord_xi <= 1)), axis=1)
        columns = [nearest - 1, nearest, nearest + 1]
        if held is not None:
            is_held = cand == held[:, None]
            columns.append(np.where(is_held.any(axis=1), np.argmax(is_held, axis=1), nearest))
        cols = np.clip(np.stack(columns, axis=1), 0, cand.shape[1] - 1)  # (P, K) columns of cand
        sub = cand[rows[:, None], cols]
        Yc = y[sub]  # (P, K, 3, 2)
        xi = self._project(m, x_s[:, None, :], Yc, sub, np.clip(chord_xi[rows[:, None], cols], 0.0, 1.0),
                           SELECTION_ITERATIONS)
        L, _, _ = _facet_basis(np.clip(xi, 0.0, 1.0), False)
        dist = np.linalg.norm(x_s[:, None, :] - np.einsum("pkj,pkjc->pkc", L, Yc), axis=-1)
        in_range = (xi >= 0) & (xi <= 1)
        best = np.argmin(dist - 1e-12 * in_range, axis=1)  # a tie at a vertex: prefer a facet that projects
        if held is not None:
            j = len(columns) - 1  # the held facet's column (the nearest chord's if not among the candidates)
            xi_held, dist_held = xi[:, j], dist[:, j]
            near_vertex = (xi_held >= -VERTEX_HYSTERESIS) & (xi_held <= 1 + VERTEX_HYSTERESIS)
            # in the overlap of two facets' continuations (a point inside a kink) no facet
            # contains the projection: keep the held one until another one does
            contained_elsewhere = (in_range & (dist < dist_held[:, None])).any(axis=1)
            in_kink = (np.abs(xi_held - 0.5) <= 0.5 + KINK_HYSTERESIS) & ~contained_elsewhere
            best = np.where(is_held.any(axis=1) & (near_vertex | in_kink), j, best)
        seg, xi_b, dist_b = sub[rows, best], xi[rows, best], dist[rows, best]
        best = cols[rows, best]  # as a column of the candidate window
        xi_b = self._project(m, x_s, y[seg], seg, xi_b, PROJECTION_ITERATIONS)  # to roundoff on the chosen facet
        Y = y[seg]
        L, dL, d2L = _facet_basis(xi_b, self._continued(m, seg, xi_b))
        x_m = np.einsum("pj,pjc->pc", L, Y)
        tau = np.einsum("pj,pjc->pc", dL, Y)
        curv = np.einsum("pj,pjc->pc", d2L, Y)  # x_m'': constant along a quadratic facet, 0 on a continuation
        l2 = np.einsum("pc,pc->p", tau, tau)
        n = m.seg_sign[seg][:, None] * _rot90(tau) / np.sqrt(l2)[:, None]
        g = np.einsum("pi,pi->p", x_s - x_m, n)
        phi, dphi, d2phi = self._end_factor(m, seg, xi_b)
        active = (g < 0) & (phi > 0)
        if candidates is not None:  # the closest facet may lie beyond the window: the step must be redone
            beyond = (((best == 0) & (xi_b < 0) & (seg > 0))
                      | ((best == cand.shape[1] - 1) & (xi_b > 1) & (seg < S - 1)))
            self.pairing_escaped |= bool(np.any(active & beyond))
        return {"points": idx, "x_s": x_s, "seg": seg, "xi": xi_b, "g": g, "n": n, "tau": tau, "l2": l2,
                "curvature": curv,
                "kappa": np.einsum("pc,pc->p", n, curv), "active": active, "dist": dist_b,
                "phi": phi, "dphi": dphi, "d2phi": d2phi, "basis": (L, dL, d2L)}

    @staticmethod
    def _continued(m: _Surface, seg, xi):
        """Where xi lies beyond a free end of the master surface (the facet continues as a straight line)."""
        S = len(m.seg_nodes)
        return (m.free_start & (seg == 0) & (xi < 0)) | (m.free_end & (seg == S - 1) & (xi > 1))

    def _project(self, m: _Surface, x_s, Y, seg, xi, iterations: int):
        """Newton's method for the closest point xi of x_s (..., 2) on the facet curves Y (..., 3, 2).

        Inner facets are searched within [-1/2, 3/2] (beyond, a neighbour is closer), facets at
        a free end as far as their fading continuation reaches."""
        reach = 1.0 + max(self.end_rounding, 0.0)
        low = np.where(m.free_start & (seg == 0), -reach, -0.5)
        high = np.where(m.free_end & (seg == len(m.seg_nodes) - 1), 1.0 + reach, 1.5)
        for _ in range(iterations):
            L, dL, d2L = _facet_basis(xi, self._continued(m, seg, xi))
            r = x_s - np.einsum("...j,...jc->...c", L, Y)
            tau = np.einsum("...j,...jc->...c", dL, Y)
            curv = np.einsum("...j,...jc->...c", d2L, Y)
            l2 = np.einsum("...c,...c->...", tau, tau)
            hessian = l2 - np.einsum("...c,...c->...", r, curv)  # of 1/2 |x_s - x_m(xi)|^2
            # far from a curved facet the distance is not convex in xi: Gauss-Newton step there
            hessian = np.where(hessian > 0.1 * l2, hessian, l2)
            new = np.minimum(np.maximum(xi + np.einsum("...c,...c->...", r, tau) / hessian, low), high)
            converged = np.abs(new - xi).max(initial=0.0) < 1e-14
            xi = new
            if converged:
                break
        return xi

    def _end_factor(self, m: _Surface, seg: np.ndarray, xi: np.ndarray):
        """Penalty factor phi(xi) and its xi-derivatives: 1 on the surface, fading beyond a free end.

        Beyond a free end (the rim corner) the end facet is continued for ``end_rounding``
        facet lengths with phi = (1 - r^2)^2, r = overshoot / end_rounding, which rounds the
        corner: a point sliding off releases its spring force continuously instead of at once.
        """
        S = len(m.seg_nodes)
        over = np.zeros_like(xi)
        side = np.zeros_like(xi)
        start = m.free_start & (seg == 0) & (xi < 0)
        end = m.free_end & (seg == S - 1) & (xi > 1)
        over[start], side[start] = -xi[start], -1.0
        over[end], side[end] = xi[end] - 1.0, 1.0
        rho = self.end_rounding
        if rho <= 0:
            return (over <= END_TOLERANCE).astype(float), np.zeros_like(xi), np.zeros_like(xi)
        r = over / rho
        inside = r < 1
        phi = np.where(inside, (1 - r**2) ** 2, 0.0)
        dphi = np.where(inside, -4 * r * (1 - r**2) * side / rho, 0.0)
        d2phi = np.where(inside & (over > 0), (12 * r**2 - 4) / rho**2, 0.0)
        return phi, dphi, d2phi

    def _slave_weights(self, s: _Surface, x: np.ndarray, u_nodes: np.ndarray, pts: np.ndarray):
        """Area weights of slave points ``pts`` (current positions ``x``) and their derivative
        w.r.t. the slave's 6 dofs (None for the reference area).

        Reference: w = w_q 2 pi R |dX/dxi| (constant).  Current [Eq. 4]: w = w_q 2 pi r |t|,
        t = dx/dxi = sum_a N_a' x_a, so dw/dx_a = w_q 2 pi (N_a |t| e_r + r N_a' t/|t|).
        """
        if not self.current_area:
            return s.weights[pts], None
        t = s.points_dX[pts] + np.einsum("pa,pac->pc", s.point_dbasis[pts], u_nodes[s.point_rows[pts]])
        speed = np.linalg.norm(t, axis=-1)
        scale = 2 * math.pi * s.rule_weights[pts]
        dw = (scale[:, None, None] * (s.point_basis[pts][:, :, None] * (speed[:, None] * [1.0, 0.0])[:, None, :]
                                      + (x[:, 0] / speed)[:, None, None] * s.point_dbasis[pts][:, :, None]
                                      * t[:, None, :])).reshape(len(pts), 6)
        return scale * x[:, 0] * speed, dw

    def _point_terms(self, s: _Surface, m: _Surface, ev: dict, u_nodes, weight: float, want_matrix: bool):
        """Residual (and Jacobian) of the active points of a pass, in terms of their 12 dofs.

        The dofs of a point: its facet's 3 nodes (basis N_a) x 2 components, then
        the master facet's 3 nodes (basis M_b(xi)) x 2.  With tau = x_m', l^2 = tau.tau,
        kappa = n.x_m'', m = l^2 - g kappa and the dof vectors
            c = (N n, -M n),  a = (N tau, -M tau),  b = (0, M' n):
            grad g = c,   Hess g = -kappa/(l^2 m) a a^T - (a b^T + b a^T)/m - g/m b b^T.
        Per point the residual is k w G, G = grad(1/2 phi g^2), k = K/delta_n x w_pass, w the
        area weight; the Jacobian k w Hess(1/2 phi g^2) + k G (dw/dq)^T.  Below ``kw`` = k w.
        """
        act = np.flatnonzero(ev["active"])
        g, n, tau, l2, kappa = (ev[k][act] for k in ("g", "n", "tau", "l2", "kappa"))
        pts, seg = ev["points"][act], ev["seg"][act]
        area, darea = self._slave_weights(s, ev["x_s"][act], u_nodes, pts)
        kw = self.penalty * weight * area
        nodes = np.concatenate([s.point_nodes[pts], m.seg_nodes[seg]], axis=1)  # (A, 6)
        L, dL, d2L = (B[act] for B in ev["basis"])
        M = np.einsum("aj,ajb->ab", L, m.seg_basis[seg])
        dM = np.einsum("aj,ajb->ab", dL, m.seg_basis[seg])
        N = s.point_basis[pts]

        def dof_vector(slave_w, master_w, vec):  # (A, 6 nodes, 2) -> (A, 12)
            return (np.concatenate([slave_w, master_w], axis=1)[:, :, None] * vec[:, None, :]).reshape(len(act), 12)

        phi, dphi, d2phi = ev["phi"][act], ev["dphi"][act], ev["d2phi"][act]
        c = dof_vector(N, -M, n)
        a = dof_vector(N, -M, tau)
        b = dof_vector(np.zeros_like(N), dM, n)
        mm = l2 - g * kappa
        dxi = (a + g[:, None] * b) / mm[:, None]  # d xi / d dofs
        grad = (phi * g)[:, None] * c + (0.5 * g**2 * dphi)[:, None] * dxi  # G = grad(1/2 phi(xi) g^2)
        residual = kw[:, None] * grad
        if not want_matrix:
            return nodes, residual, None
        outer = lambda x, z: np.einsum("ai,aj->aij", x, z)  # noqa: E731
        hess = (-(kappa / (l2 * mm))[:, None, None] * outer(a, a) - (outer(a, b) + outer(b, a)) / mm[:, None, None]
                - (g / mm)[:, None, None] * outer(b, b))
        K = (kw * phi)[:, None, None] * (outer(c, c) + g[:, None, None] * hess) \
            + (kw * g * dphi)[:, None, None] * (outer(c, dxi) + outer(dxi, c)) \
            + (0.5 * kw * g**2 * d2phi)[:, None, None] * outer(dxi, dxi)
        fading = np.flatnonzero(dphi != 0)
        if len(fading):  # beyond the rim corner phi depends on xi: add 1/2 k g^2 phi' d2xi
            f = fading
            K[f] += (0.5 * kw[f] * g[f] ** 2 * dphi[f])[:, None, None] * self._xi_hessian(
                N[f], M[f], dM[f], np.einsum("aj,ajb->ab", d2L[f], m.seg_basis[seg[f]]),
                n[f], tau[f], ev["curvature"][act][f], g[f], mm[f], dxi[f])
        if darea is not None:  # the current area moves with the slave's nodes
            K[:, :, :6] += (self.penalty * weight) * grad[:, :, None] * darea[:, None, :]
        if not self.coupling:  # drop the blocks that couple the two bodies (for comparison only)
            K[:, :6, 6:] = 0.0
            K[:, 6:, :6] = 0.0
        return nodes, residual, K

    @staticmethod
    def _xi_hessian(N, M, dM, d2M, n, tau, curvature, g, mm, dxi):
        """Second derivative of the projection xi w.r.t. the 12 dofs, (A, 12, 12).

        From f(xi, q) = (x_s - x_m(xi)) . x_m'(xi) = 0, with D = dx_s - dx_m, T = dx_m',
        T2 = dx_m'' (per dof, 2-vectors), f_xi = -m, f_xixi = -3 tau . x_m'':
            d2xi = (f_qq + f_qxi dxi^T + dxi f_qxi^T + f_xixi dxi dxi^T) / m,
            f_qq = D T^T + T D^T,  f_qxi = D . x_m'' - 2 T . tau + g T2 . n.
        """
        A = len(N)
        eye = np.eye(2)

        def per_dof(slave_w, master_w):  # (A, 6) node weights -> (A, 12, 2) dof vectors
            w = np.concatenate([slave_w, master_w], axis=1)
            return (w[:, :, None, None] * eye[None, None]).reshape(A, 12, 2)

        zero = np.zeros_like(N)
        D, T, T2 = per_dof(N, -M), per_dof(zero, dM), per_dof(zero, d2M)
        f_qq = np.einsum("aic,ajc->aij", D, T)
        f_qq = f_qq + f_qq.transpose(0, 2, 1)
        f_qxi = (np.einsum("aic,ac->ai", D, curvature) - 2 * np.einsum("aic,ac->ai", T, tau)
                 + g[:, None] * np.einsum("aic,ac->ai", T2, n))
        f_xixi = -3 * np.einsum("ac,ac->a", tau, curvature)
        outer = np.einsum("ai,aj->aij", f_qxi, dxi)
        return (f_qq + outer + outer.transpose(0, 2, 1)
                + f_xixi[:, None, None] * np.einsum("ai,aj->aij", dxi, dxi)) / mm[:, None, None]

    def _pass_terms(self, want_matrix: bool):
        u_nodes = self._interface_displacements()
        for slave, master, weight in self.passes:
            idx, cand = self.candidates[(slave, master)]
            s, m = self.surfaces[slave], self.surfaces[master]
            ev = self._evaluate(s, m, u_nodes, idx, cand, self.held[(slave, master)])
            self.held[(slave, master)] = ev["seg"]
            yield self._point_terms(s, m, ev, u_nodes, weight, want_matrix)

    # ----------------------------------------------------- SNES hooks
    def begin_step(self) -> None:
        """Fix each point's candidate segments from the current trial state (the predictor)."""
        self.pairing_escaped = False
        u_nodes = self._interface_displacements()
        for slave, master, _ in self.passes:
            m = self.surfaces[master]
            ev = self._evaluate(self.surfaces[slave], m, u_nodes)
            S = len(m.seg_nodes)
            near = (ev["dist"] < SEARCH_RADIUS) | (ev["g"] < 0)
            centre = np.clip(ev["seg"], WINDOW, max(S - 1 - WINDOW, WINDOW))
            window = np.clip(centre[:, None] + np.arange(-WINDOW, WINDOW + 1)[None, :], 0, S - 1)
            self.candidates[(slave, master)] = (np.flatnonzero(near), window[near])
            self.held[(slave, master)] = ev["seg"][near]
        if self._install is not None:  # only a Newton solver needs the Jacobian's pattern
            self._update_pattern()

    def _dof_masks(self, nodes: np.ndarray, bcs):
        dofs = (2 * nodes[:, :, None] + np.arange(2)).reshape(len(nodes), 2 * nodes.shape[1])
        owned = (dofs >= 2 * self.n0) & (dofs < 2 * (self.n0 + self.n_owned))
        free = self._free_dofs(bcs)[dofs]
        return dofs, owned, free

    def _free_dofs(self, bcs) -> np.ndarray:
        """Mask over all global (unrolled) dofs: False at Dirichlet dofs (the same on every rank)."""
        if self._bc_dofs is None:
            local = np.concatenate([bc.dof_indices()[0][: bc.dof_indices()[1]] for bc in bcs])
            glob = 2 * self.imap.local_to_global((local // 2).astype(np.int32)) + local % 2
            self._bc_dofs = np.ones(2 * self.imap.size_global, dtype=bool)
            self._bc_dofs[np.concatenate(self.comm.allgather(glob))] = False
        return self._bc_dofs

    def add_residual(self, b: PETSc.Vec, bcs) -> None:
        """Add the spring forces to this rank's rows of the residual (Dirichlet rows left alone)."""
        array = b.getArray()
        for nodes, residual, _ in self._pass_terms(want_matrix=False):
            dofs, owned, free = self._dof_masks(nodes, bcs)
            keep = owned & free
            np.add.at(array, dofs[keep] - 2 * self.n0, residual[keep])

    def add_jacobian(self, A: PETSc.Mat, bcs) -> None:
        """Add the spring stiffness to this rank's rows (Dirichlet rows and columns left out)."""
        for nodes, _, K in self._pass_terms(want_matrix=True):
            if not len(nodes):
                continue
            dofs, owned, free = self._dof_masks(nodes, bcs)
            rows = np.where(owned & free, dofs, -1).astype(PETSc.IntType)  # PETSc skips negative indices
            cols = np.where(free, dofs, -1).astype(PETSc.IntType)
            A.setValuesRCV(rows, cols, K, addv=PETSc.InsertMode.ADD_VALUES)

    def commit(self) -> None:
        """Nothing to store: the pairings come from the current configuration at each step."""

    # ---------------------------------------------------- sparsity pattern
    def create_matrix(self, problem, install) -> None:
        """Build the Jacobian matrix (form pattern + contact candidates); ``install(A)`` on every rebuild."""
        sp = fem.create_sparsity_pattern(problem.J)
        sp.finalize()
        indices, offsets = sp.graph
        col_global = sp.index_map(1).local_to_global(indices.astype(np.int32))
        row_of = np.repeat(np.arange(self.n_owned), np.diff(offsets)[: self.n_owned])
        N = self.imap.size_global
        self._form_pairs = np.unique((self.n0 + row_of).astype(np.int64) * N + col_global[: len(row_of)])
        self._lgmap = problem.A.getLGMap()
        self._prefix = problem.A.getOptionsPrefix()
        self._install = install
        self.begin_step()

    def _update_pattern(self) -> None:
        N = self.imap.size_global
        pairs = [np.zeros(0, dtype=np.int64)]
        for slave, master, _ in self.passes:
            idx, cand = self.candidates[(slave, master)]
            s, m = self.surfaces[slave], self.surfaces[master]
            for j in range(cand.shape[1]):
                nodes = np.concatenate([s.point_nodes[idx], m.seg_nodes[cand[:, j]]], axis=1)
                pairs.append((nodes[:, :, None] * N + nodes[:, None, :]).ravel())
        contact = np.unique(np.concatenate(pairs))
        contact = contact[(contact // N >= self.n0) & (contact // N < self.n0 + self.n_owned)]
        key = hash(contact.tobytes())
        # the matrix is created collectively: rebuild on every rank when any rank's rows changed
        if not self.comm.allreduce(key != self._pattern_key, MPI.LOR):
            return
        self._pattern_key = key
        merged = np.union1d(self._form_pairs, contact)
        block_rows, block_cols = merged // N - self.n0, merged % N
        counts = np.bincount(block_rows, minlength=self.n_owned)
        # each node row becomes two dof rows, each with the two dof columns of every node column
        scalar_cols = np.stack([2 * block_cols, 2 * block_cols + 1], axis=1).ravel()
        starts = np.repeat(2 * np.concatenate([[0], np.cumsum(counts)[:-1]]), 2)
        lengths = np.repeat(2 * counts, 2)
        offsets = np.concatenate([[0], np.cumsum(lengths)])
        take = np.arange(offsets[-1]) - np.repeat(offsets[:-1], lengths) + np.repeat(starts, lengths)
        size = (2 * self.n_owned, 2 * N)
        A = PETSc.Mat().createAIJ((size, size), bsize=2, comm=self.comm,
                                  csr=(offsets.astype(PETSc.IntType), scalar_cols[take].astype(PETSc.IntType)))
        A.setLGMap(*self._lgmap)
        A.setOptionsPrefix(self._prefix)
        A.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)
        old, self._matrix = self._matrix, A
        self._install(A)
        if old is not None:
            old.destroy()
        log.debug("contact pattern rebuilt: %d node pairs", len(contact))

    def contact_pressures(self) -> dict:
        """Per pass (keyed by the slave body): the slave points' reference polar angle [deg] and their
        spring pressure (K/delta_n) <-g> phi [E_i^a], in the current configuration."""
        u_nodes = self._interface_displacements()
        out = {}
        for slave, master, _ in self.passes:
            s = self.surfaces[slave]
            ev = self._evaluate(s, self.surfaces[master], u_nodes)
            theta = np.degrees(np.arctan2(s.points_X[:, 0], s.points_X[:, 1]))
            out[slave] = (theta, self.penalty * np.maximum(-ev["g"], 0.0) * ev["phi"])
        return out

    def _touching(self, ev: dict) -> np.ndarray:
        """Points within ``TOUCHING_GAP`` of the master surface (and not beyond its free end)."""
        return (ev["g"] < TOUCHING_GAP * self.R_i) & (ev["phi"] > 0)

    def observables(self) -> dict:
        """contact_fraction (of the blastocyst's reference interface area with active springs),
        zona_contact_fraction (of the zona's interface area touching the blastocyst, gap below
        ``TOUCHING_GAP``: it falls when the blastocyst separates from the zona),
        max_penetration [R_i], contact_force (the springs' total force [E_i^a R_i^2], on the area
        of ``contact.area``)."""
        u_nodes = self._interface_displacements()
        fraction, penetration, force = {}, 0.0, 0.0
        for slave, master, weight in self.passes:
            s = self.surfaces[slave]
            ev = self._evaluate(s, self.surfaces[master], u_nodes)
            act = ev["active"]
            fraction[slave] = float(s.weights[act if slave == "blastocyst" else self._touching(ev)].sum()
                                    / s.weights.sum())
            if act.any():
                penetration = max(penetration, float(-ev["g"][act].min()) / self.R_i)
            area, _ = self._slave_weights(s, ev["x_s"][act], u_nodes, np.flatnonzero(act))
            force += float(np.sum(weight * self.penalty * area * -ev["g"][act]))
        if "zona" not in fraction:  # one pass: the zona's points are not springs, but their contact is seen
            s = self.surfaces["zona"]
            ev = self._evaluate(s, self.surfaces["blastocyst"], u_nodes)
            fraction["zona"] = float(s.weights[self._touching(ev)].sum() / s.weights.sum())
        return {"contact_fraction": fraction["blastocyst"], "zona_contact_fraction": fraction["zona"],
                "max_penetration": penetration, "contact_force": force}
