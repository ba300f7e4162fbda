"""Frictionless penalty springs between the two shells with large sliding [MODEL.md §3, Eqs. 4-5].

Geometry of one pass (slave points of one body against the other body, the master)::

        slave point x_s (Gauss point of a slave facet, current position)
             *
             |  g = (x_s - x_1) . n      (g < 0: interpenetration)
    x_1 o----+------------o x_2         master facet as a straight segment
             x_1 + xi (x_2 - x_1)       closest point, 0 <= xi <= 1
             n: unit normal of the segment pointing OUT of the master body

Traction on the slave T = -(K/delta_n) g n for g <= 0, 0 otherwise, with g
measured from the rest configuration (see ``_gaps_at_rest``); the
contact energy of a pass is w_pass * int 1/2 (K/delta_n) <-g>^2 dS over the
slave's *reference* interface (2 pi R dS), so the residual is its gradient and
the Jacobian its exact Hessian (node-to-segment: the normal and the projection
xi move with all three nodes, which couples the shells and keeps Newton
quadratic while they slide).  The symmetric two-pass scheme (default) runs
blastocyst -> zona and zona -> blastocyst with w_pass = 1/2 each, so the
penalty means the same in one- and two-pass runs; one-pass uses the
blastocyst's points only (w_pass = 1).

Large sliding: the closest segment is searched at every residual evaluation
from the current positions.  At the start of each step the candidate
segments of every point are fixed (a window of ``WINDOW`` segments on each
side of its current closest segment along the master polyline) and the
Jacobian's sparsity pattern is enlarged for them; if a point's closest
segment leaves its window during the step, the step is rejected (and retried
smaller).  A point whose projection falls beyond a free end of the master
surface (the zona's rim corner at theta0) is not in contact: it has slid off
through the opening.  With ``contact.rim = true`` the zona's opening rim face
belongs to the zona's contact surface, so the blastocyst cannot pass through
the rim corner.  At the symmetry axis the surface continues by symmetry:
points there stay paired.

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

from .geometry.two_shells import FACET_TAGS
from .state import MechanicsState
from .timing import Timings

log = logging.getLogger(__name__)

#: candidate segments on each side of a point's closest segment, fixed within a step
WINDOW = 4
#: a point is a candidate when closer than this to the master surface at the step start [R_i]
SEARCH_RADIUS = 0.1
#: tolerance on xi at the free ends of a master surface
END_TOLERANCE = 1e-6


def _rot90(v):
    return np.stack([-v[..., 1], v[..., 0]], axis=-1)


class _Surface:
    """Gathered facet data of one body's contact surface (identical on every rank)."""

    def __init__(self, points_X, weights, point_nodes, point_basis, seg_nodes, seg_X, seg_sign,
                 free_start, free_end):
        self.points_X = points_X  #: (P, 2) reference positions of the Gauss points
        self.weights = weights  #: (P,) quadrature weight x facet length x 2 pi R
        self.point_nodes = point_nodes  #: (P, 2) global vertex nodes of the point's facet
        self.point_basis = point_basis  #: (P, 2) linear weights (1 - s, s) of those vertices
        self.seg_nodes = seg_nodes  #: (S, 2) global vertex nodes of each segment, ordered along the surface
        self.seg_X = seg_X  #: (S, 2, 2) reference positions of the segment vertices
        self.seg_sign = seg_sign  #: (S,) +1/-1: outward normal = sign * rot90(x_2 - x_1)
        self.free_start, self.free_end = free_start, free_end  #: whether the polyline ends are free edges

    def subset(self, idx: np.ndarray) -> "_Surface":
        """The same surface with only the points ``idx`` (segments unchanged)."""
        return _Surface(self.points_X[idx], self.weights[idx], self.point_nodes[idx], self.point_basis[idx],
                        self.seg_nodes, self.seg_X, self.seg_sign, self.free_start, self.free_end)


