"""PETSc options of the implicit solver (prefix ``hatching_``): the defaults, the numerics, the user's table.

:func:`check` tries the user's ``petsc.*`` options on a throwaway SNES before any work, so that a value PETSc
refuses is a one-line input error naming the option rather than a PETSc error in the middle of a run.
"""

from __future__ import annotations

import logging

from .. import parameters as P

log = logging.getLogger(__name__)

PREFIX = "hatching_"

DEFAULT_PETSC_OPTIONS = {
    "snes_type": "newtonls",
    "snes_linesearch_type": "basic",
    "ksp_type": "preonly",
    "pc_type": "lu",
    "pc_factor_mat_solver_type": "mumps",
    # MUMPS's ordering: approximate minimum fill (AMF), and no scaling (the unknowns are dimensionless and of one
    # kind).  On case 1's Jacobian (5484 dofs, contact coupled) AMF needs 44-52 % fewer flops than METIS, MUMPS's
    # own choice; both together factorise 31-37 % faster, with no off-diagonal pivot and the same residual
    # (docs/numerical_method.md)
    "mat_mumps_icntl_7": 2,
    "mat_mumps_icntl_8": 0,
}


def solver_options(params: P.Parameters) -> dict:
    """Every option of the implicit solver's SNES: defaults, then the numerics, then ``petsc.*``."""
    n = params.numerics
    return {**DEFAULT_PETSC_OPTIONS, "snes_max_it": n.max_newton_iterations, "snes_rtol": n.newton_rtol,
            "snes_atol": n.newton_atol, "snes_stol": n.newton_stol,
            **params.petsc}


def _refusal(options: dict) -> str | None:
    """PETSc's last message line if a SNES (with its KSP, PC and line search) refuses ``options``, else None."""
    from mpi4py import MPI
    from petsc4py import PETSc

    prefix = "hatching_check_"
    database = PETSc.Options()
    for key, value in options.items():
        database[prefix + key] = "" if value is None else value
    snes = PETSc.SNES().create(MPI.COMM_SELF)
    try:
        snes.setOptionsPrefix(prefix)
        snes.setFromOptions()
        snes.getLineSearch().setFromOptions()
        ksp = snes.getKSP()
        ksp.setFromOptions()
        ksp.getPC().setFromOptions()
        return None
    except PETSc.Error as exc:
        lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
        return lines[-1].lstrip("[0] ") if lines else f"error code {exc.ierr}"
    finally:
        snes.destroy()
        for key in options:
            database.delValue(prefix + key)


def check(params: P.Parameters) -> None:
    """ParameterError naming the first ``petsc.*`` option whose value PETSc refuses (checked before work)."""
    if not params.petsc or _refusal(solver_options(params)) is None:
        return
    base = solver_options(P.Parameters())
    for key, value in params.petsc.items():
        reason = _refusal({**base, key: value})
        if reason is not None:
            raise P.ParameterError(f"petsc.{key} = {value!r}: PETSc refuses it ({reason})")
    raise P.ParameterError(f"petsc: PETSc refuses this combination of options ({_refusal(solver_options(params))})")
