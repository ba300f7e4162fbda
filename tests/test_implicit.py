"""The implicit solver without contact against closed forms and its own invariants (docs/model.md section 7)."""

import math

import dolfinx.fem as fem
import numpy as np
import pytest
from conftest import assert_parallel_equals_serial, shared_dir
from mpi4py import MPI
from petsc4py import PETSc

from hatching_fenicsx import parameters as P
from hatching_fenicsx.mechanics.closed_forms import compressible_hencky_sphere_pressure, hencky_sphere_pressure
from hatching_fenicsx.simulation.history import read_history
from hatching_fenicsx.simulation.runner import run
from hatching_fenicsx.simulation.simulation import Simulation

COARSE = ["mesh.n_meridian=16", "mesh.n_thickness=2"]


def thick_sphere_errors(tmp_path, refine: int):
    params = P.load("thick-sphere", [*COARSE, f"mesh.refine={refine}", "run.volume_end=2.0"])
    result = run(params, shared_dir(tmp_path) / f"r{refine}", progress=False)
    assert result.status == "finished" and result.termination == "end volume reached"
    h = read_history(shared_dir(tmp_path) / f"r{refine}" / "history.csv")
    keep = h["volume_ratio"] > 1.02
    V, p = h["volume_ratio"][keep], h["pressure"][keep]
    nu = params.blastocyst.nu
    incompressible = np.array([hencky_sphere_pressure(v, [1.0, 1.2], [1.0]) for v in V])
    compressible = np.array([compressible_hencky_sphere_pressure(v, [1.0, 1.2], [1.0], [nu]) for v in V[::4]])
    return np.abs(p / incompressible - 1).max(), np.abs(p[::4] / compressible - 1).max(), V.max()


def test_thick_sphere_matches_hencky_and_converges(tmp_path):
    """Elastic thick sphere B/A = 1.2, nu = 0.499, up to V/V0 = 2."""
    coarse_inc, coarse_comp, v_max = thick_sphere_errors(tmp_path, 1)
    fine_inc, fine_comp, _ = thick_sphere_errors(tmp_path, 2)
    assert v_max >= 2.0
    assert coarse_inc < 0.01 and fine_inc < 0.01
    assert coarse_comp < 0.005
    assert fine_comp < coarse_comp / 4


#: the measures of Eqs. 10-11 as thresholds on the principal log strain for eps_s (written from their definitions)
LOG_THRESHOLD = {"log": lambda e: e, "nominal": math.log1p, "green": lambda e: 0.5 * math.log1p(2 * e)}


@pytest.mark.parametrize("measure", sorted(LOG_THRESHOLD))
def test_stiffening_thick_sphere_switches_where_its_strain_measure_crosses_eps_s(tmp_path, measure):
    """Elastic thick sphere B/A = 1.2 stiffening from E_a = 1 to E_b = 3 at eps_s = 0.15 in each strain measure:
    the first stiffened stress point appears when the innermost Gauss points' hoop strain crosses eps_s in that
    measure (incompressible kinematics), and p(V) follows the switched Hencky sphere of that measure to 2 %,
    while the other measures' switched spheres differ from it by more than 5 % at V/V0 = 2."""
    eps_s = 0.15
    params = P.load("thick-sphere", [*COARSE, "blastocyst.E_b=3", f"blastocyst.eps_s={eps_s}",
                                     f"blastocyst.strain_measure={measure}", "run.volume_end=2.0"])
    result = run(params, shared_dir(tmp_path) / measure, progress=False)
    assert result.termination == "end volume reached"
    h = read_history(shared_dir(tmp_path) / measure / "history.csv")
    V, p = h["volume_ratio"], h["pressure"]
    # innermost stress points: 2-point Gauss rule in the first of n_thickness = 2 elements
    R_gauss = 1.0 + 0.1 * (0.5 - 0.5 / math.sqrt(3.0))
    V_cross = 1.0 + R_gauss**3 * (math.exp(3 * LOG_THRESHOLD[measure](eps_s)) - 1.0)
    assert V[np.argmax(h["stiffened_fraction"] > 0)] == pytest.approx(V_cross, rel=0.01)
    reference = {m: [hencky_sphere_pressure(v, [1.0, 1.2], [1.0], [(3.0, f(eps_s))]) for v in V]
                 for m, f in LOG_THRESHOLD.items()}
    keep = V > 1.02
    assert np.abs(p[keep] / np.array(reference[measure])[keep] - 1).max() < 0.02
    for other in set(LOG_THRESHOLD) - {measure}:
        assert abs(reference[other][-1] / reference[measure][-1] - 1) > 0.05


