"""The Jacobian's sparsity pattern built from a form's pattern and the node pairs a contact couples."""

import numpy as np
import pytest
import ufl
from mpi4py import MPI
from petsc4py import PETSc

import dolfinx.fem as fem
import dolfinx.fem.petsc
import dolfinx.mesh

from hatching_fenicsx.mechanics.contact.pattern import form_pairs, jacobian_matrix, owned_pair_keys


def matrix_entries(A) -> set:
    """The (row, column) dof entries stored in this rank's rows of A."""
    start, end = A.getOwnershipRange()
    return {(i, int(j)) for i in range(start, end) for j in A.getRow(i)[0]}


@pytest.mark.mpi
def test_matrix_holds_the_form_pattern_and_every_coupled_node_pair():
    """On a vector P2 space: the built matrix stores exactly the entries dolfinx assembles for the form plus both dofs x
    both dofs of every coupled node pair (pairs drawn at random across the mesh, most not neighbours), and
    accepts values at all of them while refusing a new nonzero elsewhere."""
    msh = dolfinx.mesh.create_unit_square(MPI.COMM_WORLD, 4, 4, dolfinx.mesh.CellType.quadrilateral)
    V = fem.functionspace(msh, ("Lagrange", 2, (2,)))
    u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
    J = fem.form(ufl.inner(u, v) * ufl.dx)
    reference = dolfinx.fem.petsc.assemble_matrix(J)  # the form's entries (zeros of the element blocks kept)
    reference.assemble()
    imap = V.dofmap.index_map
    N = imap.size_global
    rng = np.random.default_rng(2)
    pairs = rng.integers(0, N, size=(60, 2))
    A = jacobian_matrix(form_pairs(J), owned_pair_keys(pairs, imap), imap, reference.getLGMap(),
                        reference.getOptionsPrefix() or "")
    A.assemble()
    n0, n1 = imap.local_range
    coupled = {(2 * i + a, 2 * j + b) for i, j in pairs if n0 <= i < n1 for a in (0, 1) for b in (0, 1)}
    assert len(coupled) > 0
    entries = matrix_entries(A)
    assert entries == matrix_entries(reference) | coupled
    rows = np.array(sorted({r for r, _ in coupled}), dtype=np.int32)
    A.setOption(A.Option.NEW_NONZERO_ALLOCATION_ERR, True)
    for r, c in coupled:
        A.setValue(r, c, 1.0, addv=True)
    A.assemble()
    missing = next((r, c) for r in rows for c in range(2 * N) if (r, c) not in entries)
    with pytest.raises(PETSc.Error):
        A.setValue(*missing, 1.0, addv=True)
