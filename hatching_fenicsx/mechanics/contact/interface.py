"""The contact lifecycle a time scheme drives, and the penalty springs between the two shells that follow it.

Lifecycle (both schemes, every step)::

    begin_step()            candidates fixed from the trial (predicted) state: each slave point's window of
                            ``WINDOW`` master facets on each side of its closest facet; pairing_escaped <- False
    coupled_node_pairs()    the node pairs those candidates couple (the Jacobian's extra pattern; with a
                            margin, those of windows ``PATTERN_MARGIN`` facets wider: the pattern's reserve);
                            coupled_facet_pairs() the same as (slave facet, master facet) pairs, cheap to compare
    add_residual(b, bcs)    \\  any number of times while the step's state is iterated (Newton, line search);
    add_jacobian(A, bcs)    /   each evaluation at a new state re-projects every point onto its candidate
                            facets (a Jacobian at the state of the last residual reuses its projections)
    pairing_escaped         whether an active point's closest facet left its window (or any point's projection
                            ran off the window's end, projection.py): the step must be redone
    commit()                the step is accepted
    observables(), contact_pressures()   of the current state, on the step's candidates (a converged step's
                            last projections); they change no state but the cache of the last evaluation

State and when it changes (the ONE place this is stated):

* the candidate windows and the coupled node pairs change only at ``begin_step``;
* inside a step (between ``begin_step`` and the next ``begin_step``) only two things change,
  both at every ``add_residual``/``add_jacobian`` at a new state: the ``held`` facet of each candidate point
  (the hysteresis at vertices and kinks of quadratic or straight facets, projection.py: a point
  keeps the facet of its previous evaluation while it stays near that facet's ends; not used on
  the smooth surface) and ``pairing_escaped``
  (only ever set, never cleared, within a step);
* ``commit`` stores nothing: the pairings come from the current configuration at each step.
  A rejected step needs no undo: the next ``begin_step`` resets ``held`` and ``pairing_escaped``.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from petsc4py import PETSc

from ..element_quality import zigzag
from ..state import MechanicsState
from ...timing import Timings
from .penalty import normal_stiffness_rows, point_terms, slave_weights
from .projection import ClosestPoints, closest_points
from .surface import InterfaceNodes, Surface, axis_nodes, gather_surface

#: candidate facets on each side of a point's closest facet, fixed within a step
WINDOW = 4
#: facets by which the Jacobian's pattern widens each window on each side (not projected on): the matrix,
#: and with it MUMPS's analysis, is kept while the windows of later steps stay inside (newton.py couple); a
#: wider margin rebuilds less often but makes each numeric LU dearer (docs/numerical_method.md, "Contact")
PATTERN_MARGIN = 2
#: a point is a candidate when closer than this to the master surface at the step start, or penetrating it
#: where its spring acts (not beyond the fading past a free end) [R_i]
SEARCH_RADIUS = 0.1
#: a zona point counts as touching the blastocyst while its gap is below this [R_i] (5 % of the zona's
#: thickness): with the viscous medium the shells stay a hair apart in places (gaps ~1e-4 R_i) long before
#: they separate
TOUCHING_GAP = 0.01


class ContactInterface(Protocol):
    """What a time scheme needs of a contact between bodies (lifecycle and state: module docstring)."""

    pairing_escaped: bool  #: a pairing left its candidate window since ``begin_step`` (projection.py)

    def begin_step(self) -> None:
        """Fix the candidates from the current (trial/predicted) state."""

    def coupled_node_pairs(self, margin: int = 0) -> np.ndarray:
        """(K, 2) global node pairs (row, column) the contact couples in the Jacobian for this step
        (``margin`` > 0: as if every candidate window were that many facets wider on each side)."""

    def coupled_facet_pairs(self, margin: int = 0) -> list[np.ndarray]:
        """The same couplings as sorted codes of facet pairs, one array per pass: each code stands for a fixed
        set of node pairs (cheap to compare from step to step; identical on every rank)."""

    def add_residual(self, b: PETSc.Vec, bcs) -> None:
        """Add the contact forces at the current state to this rank's rows of b (Dirichlet rows left alone)."""

    def add_jacobian(self, A: PETSc.Mat, bcs) -> None:
        """Add the contact stiffness at the current state to this rank's rows of A (Dirichlet rows/columns left out)."""

    def commit(self) -> None:
        """The step is accepted."""

    def stiffness_row_sums(self, bcs) -> np.ndarray:
        """(2 x owned nodes,) a bound of the row sums of |contact stiffness| on this rank's rows [E_i^a R_i]."""

    def observables(self) -> dict:
        """History values of the current state (names and units: the implementation's docstring)."""

    def contact_pressures(self) -> dict:
        """Per slave body: (reference polar angle [deg], contact pressure [E_i^a]) of its points."""

    def spring_energy(self) -> float:
        """Energy stored in the springs in the current state [E_i^a R_i^3] (the same on every rank)."""