def test_zero_pressure_stays_at_rest(tmp_path):
    params = P.load("free-blastocyst", [*COARSE, "loading.pdot=0", "run.t_end=20"])
    result = run(params, shared_dir(tmp_path), progress=False)
    assert result.termination == "end time reached"
    assert all(row["volume_ratio"] == result.history[0]["volume_ratio"] for row in result.history)
    assert all(row["tau1_max"] == 0.0 and row["kinetic_energy"] == 0.0 for row in result.history)


def radial_spread(refine: int) -> float:
    """Relative spread in theta of the radial displacement on the pressure surface."""
    params = P.load("thick-sphere", [*COARSE, f"mesh.refine={refine}", "loading.pdot=0.005",
                                     "numerics.dt_initial=1", "numerics.dt_max=1"])
    sim = Simulation(params)
    while sim.t < 8.0:
        sim.step([8.0])
    assert sim.t == pytest.approx(8.0)
    V2 = fem.functionspace(sim.shell_mesh.mesh, ("Lagrange", 2, (2,)))
    u = fem.Function(V2)
    u.interpolate(sim.state.u_n)
    X = V2.tabulate_dof_coordinates()[:, :2]
    on_surface = np.abs(np.hypot(X[:, 0], X[:, 1]) - 1.0) < 1e-9
    u_rho = (u.x.array.reshape(-1, 2)[on_surface] * X[on_surface]).sum(axis=1)
    comm = sim.shell_mesh.comm
    hi, lo = comm.allreduce(u_rho.max(), MPI.MAX), comm.allreduce(u_rho.min(), MPI.MIN)
    return (hi - lo) / abs(hi + lo) * 2


def test_spherically_symmetric_run_stays_symmetric():
    """The axisymmetric discretisation is not rotation invariant in the meridian plane (the weight 2 pi R),
    so symmetry holds to the discretisation error, which vanishes at second order."""
    coarse, fine = radial_spread(1), radial_spread(2)
    assert coarse < 5e-3
    assert fine < coarse / 3.5


def test_newton_converges_quadratically():
    """Full Newton (numerics.jacobian_lag = 1) with the consistent tangent of the stress update: second order."""
    params = P.load("thick-sphere", [*COARSE, "loading.pdot=0.01", "numerics.newton_rtol=1e-14",
                                     "numerics.newton_atol=1e-13", "numerics.newton_stol=1e-16",
                                     "numerics.jacobian_lag=1"])
    sim = Simulation(params)
    outcome = sim.scheme.solve_step(1.0, 1.0)
    sim.scheme.commit(1.0, 1)
    outcome = sim.scheme.solve_step(2.0, 1.0)
    r = [x for x in outcome.residuals if x > 1e-11]
    assert len(r) >= 3
    orders = [math.log(r[k + 1] / r[k]) / math.log(r[k] / r[k - 1]) for k in range(1, len(r) - 1)]
    assert orders[-1] > 1.8, (r, orders)


@pytest.mark.parametrize("on_axis", [0.0, 1e-3])
def test_the_residual_without_the_lifting_equals_dolfinx_s_lifted_residual(on_axis):
    """The form residual of newton.py (the lifting skipped while the iterate is 0 on the axis) against dolfinx's
    assemble_residual with the lifting b -= A (g - x), at a trial state of a moving shell: the same bit for bit
    whether or not the iterate meets the axis condition (one with u_r != 0 on the axis is lifted)."""
    import dolfinx.fem.petsc

    params = P.load("case1", [*COARSE, "run.t_end=30"])
    sim = Simulation(params)
    for _ in range(3):
        sim.step()
    scheme, s, dt = sim.scheme, sim.state, 0.7
    sim.forms.set_time_step(dt)
    scheme.predict(dt)
    s.u.x.array[:] += 1e-3 * np.sin(np.arange(len(s.u.x.array)))  # off the predictor's line
    for bc in scheme.bcs:
        bc.set(s.u.x.array)
    newton = scheme.newton
    x = newton.x
    x.array[:] = s.u.x.array[: len(x.array)]
    x.array[newton._bc_dofs] = on_axis
    newton.contributions, newton.mass_terms = [], None  # the form's residual alone
    expected, got = newton.b.duplicate(), newton.b.duplicate()
    dolfinx.fem.petsc.assemble_residual(newton.snes, x, expected, s.u, newton._problem.F, newton._problem.J,
                                        scheme.bcs)
    newton.assemble_residual(x, got)
    assert newton._meets_conditions(x) == (on_axis == 0.0)
    assert np.array_equal(got.array, expected.array)
    assert np.all(got.array[newton._bc_dofs] == on_axis)  # the rows of the condition: x - g