class PenaltyInterface:
    def __init__(self, state: MechanicsState, timings: Timings | None = None):
        self.state = state
        self.timings = timings if timings is not None else Timings()
        p = state.params
        self.penalty = p.contact.penalty
        self.coupling = p.contact.coupling
        self.comm = state.shell_mesh.comm
        self.R_i = p.geometry.R_i
        self.imap = state.V.dofmap.index_map
        self.n0 = self.imap.local_range[0]
        self.n_owned = self.imap.size_local
        self.on_axis = self._axis_nodes()
        zona_facets = ["interface_zona"] + (["opening_rim"] if p.contact.rim else [])
        self.surfaces = {
            "blastocyst": self._gather_surface(["interface_blastocyst"], p.contact.points_per_facet),
            "zona": self._gather_surface(zona_facets, p.contact.points_per_facet),
        }
        if p.contact.two_pass:
            self.passes = [("blastocyst", "zona", 0.5), ("zona", "blastocyst", 0.5)]
        else:
            self.passes = [("blastocyst", "zona", 1.0)]
        self.nodes = np.unique(np.concatenate([np.concatenate([s.point_nodes.ravel(), s.seg_nodes.ravel()])
                                               for s in self.surfaces.values()]))  #: interface nodes (global)
        owned = self.nodes[(self.nodes >= self.n0) & (self.nodes < self.n0 + self.n_owned)]
        self._owned_local = (owned - self.n0).astype(np.int32)
        self._gather_order = np.searchsorted(self.nodes, np.concatenate(self.comm.allgather(owned)))
        self.g0 = self._gaps_at_rest()
        self.candidates: dict = {}
        self.pairing_escaped = False
        self._bc_dofs = None
        self._pattern_key = None
        self._matrix = None

    # ------------------------------------------------------------ set-up
    def _gather_surface(self, facet_names: list[str], q: int) -> _Surface:
        sm, V = self.state.shell_mesh, self.state.V
        msh = sm.mesh
        facets = np.concatenate([sm.facets(n) for n in facet_names]).astype(np.int32)
        rim_facets = sm.facets("opening_rim") if "opening_rim" in facet_names else np.zeros(0, np.int32)
        pairs = np.asarray(fem.compute_integration_domains(
            fem.IntegralType.exterior_facet, msh.topology, facets)).reshape(-1, 2)  # owned facets only
        c_to_f = msh.topology.connectivity(2, 1)
        s, w = basix.make_quadrature(basix.CellType.interval, 2 * q - 1)
        s = s[:, 0]
        facet_vertices = basix.topology(basix.CellType.quadrilateral)[1]
        layout = V.dofmap.dof_layout
        x_geom = msh.geometry.x[:, :2]
        gdofs = msh.geometry.dofmaps[0]
        to_global = self.imap.local_to_global
        theta0 = math.radians(sm.theta0_deg)
        R_s = self.state.params.geometry.R_s
        pts_X, wts, p_nodes, p_basis, seg_nodes, seg_X, seg_sign, seg_key = [], [], [], [], [], [], [], []
        for cell, lf in pairs:
            v0, v1 = facet_vertices[lf]
            cell_dofs = V.dofmap.cell_dofs(cell)
            vnodes = to_global(np.array([cell_dofs[layout.entity_dofs(0, v)[0]] for v in (v0, v1)], dtype=np.int32))
            xv = x_geom[gdofs[cell][[v0, v1]]]
            # the facet as the straight segment between its vertices, for its Gauss points as for the master
            X = (1 - s)[:, None] * xv[0] + s[:, None] * xv[1]
            pts_X.append(X)
            wts.append(w * np.linalg.norm(xv[1] - xv[0]) * 2 * math.pi * X[:, 0])
            p_nodes.append(np.tile(vnodes, (len(s), 1)))
            p_basis.append(np.stack([1 - s, s], axis=1))
            seg_nodes.append(vnodes)
            seg_X.append(xv)
            outward = 0.5 * (xv[0] + xv[1]) - x_geom[gdofs[cell]].mean(axis=0)
            seg_sign.append(1.0 if np.dot(_rot90(xv[1] - xv[0]), outward) > 0 else -1.0)
            mid = 0.5 * (xv[0] + xv[1])
            rim = c_to_f.links(cell)[lf] in rim_facets
            seg_key.append(theta0 - (np.hypot(*mid) - R_s) if rim else math.atan2(mid[0], mid[1]))

        def gather(items, shape, dtype=float):
            local = np.array(items, dtype=dtype).reshape(-1, *shape[1:]) if items else np.zeros(shape, dtype)
            return np.concatenate(self.comm.allgather(local))

        q_shape = (0, len(s))
        points_X = gather(pts_X, (0, 2) if not pts_X else (0, len(s), 2)).reshape(-1, 2)
        weights = gather(wts, q_shape).ravel()
        point_nodes = gather(p_nodes, (0, len(s), 2), np.int64).reshape(-1, 2)
        point_basis = gather(p_basis, (0, len(s), 2)).reshape(-1, 2)
        seg_nodes = gather(seg_nodes, (0, 2), np.int64)
        seg_X = gather(seg_X, (0, 2, 2))
        seg_sign = gather(seg_sign, (0,))
        order = np.argsort(gather(seg_key, (0,)), kind="stable")
        seg_nodes, seg_X, seg_sign = seg_nodes[order], seg_X[order], seg_sign[order]
        for k in range(len(seg_nodes)):  # orient along the polyline: vertex 2 of one is vertex 1 of the next
            nxt = seg_nodes[k + 1] if k + 1 < len(seg_nodes) else ()
            prv = seg_nodes[k - 1] if k > 0 else ()
            if seg_nodes[k, 0] in nxt or seg_nodes[k, 1] in prv:
                seg_nodes[k], seg_X[k], seg_sign[k] = seg_nodes[k, ::-1], seg_X[k, ::-1], -seg_sign[k]
        free_start = len(seg_nodes) > 0 and int(seg_nodes[0, 0]) not in self.on_axis
        free_end = len(seg_nodes) > 0 and int(seg_nodes[-1, 1]) not in self.on_axis
        return _Surface(points_X, weights, point_nodes, point_basis, seg_nodes, seg_X, seg_sign,
                        free_start, free_end)

    def _axis_nodes(self) -> set:
        sm, V = self.state.shell_mesh, self.state.V
        facets = np.concatenate([sm.facets("axis_blastocyst"), sm.facets("axis_zona")]).astype(np.int32)
        dofs = fem.locate_dofs_topological(V, 1, facets)
        local = dofs[dofs < self.n_owned].astype(np.int32)
        return set(np.concatenate(self.comm.allgather(self.imap.local_to_global(local))).tolist())

    def _gaps_at_rest(self) -> dict:
        """Each slave point's gap in the reference configuration (0 where it has no master below it).

        The straight segments cut the curved facets, so at rest a point on a curved
        facet lies up to the sagitta l^2/(8R) off the other body's chord; measuring
        the gap from rest makes the stress-free start an equilibrium, as the model's
        shells touch at rest (MODEL.md §1).  After sliding by part of a facet the
        residual error is bounded by that sagitta (1.8e-4 R_i on the published mesh).
        """
        rest = np.zeros((len(self.nodes), 2))
        out = {}
        for slave, master, _ in self.passes:
            ev = self._evaluate(self.surfaces[slave], self.surfaces[master], rest)
            touching = (ev["dist"] < SEARCH_RADIUS * 0.1) & ~ev["slid_off"]
            out[(slave, master)] = np.where(touching, ev["g"], 0.0)
        return out

    # ------------------------------------------------------- evaluation
    def _interface_displacements(self) -> np.ndarray:
        """Displacements (len(nodes), 2) of all interface nodes, gathered on every rank."""
        u = self.state.u.x.array.reshape(-1, 2)
        out = np.empty((len(self.nodes), 2))
        out[self._gather_order] = np.concatenate(self.comm.allgather(u[self._owned_local]))
        return out

    def _evaluate(self, s: _Surface, m: _Surface, u_nodes: np.ndarray, candidates=None, g0=0.0) -> dict:
        """Closest segment, projection and gap of every point of ``s`` on the master ``m``.

        ``candidates``: (P, C) segment indices to search (default: all segments);
        ``g0``: the points' gaps at rest, subtracted (the shells touch at rest).
        """
        node_u = lambda nodes: u_nodes[np.searchsorted(self.nodes, nodes)]  # noqa: E731
        x_s = s.points_X + np.einsum("pa,pac->pc", s.point_basis, node_u(s.point_nodes))
        x_v = m.seg_X + node_u(m.seg_nodes)
        S = len(m.seg_nodes)
        cand = np.broadcast_to(np.arange(S), (len(x_s), S)) if candidates is None else candidates
        x1, x2 = x_v[cand, 0], x_v[cand, 1]  # (P, C, 2)
        t = x2 - x1
        length2 = np.einsum("pci,pci->pc", t, t)
        xi = np.einsum("pci,pci->pc", x_s[:, None, :] - x1, t) / length2
        dist = np.linalg.norm(x_s[:, None, :] - (x1 + np.clip(xi, 0, 1)[..., None] * t), axis=-1)
        in_range = (xi >= 0) & (xi <= 1)
        best = np.argmin(dist - 1e-12 * in_range, axis=1)  # a tie at a vertex: prefer a segment that projects
        rows = np.arange(len(x_s))
        seg, xi_b = cand[rows, best], xi[rows, best]
        length = np.sqrt(length2[rows, best])
        e = t[rows, best] / length[:, None]
        n = m.seg_sign[seg][:, None] * _rot90(e)
        g = np.einsum("pi,pi->p", x_s - x1[rows, best], n) - g0
        slid_off = ((m.free_start & (seg == 0) & (xi_b < -END_TOLERANCE))
                    | (m.free_end & (seg == S - 1) & (xi_b > 1 + END_TOLERANCE)))
        active = (g < 0) & ~slid_off
        if candidates is not None:  # the closest segment may lie beyond the window: the step must be redone
            beyond = (((best == 0) & (xi_b < 0) & (seg > 0))
                      | ((best == cand.shape[1] - 1) & (xi_b > 1) & (seg < S - 1)))
            self.pairing_escaped |= bool(np.any(active & beyond))
        return {"seg": seg, "xi": xi_b, "g": g, "n": n, "e": e, "length": length, "active": active,
                "dist": dist[rows, best], "slid_off": slid_off}

    def _point_terms(self, s: _Surface, m: _Surface, ev: dict, weight: float, want_matrix: bool):
        """Residual (and Jacobian) of the active points of a pass, in terms of their 8 dofs.

        The dofs of a point: its 2 slave facet vertices x 2 components, then the 2 master vertices x 2.
        With grad g = (n, -(1-xi) n, -xi n) over (x_s, x_1, x_2) and, with e the unit tangent,
        T = (e, -(1-xi) e, -xi e), N1 = (0, -n, n), l the segment length:
            Hess g = -(N1 T^T + T N1^T)/l - g N1 N1^T / l^2
        """
        act = np.flatnonzero(ev["active"])
        g, n, e, xi, length = ev["g"][act], ev["n"][act], ev["e"][act], ev["xi"][act], ev["length"][act]
        k = self.penalty * weight * s.weights[act]
        nodes = np.concatenate([s.point_nodes[act], m.seg_nodes[ev["seg"][act]]], axis=1)  # (A, 4)
        A = len(act)
        G = np.zeros((A, 6, 8))  # d(x_s, x_1, x_2)/d(dofs): x_s = X_s + sum_a N_a u_a
        for a in range(2):
            G[:, 0, 2 * a] = G[:, 1, 2 * a + 1] = s.point_basis[act, a]
        for b in range(2):
            G[:, 2 + 2 * b, 4 + 2 * b] = G[:, 3 + 2 * b, 5 + 2 * b] = 1.0
        B = np.stack([np.ones(A), -(1 - xi), -xi], axis=1)
        grad = (B[:, :, None] * n[:, None, :]).reshape(A, 6)
        residual = np.einsum("aij,ai->aj", G, (k * g)[:, None] * grad)
        if not want_matrix:
            return nodes, residual, None
        T = (B[:, :, None] * e[:, None, :]).reshape(A, 6)
        N1 = np.concatenate([np.zeros((A, 2)), -n, n], axis=1)
        outer = lambda a, b: np.einsum("ai,aj->aij", a, b)  # noqa: E731
        hess = -(outer(N1, T) + outer(T, N1)) / length[:, None, None] \
            - (g / length**2)[:, None, None] * outer(N1, N1)
        K = np.einsum("aki,akl,alj->aij", G, k[:, None, None] * (outer(grad, grad) + g[:, None, None] * hess), G)
        if not self.coupling:  # drop the blocks that couple the two bodies (for comparison only)
            K[:, :4, 4:] = 0.0
            K[:, 4:, :4] = 0.0
        return nodes, residual, K

    def _pass_terms(self, want_matrix: bool):
        u_nodes = self._interface_displacements()
        for slave, master, weight in self.passes:
            idx, cand = self.candidates[(slave, master)]
            sub, m = self.surfaces[slave].subset(idx), self.surfaces[master]
            ev = self._evaluate(sub, m, u_nodes, cand, self.g0[(slave, master)][idx])
            yield self._point_terms(sub, m, ev, weight, want_matrix)

    # ----------------------------------------------------- SNES hooks
    def begin_step(self) -> None:
        """Fix each point's candidate segments from the current trial state (the predictor)."""
        self.pairing_escaped = False
        u_nodes = self._interface_displacements()
        for slave, master, _ in self.passes:
            m = self.surfaces[master]
            ev = self._evaluate(self.surfaces[slave], m, u_nodes, g0=self.g0[(slave, master)])
            S = len(m.seg_nodes)
            near = (ev["dist"] < SEARCH_RADIUS) | (ev["g"] < 0)
            centre = np.clip(ev["seg"], WINDOW, max(S - 1 - WINDOW, WINDOW))
            window = np.clip(centre[:, None] + np.arange(-WINDOW, WINDOW + 1)[None, :], 0, S - 1)
            self.candidates[(slave, master)] = (np.flatnonzero(near), window[near])
        self._update_pattern()

    def _dof_masks(self, nodes: np.ndarray, bcs):
        dofs = (2 * nodes[:, :, None] + np.arange(2)).reshape(len(nodes), 2 * nodes.shape[1])
        owned = (dofs >= 2 * self.n0) & (dofs < 2 * (self.n0 + self.n_owned))
        free = ~np.isin(dofs, self._constrained(bcs))
        return dofs, owned, free

    def _constrained(self, bcs) -> np.ndarray:
        """Global (unrolled) indices of all Dirichlet dofs, on every rank."""
        if self._bc_dofs is None:
            local = np.concatenate([bc.dof_indices()[0][: bc.dof_indices()[1]] for bc in bcs])
            glob = 2 * self.imap.local_to_global((local // 2).astype(np.int32)) + local % 2
            self._bc_dofs = np.unique(np.concatenate(self.comm.allgather(glob)))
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
            dofs, owned, free = self._dof_masks(nodes, bcs)
            for a in np.flatnonzero((owned & free).any(axis=1)):
                rows, cols = owned[a] & free[a], free[a]
                A.setValues(dofs[a][rows].astype(PETSc.IntType), dofs[a][cols].astype(PETSc.IntType),
                            K[a][np.ix_(rows, cols)], addv=PETSc.InsertMode.ADD_VALUES)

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
        if key == self._pattern_key:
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

    def observables(self) -> dict:
        """contact_fraction (of the blastocyst's interface area), max_penetration [R_i], contact_force."""
        u_nodes = self._interface_displacements()
        fraction, penetration, force = 0.0, 0.0, 0.0
        for slave, master, weight in self.passes:
            s = self.surfaces[slave]
            ev = self._evaluate(s, self.surfaces[master], u_nodes, g0=self.g0[(slave, master)])
            act = ev["active"]
            if slave == "blastocyst":
                fraction = float(s.weights[act].sum() / s.weights.sum())
            if act.any():
                penetration = max(penetration, float(-ev["g"][act].min()) / self.R_i)
            force += float(np.sum(weight * self.penalty * s.weights[act] * -ev["g"][act]))
        return {"contact_fraction": fraction, "max_penetration": penetration, "contact_force": force}