class PenaltyInterface:
    """Frictionless penalty springs between the shells' interfaces [Eqs. 4-5] with large sliding (ContactInterface).

    Symmetric two-pass (default): blastocyst -> zona and zona -> blastocyst with w_pass = 1/2 each,
    so the penalty means the same in one- and two-pass runs; one-pass uses the blastocyst's points
    only (w_pass = 1).  With ``contact.rim`` the zona's opening rim face belongs to the zona's surface.
    Parallel: the surfaces (a few hundred points) are gathered on every rank once, the interface
    displacements at each evaluation; each rank adds the contributions to its own rows.
    """

    def __init__(self, state: MechanicsState, timings: Timings | None = None):
        self.state = state
        self.timings = timings if timings is not None else Timings()
        p = state.params
        self.penalty = p.contact.penalty  #: K/delta_n [E_i^a / R_i]
        self.coupling = p.contact.coupling  #: False: the Jacobian without the blocks coupling the bodies
        #: lengths of the end facet over which a spring fades beyond the rim corner: contact.end_rounding
        #: facets of the unrefined mesh, so that the rounded corner keeps its length under mesh.refine
        merged = p.contact.end_facet == "unrefined"
        self.end_rounding = p.contact.end_rounding * (1 if merged else p.mesh.refine)
        self.current_area = p.contact.area == "current"
        self.comm = state.shell_mesh.comm
        self.R_i = p.geometry.R_i
        self.imap = state.V.dofmap.index_map
        self.n0 = self.imap.local_range[0]
        self.n_owned = self.imap.size_local
        on_axis = axis_nodes(state)
        zona_facets = ["interface_zona"] + (["opening_rim"] if p.contact.rim else [])
        q, facet = p.contact.points_per_facet, p.contact.facet
        end_by_vertices = p.contact.end_facet in ("vertices", "unrefined")
        end_facets = p.mesh.refine if merged else 1
        self.surfaces: dict[str, Surface] = {
            "blastocyst": gather_surface(state, ["interface_blastocyst"], q, facet, end_by_vertices, on_axis,
                                         end_facets),
            "zona": gather_surface(state, zona_facets, q, facet, end_by_vertices, on_axis, end_facets),
        }
        if p.contact.two_pass:
            self.passes = [("blastocyst", "zona", 0.5), ("zona", "blastocyst", 0.5)]
        else:
            self.passes = [("blastocyst", "zona", 1.0)]
        self.interface_nodes = InterfaceNodes(state, list(self.surfaces.values()))
        self.candidates: dict = {}  #: (slave, master) -> (points, (P, 2 WINDOW + 1) facets), fixed at begin_step
        self.held: dict = {}  #: (slave, master) -> facet of each candidate point at its last evaluation
        self.pairing_escaped = False
        self._evaluated = None  #: (interface displacements, closest points per pass) of the last evaluation
        self._bc_dofs = None

    # ------------------------------------------------------- evaluation
    def interface_displacements(self) -> np.ndarray:
        """Displacements (len(nodes), 2) [R_i] of all interface nodes, gathered on every rank."""
        return self.interface_nodes.displacements()

    def evaluate(self, slave: str, master: str, u_nodes: np.ndarray, points=None, candidates=None,
                 held=None) -> tuple[np.ndarray, np.ndarray, ClosestPoints]:
        """(points, their current positions, their closest points) of the slave body's points
        ``points`` (default: all) on the master body's current surface (projection.closest_points)."""
        s, m = self.surfaces[slave], self.surfaces[master]
        idx = np.arange(len(s.points_X)) if points is None else points
        x_s = s.current_points(u_nodes, idx)
        cp = closest_points(x_s, m.current_curve(u_nodes, self.end_rounding), candidates, held)
        return idx, x_s, cp

    def _candidate_projections(self, u_nodes: np.ndarray) -> tuple[dict, bool]:
        """(per pass: the step's candidate points, their current positions and closest points at the interface
        displacements u_nodes; whether they were computed now).

        The closest points of an evaluation are kept with the displacements they were found at: the Jacobian
        that follows a residual at the same state (every Newton iteration) reuses them, and so do the
        observables of the state a step converged to (its last residual's)."""
        if self._evaluated is not None and np.array_equal(self._evaluated[0], u_nodes):
            return self._evaluated[1], False
        projections = {}
        for slave, master, _ in self.passes:
            idx, cand = self.candidates[(slave, master)]
            projections[(slave, master)] = self.evaluate(slave, master, u_nodes, idx, cand, self.held[(slave, master)])
        self._evaluated = (u_nodes, projections)
        return projections, True

    def _pass_terms(self, want_matrix: bool):
        """Per pass: (nodes, residual, Jacobian) of its active points; a new evaluation updates ``held`` (the
        hysteresis) and ``pairing_escaped``."""
        u_nodes = self.interface_displacements()
        projections, new = self._candidate_projections(u_nodes)
        if new:
            for key, (_, _, cp) in projections.items():
                self.held[key] = cp.seg
                self.pairing_escaped |= cp.escaped
        for slave, master, weight in self.passes:
            pts, x_s, cp = projections[(slave, master)]
            yield point_terms(self.surfaces[slave], self.surfaces[master], cp, x_s, pts, u_nodes,
                              self.penalty * weight, self.current_area, self.coupling, want_matrix)

    # --------------------------------------------------------- lifecycle
    def begin_step(self) -> None:
        """Fix each point's candidate facets from the current trial state (the predictor)."""
        self.pairing_escaped = False
        self._evaluated = None
        u_nodes = self.interface_displacements()
        for slave, master, _ in self.passes:
            _, _, cp = self.evaluate(slave, master, u_nodes)
            S = len(self.surfaces[master].seg_nodes)
            near = (cp.dist < SEARCH_RADIUS) | cp.active
            centre = np.clip(cp.seg, WINDOW, max(S - 1 - WINDOW, WINDOW))
            window = np.clip(centre[:, None] + np.arange(-WINDOW, WINDOW + 1)[None, :], 0, S - 1)
            self.candidates[(slave, master)] = (np.flatnonzero(near), window[near])
            self.held[(slave, master)] = cp.seg[near]

    def coupled_facet_pairs(self, margin: int = 0) -> list[np.ndarray]:
        """Per pass, the sorted codes s S + m of the (slave facet s, master facet m) pairs of the step's candidates:
        each candidate point's facet with every facet of its window (widened by ``margin`` facets on each side)."""
        codes = []
        for slave, master, _ in self.passes:
            idx, cand = self.candidates[(slave, master)]
            S = len(self.surfaces[master].seg_nodes)
            wide = np.arange(-margin, cand.shape[1] + margin)
            facets = np.clip(cand[:, :1] + wide[None, :], 0, S - 1)
            # the points of one slave facet share its nodes: each (slave facet, master facet) pair once
            codes.append(np.unique((self.surfaces[slave].point_facet[idx][:, None] * S + facets).ravel()))
        return codes

    def coupled_node_pairs(self, margin: int = 0) -> np.ndarray:
        """(K, 2) global node pairs coupled by the step's candidates: each candidate point's facet nodes
        with those of every facet of its window, both ways.  With ``margin`` the windows are widened by
        that many facets on each side (a reserve for the Jacobian's pattern, ``PATTERN_MARGIN``; the
        facets projected on stay the window's)."""
        N = self.imap.size_global
        keys = [np.zeros(0, dtype=np.int64)]
        for (slave, master, _), codes in zip(self.passes, self.coupled_facet_pairs(margin)):
            S = len(self.surfaces[master].seg_nodes)
            nodes = np.concatenate([self.surfaces[slave].seg_nodes[codes // S],
                                    self.surfaces[master].master_nodes[codes % S]], axis=1)
            keys.append((nodes[:, :, None] * N + nodes[:, None, :]).ravel())
        keys = np.unique(np.concatenate(keys))
        return np.stack([keys // N, keys % N], axis=1)

    def _dof_masks(self, nodes: np.ndarray, bcs):
        dofs = (2 * nodes[:, :, None] + np.arange(2)).reshape(len(nodes), 2 * nodes.shape[1])
        owned = (dofs >= 2 * self.n0) & (dofs < 2 * (self.n0 + self.n_owned))
        free = self.free_dofs(bcs)[dofs]
        return dofs, owned, free

    def free_dofs(self, bcs) -> np.ndarray:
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
            self._add_to_rows(array, nodes, residual, bcs)

    def add_jacobian(self, A: PETSc.Mat, bcs) -> None:
        """Add the spring stiffness to this rank's rows (Dirichlet rows and columns left out)."""
        for nodes, _, K in self._pass_terms(want_matrix=True):
            if not len(nodes):
                continue
            dofs, owned, free = self._dof_masks(nodes, bcs)
            rows = np.where(owned & free, dofs, -1).astype(PETSc.IntType)  # PETSc skips negative indices
            cols = np.where(free, dofs, -1).astype(PETSc.IntType)
            A.setValuesRCV(rows, cols, K, addv=PETSc.InsertMode.ADD_VALUES)

    def stiffness_row_sums(self, bcs) -> np.ndarray:
        """(2 x owned nodes,) a bound [E_i^a R_i] of the Gershgorin row sums of the springs' Jacobian on this
        rank's free rows: the normal stiffness of every slave point on its closest facet, as if all were in
        contact (penalty.normal_stiffness_rows), so that it holds while contact spreads.  Changes no state."""
        sums = np.zeros(2 * self.n_owned)
        u_nodes = self.interface_displacements()
        for slave, master, weight in self.passes:
            pts, x_s, cp = self.evaluate(slave, master, u_nodes)
            nodes, rows = normal_stiffness_rows(self.surfaces[slave], self.surfaces[master], cp, x_s, pts, u_nodes,
                                                self.penalty * weight, self.current_area)
            self._add_to_rows(sums, nodes, rows, bcs)
        return sums

    def _add_to_rows(self, array: np.ndarray, nodes: np.ndarray, values: np.ndarray, bcs) -> None:
        """Add per-point dof values (P, D) of the points' ``nodes`` (P, D / 2) into this rank's owned rows of
        ``array``, leaving the Dirichlet rows alone."""
        dofs, owned, free = self._dof_masks(nodes, bcs)
        keep = owned & free
        np.add.at(array, dofs[keep] - 2 * self.n0, values[keep])

    def commit(self) -> None:
        """Nothing to store: the pairings come from the current configuration at each step."""

    # ------------------------------------------------------- observables
    def _state_projections(self) -> tuple[np.ndarray, dict]:
        """(interface displacements, per pass the candidates' projections) of the current state: those of the
        last evaluation if it was at this state (a step's converged one).  The points that are not candidates
        lie farther than ``SEARCH_RADIUS`` from the master surface: no spring acts there, and none touches.
        Before the first step the candidates are fixed from the current state (``begin_step``)."""
        if not self.candidates:
            self.begin_step()
        u_nodes = self.interface_displacements()
        return u_nodes, self._candidate_projections(u_nodes)[0]

    def contact_pressures(self) -> dict:
        """Per pass (keyed by the slave body): the slave points' reference polar angle [deg] and their
        spring pressure (K/delta_n) <-g> phi [E_i^a], in the current configuration."""
        _, projections = self._state_projections()
        out = {}
        for slave, master, _ in self.passes:
            s = self.surfaces[slave]
            pts, _, cp = projections[(slave, master)]
            theta = np.degrees(np.arctan2(s.points_X[:, 0], s.points_X[:, 1]))
            pressure = np.zeros(len(theta))
            pressure[pts] = self.penalty * np.maximum(-cp.g, 0.0) * cp.phi
            out[slave] = (theta, pressure)
        return out

    def spring_energy(self) -> float:
        """sum_passes w_pass int 1/2 (K/delta_n) phi <-g>^2 dS [E_i^a R_i^3] [Eqs. 4, 5] over the slave's area of
        ``contact.area``, in the current configuration: the springs' energy, whose gradient their forces are
        with the reference area (penalty.py); the same on every rank."""
        u_nodes, projections = self._state_projections()
        energy = 0.0
        for slave, master, weight in self.passes:
            pts, x_s, cp = projections[(slave, master)]
            act = cp.active
            area, _ = slave_weights(self.surfaces[slave], x_s[act], u_nodes, pts[act], self.current_area)
            energy += float(np.sum(0.5 * weight * self.penalty * area * cp.phi[act] * cp.g[act] ** 2))
        return energy

    def _touching(self, cp: ClosestPoints) -> np.ndarray:
        """Points within ``TOUCHING_GAP`` of the master surface (and not beyond its free end)."""
        return (cp.g < TOUCHING_GAP * self.R_i) & (cp.phi > 0)

    def observables(self) -> dict:
        """contact_fraction (of the blastocyst's reference interface area with active springs),
        zona_contact_fraction (of the zona's interface area touching the blastocyst, gap below
        ``TOUCHING_GAP``: it falls when the blastocyst separates from the zona),
        zona_contact_depth (how far the touching zona reaches from its free edge: the largest reference arc
        length R (theta - theta_0) of a touching zona point [R_i], 0 on the rim face and without contact:
        0.09-0.10 on the published mesh once the blastocyst rests on the rim only),
        max_penetration (the largest spring compression phi |g| [R_i]: the overlap of the surfaces, which
        beyond the zona's free end fades with the springs, since no zona is there), contact_force (the
        springs' total normal force K/delta_n phi |g| [E_i^a R_i^2], on the area of ``contact.area``),
        surface_zigzag_blastocyst, surface_zigzag_zona (the largest zigzag of each body's surface node polyline
        [deg], element_quality.zigzag: the 2 x 2 rule's bowed edges where the springs press a surface)."""
        u_nodes, projections = self._state_projections()
        fraction, penetration, force = {}, 0.0, 0.0
        for slave, master, weight in self.passes:
            s = self.surfaces[slave]
            pts, x_s, cp = projections[(slave, master)]
            act = cp.active
            counted = pts[act if slave == "blastocyst" else self._touching(cp)]
            fraction[slave] = float(s.weights[counted].sum() / s.weights.sum())
            if slave == "zona":
                touching_zona = counted
            compression = -cp.phi[act] * cp.g[act]
            penetration = max(penetration, float(compression.max(initial=0.0)) / self.R_i)
            area, _ = slave_weights(s, x_s[act], u_nodes, pts[act], self.current_area)
            force += float(np.sum(weight * self.penalty * area * compression))
        if "zona" not in fraction:  # one pass: the zona's points are not springs, but their contact is seen
            _, _, cp = self.evaluate("zona", "blastocyst", u_nodes)
            touching_zona = np.flatnonzero(self._touching(cp))
            fraction["zona"] = float(self.surfaces["zona"].weights[touching_zona].sum()
                                     / self.surfaces["zona"].weights.sum())
        X = self.surfaces["zona"].points_X[touching_zona]
        theta0 = math.radians(self.state.shell_mesh.theta0_deg)
        depth = np.hypot(X[:, 0], X[:, 1]) * (np.arctan2(X[:, 0], X[:, 1]) - theta0)
        return {"contact_fraction": fraction["blastocyst"], "zona_contact_fraction": fraction["zona"],
                "zona_contact_depth": max(float(depth.max(initial=0.0)), 0.0),
                "max_penetration": penetration, "contact_force": force,
                **{f"surface_zigzag_{body}": float(zigzag(surface.current_polyline(u_nodes)).max(initial=0.0))
                   for body, surface in self.surfaces.items()}}
