"""The two-shell DOLFINx mesh built from the Gmsh geometry in ``geometry/``."""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
from dataclasses import dataclass

import numpy as np
from mpi4py import MPI

import dolfinx
import dolfinx.io.gmsh
import gmsh
import ufl

from ..geometry.two_shells import CELL_TAGS, FACET_TAGS, build, rim_corner_elements
from ..parameters import Parameters, meshed_theta0, opening_elements

log = logging.getLogger(__name__)

#: Node ordering of a DOLFINx 9-node quadrilateral's boundary, counter-clockwise in reference space.
Q9_BOUNDARY = (0, 4, 1, 6, 3, 7, 2, 5)


@dataclass
class ShellMesh:
    """The mesh of both shells with its named cell and facet tags."""

    mesh: dolfinx.mesh.Mesh
    cell_tags: dolfinx.mesh.MeshTags
    facet_tags: dolfinx.mesh.MeshTags
    n_open: int  #: meridian elements in the opening
    theta0_deg: float  #: opening angle of the mesh [degrees]

    @property
    def comm(self) -> MPI.Comm:
        """The mesh's MPI communicator."""
        return self.mesh.comm

    def cells(self, body: str) -> np.ndarray:
        """Local cells of a body ("blastocyst" or "zona")."""
        return self.cell_tags.find(CELL_TAGS[body])

    def facets(self, name: str) -> np.ndarray:
        """Local facets of a tag (see ``FACET_TAGS``)."""
        return self.facet_tags.find(FACET_TAGS[name])

    def dx(self, body: str | None = None, points: int = 2):
        """Volume measure with an explicit Gauss rule (``points`` per direction)."""
        md = {"quadrature_degree": 2 * points - 1}
        measure = ufl.Measure("dx", domain=self.mesh, subdomain_data=self.cell_tags, metadata=md)
        return measure if body is None else measure(CELL_TAGS[body])

    def ds(self, name: str, points: int = 3):
        """Facet measure on a tag with an explicit Gauss rule (``points`` per facet)."""
        md = {"quadrature_degree": 2 * points - 1}
        measure = ufl.Measure("ds", domain=self.mesh, subdomain_data=self.facet_tags, metadata=md)
        return measure(FACET_TAGS[name])

    def bodies(self) -> list[str]:
        """The bodies the mesh holds: ("blastocyst",) or ("blastocyst", "zona")."""
        return [b for b in CELL_TAGS if self.comm.allreduce(len(self.cells(b)), MPI.SUM) > 0]


#: signals whose handlers Gmsh's initialisation resets to the default action in C, behind Python's back (measured
#: with Gmsh 4.x: SIGTERM would then end a run at once, rc 143, instead of interrupting it after the current step)
GMSH_RESET_SIGNALS = (signal.SIGTERM, signal.SIGHUP, signal.SIGPIPE)


@contextlib.contextmanager
def _gmsh_session():
    started = not gmsh.isInitialized()
    if started:
        handlers = {sig: signal.getsignal(sig) for sig in GMSH_RESET_SIGNALS}
        gmsh.initialize(interruptible=False)
        if threading.current_thread() is threading.main_thread():  # Python's handlers installed again
            for sig, handler in handlers.items():
                if handler is not None:
                    signal.signal(sig, handler)
    gmsh.option.setNumber("General.Terminal", 0)
    try:
        yield gmsh
    finally:
        gmsh.clear()
        if started:
            gmsh.finalize()


def _build_model(p: Parameters) -> None:
    m = p.mesh
    g = p.geometry
    build(gmsh, g.R_i, g.R_s, g.R_o, opening_elements(p), m.n_meridian * m.refine,
          m.n_thickness * m.refine, g.with_zona, m.n_meridian_zona * m.refine, g.rim_radius,
          rim_corner_elements(g.R_s, g.R_o, m.n_thickness, g.rim_radius) * m.refine)


def create(p: Parameters, comm: MPI.Comm = MPI.COMM_WORLD) -> ShellMesh:
    """Mesh both shells (Gmsh on rank 0, distributed by DOLFINx)."""
    with _gmsh_session():
        if comm.rank == 0:
            _build_model(p)
        data = dolfinx.io.gmsh.model_to_mesh(gmsh.model, comm, 0, gdim=2)
    data.mesh.topology.create_connectivity(1, 2)
    shell_mesh = ShellMesh(data.mesh, data.cell_tags, data.facet_tags, opening_elements(p), meshed_theta0(p))
    log.debug("mesh: %s", summary(shell_mesh))
    return shell_mesh


def write_msh(p: Parameters, path) -> None:
    """Write the Gmsh mesh file (serial, rank 0 only)."""
    with _gmsh_session():
        _build_model(p)
        gmsh.write(str(path))


def summary(shell_mesh: ShellMesh) -> dict:
    """Global counts: cells per body, facets per tag, geometry nodes, and the meshed opening angle."""
    comm = shell_mesh.comm
    tdim = shell_mesh.mesh.topology.dim
    n_owned_cells = shell_mesh.mesh.topology.index_map(tdim).size_local
    n_owned_facets = shell_mesh.mesh.topology.index_map(tdim - 1).size_local
    cells = {b: int(comm.allreduce(int(np.sum(shell_mesh.cells(b) < n_owned_cells)), MPI.SUM)) for b in CELL_TAGS}
    facets = {f: int(comm.allreduce(int(np.sum(shell_mesh.facets(f) < n_owned_facets)), MPI.SUM))
              for f in FACET_TAGS}
    return {
        "cells": cells,
        "theta0_deg": shell_mesh.theta0_deg,
        "n_open": shell_mesh.n_open,
        "facets": facets,
        "nodes": int(shell_mesh.mesh.geometry.index_map().size_global),
    }


def cell_outlines(shell_mesh: ShellMesh, displacement=None) -> dict[str, list[np.ndarray]]:
    """Boundary polygons (8 nodes, current or reference positions) of the owned cells per body, gathered on rank 0.

    ``displacement``: optional (num_nodes, 2) array of geometry-node displacements.
    """
    msh = shell_mesh.mesh
    x = msh.geometry.x[:, :2].copy()
    if displacement is not None:
        x += displacement
    n_owned = msh.topology.index_map(2).size_local
    dofmap = msh.geometry.dofmaps[0]
    out = {}
    for body in CELL_TAGS:
        cells = shell_mesh.cells(body)
        cells = cells[cells < n_owned]
        local = x[dofmap[cells][:, Q9_BOUNDARY]] if len(cells) else np.zeros((0, 8, 2))
        gathered = shell_mesh.comm.gather(local, root=0)
        out[body] = np.concatenate(gathered) if shell_mesh.comm.rank == 0 else None
    return out
