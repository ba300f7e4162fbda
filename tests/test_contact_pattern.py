"""The Jacobian's sparsity pattern built from a form's pattern and the node pairs a contact couples."""

import numpy as np
import pytest
import ufl
from mpi4py import MPI
from petsc4py import PETSc

import dolfinx.fem as fem
import dolfinx.fem.petsc
import dolfinx.mesh

from hatching_fenicsx import parameters as P
from hatching_fenicsx.mechanics.contact.pattern import form_pairs, jacobian_matrix, owned_pair_keys
from hatching_fenicsx.schemes.newton import NewtonSolver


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


def symbolic_factorisations() -> int:
    """How many LU symbolic factorisations (MUMPS analyses) PETSc has logged in this process."""
    return PETSc.Log.Event("MatLUFactorSym").getPerfInfo()["count"]


def holds(A, pairs) -> bool:
    """Whether A stores the (2 i, 2 j) entry of every node pair (i, j) whose row this rank owns (all ranks)."""
    entries, (start, end) = matrix_entries(A), A.getOwnershipRange()
    mine = all((2 * i, 2 * j) in entries for i, j in pairs if start <= 2 * i < end)
    return A.getComm().tompi4py().allreduce(mine, MPI.LAND)


@pytest.mark.mpi
def test_matrix_and_its_symbolic_factorisation_kept_while_the_pairs_fit_the_pattern():
    """NewtonSolver.couple on a Poisson-type vector problem: the matrix is rebuilt with the reserve, then kept
    (the same Mat, Newton solves with no new LU analysis) for pairs of the reserve it holds, and rebuilt on
    every rank (one new analysis) for a pair its stored entries lack, which the new matrix then holds."""
    PETSc.Log.begin()
    msh = dolfinx.mesh.create_unit_square(MPI.COMM_WORLD, 4, 4, dolfinx.mesh.CellType.quadrilateral)
    V = fem.functionspace(msh, ("Lagrange", 2, (2,)))
    u, v = fem.Function(V), ufl.TestFunction(V)
    F = ufl.inner(ufl.grad(u), ufl.grad(v)) * ufl.dx - ufl.inner(ufl.as_vector([1.0, 2.0]), v) * ufl.dx
    msh.topology.create_connectivity(1, 2)
    boundary = dolfinx.mesh.locate_entities_boundary(msh, 1, lambda x: np.full(x.shape[1], True))
    bc = fem.dirichletbc(np.zeros(2), fem.locate_dofs_topological(V, 1, boundary), V)
    newton = NewtonSolver(F, u, [bc], P.load("case1"))
    N = V.dofmap.index_map.size_global
    rng = np.random.default_rng(5)
    first, reserve = rng.integers(0, N, size=(20, 2)), rng.integers(0, N, size=(20, 2))
    assert newton.couple(first, lambda: np.concatenate([first, reserve]))
    A, analyses = newton.matrix, symbolic_factorisations()
    assert holds(A, first) and holds(A, reserve)
    assert newton.solve(1)[1] and symbolic_factorisations() == analyses + 1
    for pairs in (reserve, first[:5]):  # pairs the pattern holds: no rebuild, no new analysis
        assert not newton.couple(pairs) and newton.matrix is A
        assert newton.solve(1)[1] and symbolic_factorisations() == analyses + 1
    outside = next(q for q in rng.integers(0, N, size=(200, 1, 2)) if not holds(A, q))
    assert newton.couple(np.concatenate([reserve, outside])) and newton.matrix is not A
    assert holds(newton.matrix, outside) and holds(newton.matrix, reserve)
    assert newton.solve(1)[1] and symbolic_factorisations() == analyses + 2
