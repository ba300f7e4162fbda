"""The Jacobian's sparsity pattern: the form's own, enlarged by node pairs a contact couples.

Pairs are (row node, column node) in global node indices; a coupled pair (i, j) means
that both dofs of node i have entries in the columns of both dofs of node j.  A pair
is stored as the key i N + j (N the global number of nodes), rows owned by this rank.
"""

from __future__ import annotations

import dolfinx.fem as fem
import numpy as np
from petsc4py import PETSc


def form_pairs(J: fem.Form) -> np.ndarray:
    """Sorted keys of the node pairs in the sparsity pattern of the bilinear form J (this rank's rows)."""
    sp = fem.create_sparsity_pattern(J)
    sp.finalize()
    imap = J.function_spaces[0].dofmap.index_map
    indices, offsets = sp.graph
    col_global = sp.index_map(1).local_to_global(indices.astype(np.int32))
    row_of = np.repeat(np.arange(imap.size_local), np.diff(offsets)[: imap.size_local])
    N = imap.size_global
    return np.unique((imap.local_range[0] + row_of).astype(np.int64) * N + col_global[: len(row_of)])


def owned_pair_keys(pairs: np.ndarray, index_map) -> np.ndarray:
    """Sorted unique keys of the node ``pairs`` (K, 2) whose row node this rank owns."""
    N, (n0, n1) = index_map.size_global, index_map.local_range
    keys = np.unique(pairs[:, 0].astype(np.int64) * N + pairs[:, 1])
    return keys[(keys // N >= n0) & (keys // N < n1)]


def contains(pattern_keys: np.ndarray, keys: np.ndarray) -> bool:
    """Whether the sorted keys ``pattern_keys`` hold every key of ``keys``."""
    at = np.minimum(np.searchsorted(pattern_keys, keys), len(pattern_keys) - 1)
    return bool(np.all(pattern_keys[at] == keys)) if len(pattern_keys) else not len(keys)


def jacobian_matrix(form_keys: np.ndarray, coupled_keys: np.ndarray, index_map, lgmap, prefix: str) -> PETSc.Mat:
    """The blocked (2 x 2 per node pair) AIJ matrix whose pattern is the union of the form's pairs and the
    coupled pairs (keys of this rank's rows); adding outside the pattern is an error.  Collective."""
    N, n0, n_owned = index_map.size_global, index_map.local_range[0], index_map.size_local
    merged = np.union1d(form_keys, coupled_keys)
    block_rows, block_cols = merged // N - n0, merged % N
    counts = np.bincount(block_rows, minlength=n_owned)
    # each node row becomes two dof rows, each with the two dof columns of every node column
    scalar_cols = np.stack([2 * block_cols, 2 * block_cols + 1], axis=1).ravel()
    starts = np.repeat(2 * np.concatenate([[0], np.cumsum(counts)[:-1]]), 2)
    lengths = np.repeat(2 * counts, 2)
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    take = np.arange(offsets[-1]) - np.repeat(offsets[:-1], lengths) + np.repeat(starts, lengths)
    size = (2 * n_owned, 2 * N)
    A = PETSc.Mat().createAIJ((size, size), bsize=2, comm=index_map.comm,
                              csr=(offsets.astype(PETSc.IntType), scalar_cols[take].astype(PETSc.IntType)))
    A.setLGMap(*lgmap)
    A.setOptionsPrefix(prefix)
    A.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)
    return A