@pytest.mark.parametrize("rho", ["0.00914", "0"])
def test_the_medium_and_inertia_terms_as_mass_matrix_times_rates_equal_their_form(rho):
    """M (c v + rho a) and (dw/du) M (schemes/mass_terms.py) against the UFL form int (c v + rho a) . du 2piR dA
    with the rates at the Gauss points, and its derivative, at a trial state of a moving shell (Newmark, and
    backward Euler when rho = 0)."""
    import dolfinx.fem.petsc
    import ufl

    params = P.load("case1", [*COARSE, "medium.c=0.5", f"numerics.rho={rho}", "run.t_end=30"])
    sim = Simulation(params)
    for _ in range(3):
        sim.step()
    scheme, s, forms, dt = sim.scheme, sim.state, sim.forms, 0.7
    forms.set_time_step(dt)
    scheme.predict(dt)
    s.u.x.array[:] += 1e-3 * np.sin(np.arange(len(s.u.x.array)))  # off the predictor's line
    for bc in scheme.bcs:
        bc.set(s.u.x.array)
    v, a = scheme.rates(s.u, s.u_n, s.v_n, s.a_n, forms.dt)
    c, density = params.medium.c, params.numerics.rho
    work = (c * ufl.dot(v, forms.du) + (density * ufl.dot(a, forms.du) if a is not None else 0)) \
        * forms.w * forms.dx_mass
    expected = dolfinx.fem.petsc.assemble_vector(fem.form(work))
    expected.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    dolfinx.fem.petsc.set_bc(expected, scheme.bcs, alpha=0.0)
    terms = scheme.newton.mass_terms
    got = expected.duplicate()
    got.zeroEntries()
    terms.add_residual(got)
    assert np.abs(got.array - expected.array).max() <= 1e-12 * np.abs(expected.array).max()
    J = dolfinx.fem.petsc.assemble_matrix(fem.form(ufl.derivative(work, s.u)), bcs=scheme.bcs, diag=0.0)
    J.assemble()
    A = scheme.newton.matrix
    A.zeroEntries()
    terms.add_jacobian(A)
    A.assemble()
    z = J.createVecRight()
    z.setRandom()
    Jz, Az = J.createVecLeft(), J.createVecLeft()
    J.mult(z, Jz)
    A.mult(z, Az)
    assert np.abs(Az.array - Jz.array).max() <= 1e-12 * np.abs(Jz.array).max()


@pytest.mark.parametrize("mode", ["pressure", "volume"])
def test_a_lagged_jacobian_reaches_the_same_step_and_is_rebuilt_every_lag_th_iteration(mode):
    """Modified Newton (numerics.jacobian_lag = 3) solves the same equations as full Newton: from the same state
    the step's solution agrees to the Newton tolerance, the Jacobian is built at iterations 0, 3, 6, ... only
    (newton.py's Jacobian callback; under loading.mode = "volume", bordered.py's own loop) and factorised as
    often, and the kept Jacobian costs iterations (the chord method converges linearly)."""
    drive = [] if mode == "pressure" else ['loading.mode="volume"', "loading.vdot=0.05", "run.t_end=10"]
    PETSc.Log.begin()
    factorisations = PETSc.Log.Event("MatLUFactorNum").getPerfInfo
    results = {}
    for lag in (1, 3):
        params = P.load("free-blastocyst", [*COARSE, *drive, "numerics.newton_rtol=1e-10",
                                            "numerics.newton_atol=1e-13", f"numerics.jacobian_lag={lag}"])
        sim = Simulation(params)
        newton, builds = sim.scheme.newton, []

        def counted(x, A=None, assemble=newton.assemble_jacobian):  # the solver's own, counted
            builds.append(x)
            return assemble(x, A)
        newton.assemble_jacobian = counted
        before = factorisations()["count"]
        outcome = sim.scheme.solve_step(1.0, 1.0)
        assert outcome.converged, outcome
        assert factorisations()["count"] - before == len(builds)
        results[lag] = sim.state.u.x.array.copy(), outcome.newton_iterations, len(builds)
    (u_full, its_full, builds_full), (u_lag, its_lag, builds_lag) = results[1], results[3]
    assert builds_full == its_full and builds_lag == math.ceil(its_lag / 3), results
    assert its_lag > its_full
    assert np.abs(u_lag - u_full).max() < 1e-8 * np.abs(u_full).max()


