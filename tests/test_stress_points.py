"""The stress-point state on a tiny mesh against closed forms: the stiffening switch, tau_1, the commit."""

import math

import basix
import basix.ufl
import dolfinx.fem as fem
import dolfinx.mesh
import numpy as np
import pytest
import ufl
from mpi4py import MPI

from hatching_fenicsx import parameters as P
from hatching_fenicsx.geometry.two_shells import CELL_TAGS
from hatching_fenicsx.mechanics import mesh as M
from hatching_fenicsx.mechanics.material import PointDriver, principal_log_strains, principal_stresses
from hatching_fenicsx.mechanics.state import MechanicsState

#: u = (a R + g Z, h R + c Z^2 / 2): in both displacement spaces exactly, strains varying over the mesh
A, G, H, C = 0.05, 0.1, -0.05, 0.3
#: the closed forms of the strain measures of lambda_max (docs/model.md §4)
MEASURES = {"nominal": lambda lam: lam - 1.0, "log": np.log, "green": lambda lam: 0.5 * (lam**2 - 1.0)}


def two_body_state(*overrides: str) -> MechanicsState:
    """A MechanicsState on 6 x 4 straight cells of R in [0.5, 1.5], Z in [-1, 1]: blastocyst for R < 1, zona beyond."""
    msh = dolfinx.mesh.create_rectangle(MPI.COMM_WORLD, [[0.5, -1.0], [1.5, 1.0]], [6, 4],
                                        dolfinx.mesh.CellType.quadrilateral)
    topology = msh.topology.index_map(2)
    cells = np.arange(topology.size_local + topology.num_ghosts, dtype=np.int32)
    inner = dolfinx.mesh.compute_midpoints(msh, 2, cells)[:, 0] < 1.0
    tags = dolfinx.mesh.meshtags(msh, 2, cells, np.where(inner, CELL_TAGS["blastocyst"], CELL_TAGS["zona"]))
    no_facets = dolfinx.mesh.meshtags(msh, 1, np.zeros(0, np.int32), np.zeros(0, np.int32))
    return MechanicsState(M.ShellMesh(msh, tags, no_facets, 0, 0.0), P.load("case1", list(overrides)))


def point_coordinates(state, cells) -> np.ndarray:
    """(cells, points, 2) reference (R, Z) of the stress points of ``cells``."""
    sp = state.stress_points
    X = fem.Expression(ufl.SpatialCoordinate(state.shell_mesh.mesh), sp.points)
    return X.eval(state.shell_mesh.mesh, cells).reshape(len(cells), sp.npts, 2)