def test_a_failed_lagged_solve_is_retried_with_full_newton_from_the_same_predictor():
    """With the Jacobian of the first iterate only (numerics.jacobian_lag = max_newton_iterations = the full-Newton
    iteration count) the chord cannot converge within the limit; the step is then solved again with full Newton
    from the same predictor: the full-Newton solution, both solves' iterations counted, one retry."""
    def first_step(lag, max_its):
        params = P.load("free-blastocyst", [*COARSE, "numerics.newton_rtol=1e-10", "numerics.newton_atol=1e-13",
                                            f"numerics.jacobian_lag={lag}",
                                            f"numerics.max_newton_iterations={max_its}"])
        sim = Simulation(params)
        return sim.scheme.solve_step(1.0, 1.0), sim.state.u.x.array.copy(), sim.scheme.full_newton_retries
    full, u_full, retries_full = first_step(1, 12)
    assert full.converged and retries_full == 0 and full.newton_iterations >= 3
    its = full.newton_iterations
    retried, u_retried, retries = first_step(its, its)
    assert retried.converged and retries == 1
    assert retried.newton_iterations == 2 * its
    assert np.abs(u_retried - u_full).max() <= 1e-12 * np.abs(u_full).max()


def test_newton_stops_on_the_residual_only_once_its_update_is_below_its_share_of_the_error_tolerance():
    """A step of case 1 in contact (t = 24 t_i, dt = 1 t_i), from the same state: with a loose residual drop
    (newton_rtol = 0.5) the solution still agrees with a solve to 1e-12 within newton_update_fraction x
    error_tolerance, because the last update must be that small (newton.py's StoppingRule); without that
    condition (fraction inf) the same rtol stops after fewer iterations, farther from the solution than that."""
    params = P.load("case1", [*COARSE, "run.t_end=30"])
    sim = Simulation(params)
    while sim.t < 24:
        sim.step()
    state, newton, dt = sim.state.snapshot(), sim.scheme.newton, 1.0

    def step(rtol, update_tolerance):
        sim.state.restore(state)
        newton.snes.setTolerances(rtol=rtol, atol=1e-14 if rtol < 1e-6 else params.numerics.newton_atol)
        newton.update_tolerance = update_tolerance
        outcome = sim.scheme.solve_step(sim.t + dt, dt)
        assert outcome.converged, outcome
        return sim.state.u.x.array.copy(), outcome.newton_iterations

    bound = params.numerics.newton_update_fraction * params.numerics.error_tolerance
    exact, _ = step(1e-12, math.inf)
    guarded, its_guarded = step(0.5, bound)
    residual_alone, its_alone = step(0.5, math.inf)
    assert np.abs(guarded - exact).max() <= bound
    assert its_alone < its_guarded and np.abs(residual_alone - exact).max() > bound


@pytest.mark.parametrize("norm", ["max", "rms"])
def test_the_error_indicator_is_the_chosen_norm_of_the_correction_to_the_predictor(norm):
    """The error of a converged step, recomputed here from u and the predictor u_n + dt v_n + dt^2/2 a_n: each
    body's mean z correction removed, then the largest component over the nodes ("max") or the root mean square
    of the nodes' correction vectors ("rms"), over numerics.error_tolerance."""
    params = P.load("case1", [*COARSE, "run.t_end=30", f"numerics.error_norm={norm}"])
    sim = Simulation(params)
    for _ in range(3):
        sim.step()
    s, dt = sim.state, 0.5
    predictor = s.u_n.x.array + dt * s.v_n.x.array + 0.5 * dt**2 * s.a_n.x.array
    outcome = sim.scheme.solve_step(sim.t + dt, dt)
    assert outcome.converged
    correction = (s.u.x.array - predictor).reshape(-1, 2)
    parts = []
    for body in ("blastocyst", "zona"):
        nodes = np.unique(s.V.dofmap.list[s.shell_mesh.cells(body)])
        parts.append(correction[nodes] - [0.0, correction[nodes, 1].mean()])
    parts = np.concatenate(parts)
    expected = np.abs(parts).max() if norm == "max" else np.sqrt((parts**2).sum(axis=1).mean())
    assert outcome.error == pytest.approx(expected / params.numerics.error_tolerance, rel=1e-12)