def deformation_gradient(X: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """(..., 3, 3) F of ``scale`` x the displacement (A, G, H, C) at reference points X (..., 2)."""
    R, Z = X[..., 0], X[..., 1]
    F = np.zeros(X.shape[:-1] + (3, 3))
    F[..., 0, 0], F[..., 0, 1] = 1 + scale * A, scale * G
    F[..., 1, 0], F[..., 1, 1] = scale * H, 1 + scale * C * Z
    F[..., 2, 2] = 1 + scale * (A + G * Z / R)
    return F


def displace(state, scale: float = 1.0, previous: float = 0.0) -> None:
    """u = ``scale`` x (a R + g Z, h R + c Z^2/2) and u_n = ``previous`` x the same."""
    for function, factor in ((state.u, scale), (state.u_n, previous)):
        function.interpolate(lambda x, f=factor: f * np.stack([A * x[0] + G * x[1], H * x[0] + 0.5 * C * x[1] ** 2]))


#: eps_s per measure, and a measure whose reading switches other points at that eps_s on this mesh
THRESHOLDS = {"nominal": (0.07, "log"), "log": (0.07, "nominal"), "green": (0.0605, "nominal")}


@pytest.mark.mpi
@pytest.mark.parametrize("measure", sorted(MEASURES))
def test_stiffening_switch_is_eps_mx_above_eps_s_in_the_shells_measure(measure):
    """[Eqs. 10, 11] on a non-uniform strain: after ``commit`` the flags are 1 exactly at the stress points where
    the max principal strain of u (eigvalsh of F F^T of the closed-form F, in the shell's strain measure)
    exceeds eps_s (no point within 1e-6 of it; another measure's reading would differ); the zona with eps_s = inf
    keeps 0 although strained beyond; the max principal log strain of u_n is ln lambda_max."""
    eps_s, other = THRESHOLDS[measure]
    state = two_body_state(f"blastocyst.eps_s={eps_s}", f"blastocyst.strain_measure={measure}", "zona.eps_s=inf")
    sp, comm = state.stress_points, MPI.COMM_WORLD
    displace(state, 1.0, 1.0)
    sp.commit()
    cells = sp.owned_cells["blastocyst"]
    lam = np.exp(principal_log_strains(deformation_gradient(point_coordinates(state, cells)))[..., -1])
    expected = (MEASURES[measure](lam) > eps_s).astype(float)
    assert comm.allreduce(float(np.abs(MEASURES[measure](lam) - eps_s).min(initial=1.0)), MPI.MIN) > 1e-6
    assert comm.allreduce(int(np.sum(expected != (MEASURES[other](lam) > eps_s))), MPI.SUM) > 0
    assert np.array_equal(sp.stiffened(cells), expected)
    fraction = comm.allreduce(float(expected.sum()), MPI.SUM) / comm.allreduce(expected.size, MPI.SUM)
    assert 0.2 < fraction < 0.8 and sp.stiffened_fraction("blastocyst") == pytest.approx(fraction, abs=1e-15)
    zona = sp.owned_cells["zona"]
    zona_lam = np.exp(principal_log_strains(deformation_gradient(point_coordinates(state, zona)))[..., -1])
    assert comm.allreduce(float(MEASURES[measure](zona_lam).max(initial=0.0)), MPI.MAX) > eps_s
    assert np.all(sp.stiffened(zona) == 0.0) and sp.stiffened_fraction("zona") == 0.0
    assert comm.allreduce(float(np.abs(sp.max_log_strain(cells) - np.log(lam)).max(initial=0.0)), MPI.MAX) < 1e-12


@pytest.mark.mpi
def test_tau1_of_stored_tensors_is_their_closed_form_principal_value():
    """tau_1 of stored (rr, zz, tt, rz): pure in-plane shear (s, -s, 0, t) gives sqrt(s^2 + t^2); a tensor with
    the largest value in the hoop direction gives it; tensors varying from point to point agree with eigvalsh
    of their 3x3 form (principal values too)."""
    state = two_body_state()
    sp = state.stress_points
    s, t = 0.3, -0.4
    sp.stress_values()[:] = (s, -s, 0.0, t)
    assert np.abs(sp.tau1() - math.hypot(s, t)).max() < 1e-15
    sp.stress_values()[:] = (0.1, 0.2, 0.7, 0.05)
    assert np.all(sp.tau1() == 0.7)
    cells = np.arange(sp.stress_values().shape[0], dtype=np.int32)
    X = point_coordinates(state, cells)
    R, Z = X[..., 0], X[..., 1]
    tau = sp.stress_values()
    tau[..., 0], tau[..., 1], tau[..., 2], tau[..., 3] = R * Z, 1.0 - R, 0.5 * Z, R**2 - 0.2
    full = np.zeros(R.shape + (3, 3))
    full[..., 0, 0], full[..., 1, 1], full[..., 2, 2] = tau[..., 0], tau[..., 1], tau[..., 2]
    full[..., 0, 1] = full[..., 1, 0] = tau[..., 3]
    exact = principal_stresses(full)
    assert np.abs(np.sort(sp.principal_stresses(), axis=-1) - exact).max() < 1e-14
    assert np.abs(sp.tau1() - exact[..., -1]).max() < 1e-14


@pytest.mark.mpi
def test_commit_follows_the_material_point_driver_with_the_lagged_switch():
    """Two steps, to the closed-form F and then to 2F - I: after each ``commit`` tau_n at every stress point equals
    the NumPy PointDriver's (the same update per point, with its own lag), the second step on the b moduli
    (E_b = 20 E_a, elastic) where the first step's strain passed eps_s, on the a moduli elsewhere."""
    state = two_body_state("blastocyst.eps_s=0.07", "blastocyst.E_b=20.0", "blastocyst.mu_b=inf", "zona.eps_s=inf")
    sp = state.stress_points
    dt = 0.3
    sp.set_time_step(dt)
    cells = sp.owned_cells["blastocyst"]
    X = point_coordinates(state, cells)
    drivers = [PointDriver(state.params.blastocyst) for _ in range(X[..., 0].size)]
    for scale in (1.0, 2.0):
        displace(state, scale, scale - 1.0)
        sp.commit()
        F = deformation_gradient(X, scale).reshape(-1, 3, 3)
        expected = np.array([driver.step(F_point, dt) for driver, F_point in zip(drivers, F)]).reshape(-1, 3, 3)
        stored = expected[:, [0, 1, 2, 0], [0, 1, 2, 1]].reshape(sp.stress_values(cells).shape)
        assert np.abs(sp.stress_values(cells) - stored).max(initial=0.0) < 1e-12
        assert np.array_equal(sp.stiffened(cells).ravel(), np.array([d.stiff for d in drivers], dtype=float))
        if scale == 1.0:  # the second step runs on both branches
            stiff = MPI.COMM_WORLD.allreduce(sum(d.stiff for d in drivers), MPI.SUM)
            assert 0 < stiff < MPI.COMM_WORLD.allreduce(len(drivers), MPI.SUM)


def _stiffness_null_space_dimension(family: str, points: int, radius: float | None) -> int:
    """Zero eigenvalues of one element's small-strain stiffness (unit moduli) integrated on ``points`` x
    ``points`` Gauss points: the plane one (radius None) or the axisymmetric one of a square of side 0.1 at
    R = ``radius`` (the hoop strain u_r / R and the weight R added)."""
    element = basix.ufl.element(family, "quadrilateral", 2)
    xi, w = basix.make_quadrature(basix.CellType.quadrilateral, 2 * points - 1)  # the stress points' rule
    N, dN_dx, dN_dy = element.tabulate(1, xi)[:3]
    h = 0.1
    n = N.shape[1]
    K = np.zeros((2 * n, 2 * n))
    for k in range(len(xi)):
        B = np.zeros((4, 2 * n))
        B[0, 0::2], B[1, 1::2] = dN_dx[k] / h, dN_dy[k] / h
        B[2, 0::2], B[2, 1::2] = dN_dy[k] / h, dN_dx[k] / h
        R = 1.0 if radius is None else radius + h * (xi[k, 0] - 0.5)
        if radius is not None:
            B[3, 0::2] = N[k] / R
        K += w[k] * R * B.T @ B
    eigenvalues = np.linalg.eigvalsh(K)
    return int(np.sum(eigenvalues < 1e-10 * eigenvalues.max()))


@pytest.mark.parametrize("radius, rigid", [(None, 3), (1.0, 1), (0.3, 1)])
def test_the_2x2_rule_leaves_the_serendipity_element_one_zero_energy_mode_and_3x3_none(radius, rigid):
    """numerics.stress_points (docs/numerical_method.md, "Discretisation"): on 2 x 2 stress points the 8-node
    element (the solver's "S", basix's) has one zero-energy mode besides its rigid motions (3 in the plane, 1 in
    axisymmetry: the axial translation), in axisymmetry too; on 3 x 3 none.  The 9-node element on 2 x 2: three."""
    assert _stiffness_null_space_dimension("S", 2, radius) == rigid + 1
    assert _stiffness_null_space_dimension("S", 3, radius) == rigid
    assert _stiffness_null_space_dimension("Q", 2, radius) == rigid + 3
    assert _stiffness_null_space_dimension("Q", 3, radius) == rigid