def test_failed_step_is_cut_and_restores_the_pre_step_state_exactly(tmp_path):
    """A first step of 2 t_i that two Newton iterations cannot bring to a residual drop of 1e-5 fails, leaves the
    committed state as it was, and the run goes on with smaller steps."""
    params = P.load("free-blastocyst", [*COARSE, "numerics.max_newton_iterations=2", "numerics.newton_rtol=1e-5",
                                        "numerics.dt_initial=2.0", "run.t_end=6"])
    sim = Simulation(params)
    before = sim.state.snapshot()
    outcome = sim.scheme.solve_step(2.0, 2.0)
    assert not outcome.converged
    sim.scheme.reject()
    after = sim.state.snapshot()
    assert all(np.array_equal(a, b) for a, b in zip(before, after))
    result = run(params, shared_dir(tmp_path), progress=False)
    assert result.status == "finished" and result.termination == "end time reached"
    assert result.summary["rejected_steps"] >= 1
    assert "DIVERGED_MAX_IT" in result.summary["rejections"]


def test_free_blastocyst_passes_its_pressure_maximum(tmp_path):
    """The viscous shell bulges past the elastic limit-point volume (V/V0 = e for a membrane) and ends at the
    tau_1 limit, as in the publication, with the full results contract written."""
    params = P.load("free-blastocyst", COARSE)
    out = shared_dir(tmp_path)
    result = run(params, out, progress=False)
    assert result.status == "finished" and result.termination == "tau1 limit in blastocyst"
    h = read_history(out / "history.csv")
    assert h["volume_ratio"][-1] > math.e
    assert np.all(np.diff(h["pressure"]) > 0) and np.all(np.diff(h["volume_ratio"]) > 0)
    for name in ("summary.json", "config.toml", "fields.bp"):
        assert (out / name).exists()


@pytest.mark.mpi
def test_parallel_history_equals_serial(tmp_path):
    params = P.load("free-blastocyst", [*COARSE, "run.t_end=12"])
    assert_parallel_equals_serial(params, tmp_path, ("time", "pressure", "volume_ratio", "tau1_max", "kinetic_energy"))


def test_stiffening_reduces_the_escape_volume_of_case_3_as_published_only_in_nominal_strain(tmp_path):
    """Published geometry, coarse (23 x 2): at p = 0.01382 the publication's case 3 (stiffening) has V/V0 = 7.1
    against 12.2 for case 1 (a 42 % reduction). Read as a nominal strain, eps_s = 0.9 makes the blastocyst
    stiffen during the escape and reduces V/V0 by more than a quarter; read as a log strain it stiffens too late
    to matter (less than 3 %)."""
    volume = {}
    for case, measure in (("case1", "nominal"), ("case3", "nominal"), ("case3", "log")):
        params = P.load(case, ["mesh.n_meridian=23", "mesh.n_thickness=2", "run.p_end=0.01382",
                               "run.stop_when_escaped=false", f"blastocyst.strain_measure={measure}"])
        result = run(params, shared_dir(tmp_path) / f"{case}{measure}", progress=False)
        assert result.termination == "end pressure reached"
        volume[case, measure] = result.history[-1]["volume_ratio"]
    assert volume["case3", "nominal"] < 0.75 * volume["case1", "nominal"], volume
    assert volume["case3", "log"] > 0.97 * volume["case1", "nominal"], volume


def test_stepping_a_simulation_alone_lands_on_the_end_pressure():
    """Simulation.step() without the runner, as in docs/usage.md: the prescribed pressure p = pdot t reaches
    run.p_end exactly (the last step is shortened onto t = p_end / pdot), and then stop_reason says so."""
    params = P.load("free-blastocyst", [*COARSE, "run.p_end=0.004"])
    sim = Simulation(params)
    while sim.stop_reason(row := sim.observe()) is None:
        sim.step()
    assert sim.stop_reason(row) == "end pressure reached"
    assert sim.t == pytest.approx(0.004 / params.loading.pdot, rel=1e-12)
    assert row["pressure"] == pytest.approx(0.004, rel=1e-12)
    assert row["volume_ratio"] > 1.0
