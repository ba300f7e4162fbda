"""Penalty contact between the shells against closed forms, Newton convergence and MPI (docs/model.md sections 3, 7)."""

import numpy as np
import pytest
from conftest import assert_parallel_equals_serial, shared_dir

from hatching_fenicsx import parameters as P
from hatching_fenicsx.mechanics.closed_forms import (compressible_hencky_sphere_pressure, hencky_sphere_pressure,
                                           interface_overlap)
from hatching_fenicsx.mechanics.element_quality import zigzag
from hatching_fenicsx.simulation.runner import run
from hatching_fenicsx.simulation.simulation import Simulation

RADII, MODULI = [1.0, 1.2, 1.4], [1.0, 4.286]
COARSE = ["mesh.n_meridian=16", "mesh.n_thickness=2"]


def closed_run(tmp_path, penalty: float, volume_end: float = 1.5, area: str = "current"):
    params = P.load("closed", [*COARSE, f"contact.penalty={penalty}", f"run.volume_end={volume_end}",
                               f"contact.area={area}"])
    result = run(params, shared_dir(tmp_path) / f"k{penalty}{area}", progress=False)
    assert result.status == "finished" and result.termination == "end volume reached"
    rows = [r for r in result.history if r["volume_ratio"] > 1.05]
    return params, rows[::10] + rows[-1:]


@pytest.mark.parametrize("area", ["current", "reference"])
def test_closed_zona_matches_sphere_with_penalty_springs(tmp_path, area):
    """Complete zona, elastic, K/delta_n = 3: the pressure and the overlap follow the compressible Hencky shells
    joined by the same springs (spherical symmetry: the frictionless interface carries the radial stress), with
    the springs on the current or the reference area (at V/V0 = 1.5 the two differ by 3 % in p, 9 % in overlap)."""
    params, rows = closed_run(tmp_path, 3.0, area=area)
    nu = [params.blastocyst.nu, params.zona.nu]
    assert rows[-1]["volume_ratio"] >= 1.5
    for row in rows:
        V = row["volume_ratio"]
        p_ref = compressible_hencky_sphere_pressure(V, RADII, MODULI, nu, penalty=3.0, spring_area=area)
        assert row["pressure"] == pytest.approx(p_ref, rel=0.01)
        assert row["max_penetration"] == pytest.approx(interface_overlap(V, RADII, MODULI, nu, 3.0, area), rel=0.05)
        assert row["contact_fraction"] == 1.0 and row["zona_contact_fraction"] == 1.0


def assembled_spring_jacobian(sim):
    """The springs' Jacobian alone at the current u (candidates fixed there), in the Newton solver's matrix."""
    itf = sim.interface
    itf.begin_step()
    sim.scheme.newton.couple(itf.coupled_node_pairs())
    A = sim.scheme.newton.matrix
    A.zeroEntries()
    itf.add_jacobian(A, sim.scheme.bcs)
    A.assemble()
    return A


@pytest.mark.parametrize("area, facet", [("current", "quadratic"), ("reference", "quadratic"), ("current", "segment"),
                                         ("current", "smooth"), ("reference", "smooth")])
def test_contact_jacobian_matches_finite_differences(area, facet):
    """The assembled spring Jacobian against central differences of the spring residual, at a state with the
    blastocyst pushed unevenly into the zona and every node perturbed (coupling, sliding and area terms)."""
    params = P.load("case1", ["mesh.n_meridian=24", "mesh.n_thickness=2", "numerics.element=Q",
                              f"contact.area={area}", f"contact.facet={facet}"])
    sim = Simulation(params)
    itf, state, bcs = sim.interface, sim.state, sim.scheme.bcs
    X = state.V.tabulate_dof_coordinates()[:, :2]
    rho, theta = np.hypot(X[:, 0], X[:, 1]), np.arctan2(X[:, 0], X[:, 1])
    rng = np.random.default_rng(3)
    u = state.u.x.array.reshape(-1, 2)
    blastocyst = rho < 1.2 + 1e-9
    u[blastocyst] = 0.15 * (X / rho[:, None])[blastocyst] * (1 + 0.3 * np.cos(3 * theta[blastocyst]))[:, None]
    u[~blastocyst] = 0.05 * X[~blastocyst] * [1.0, 0.7]
    u += 0.01 * rng.standard_normal(u.shape)
    A = assembled_spring_jacobian(sim)

    def residual():
        b = A.createVecLeft()
        b.set(0.0)
        itf.add_residual(b, bcs)
        return b.getArray().copy()

    assert itf.observables()["max_penetration"] > 0.01
    du = rng.standard_normal(state.u.x.array.shape) * itf.free_dofs(bcs)[: state.u.x.array.size]
    x0 = state.u.x.array.copy()
    v, Adu = A.createVecs()
    v.setArray(du)
    A.mult(v, Adu)
    h = 1e-6
    state.u.x.array[:] = x0 + h * du
    plus = residual()
    state.u.x.array[:] = x0 - h * du
    minus = residual()
    fd = (plus - minus) / (2 * h)
    assert np.linalg.norm(fd - Adu.getArray()) < 1e-7 * np.linalg.norm(fd)


def test_stiff_penalty_approaches_bonded_hencky_integral(tmp_path):
    penetration = {}
    for penalty in (30.0, 300.0):
        _, rows = closed_run(tmp_path, penalty)
        penetration[penalty] = rows[-1]["max_penetration"] / rows[-1]["pressure"]
        if penalty == 300.0:
            for row in rows:
                assert row["pressure"] == pytest.approx(hencky_sphere_pressure(row["volume_ratio"], RADII, MODULI),
                                                        rel=0.01)
    assert penetration[300.0] < penetration[30.0] / 8  # overlap ~ 1/(K/delta_n)


def test_newton_stays_quadratic_while_sliding_and_coupling_matters(tmp_path):
    """One step of 0.5 t_i of case 1 (coarse) from t = 12 t_i, while the blastocyst slides along the zona and
    bulges through the opening, from the same state with and without the Jacobian blocks that couple the
    shells: with them the Jacobian is the derivative of the residual (central differences, error ~ eps^2) and
    Newton converges superlinearly (each contraction factor r_{k+1}/r_k at least 10x below the one before);
    without them Newton is linear and slower.  The step is fixed, not the controller's: from a step of
    1.02 t_i the contraction factors were 1.2e-3, 1.5e-3, 7e-6 and from 0.75 t_i 1.1e-3, 3.9e-4, then
    quadratic (first iterates outside the quadratic regime; no point changed facet or contact state).
    Full Newton (numerics.jacobian_lag = 1): the Jacobian of every iterate is the one checked."""
    params = P.load("case1", ["mesh.n_meridian=24", "mesh.n_thickness=2", "run.t_end=12", "numerics.jacobian_lag=1"])
    sim = Simulation(params)
    history = run(params, shared_dir(tmp_path), progress=False, sim=sim).history
    t, dt = history[-1]["time"], 0.5
    assert 0.0 < sim.interface.observables()["contact_fraction"] < 1.0  # part of the blastocyst is in the opening
    start = sim.state.snapshot()
    sim.scheme.newton.snes.setTolerances(rtol=1e-14, atol=1e-12, stol=0.0, max_it=40)
    full = sim.scheme.solve_step(t + dt, dt)
    assert full.converged
    r = [x for x in full.residuals if x > 1e-11]  # above the roundoff floor (~1e-12 here)
    contraction = [b / a for a, b in zip(r, r[1:])]
    assert len(contraction) >= 2 and all(c1 < 0.1 * c0 for c0, c1 in zip(contraction, contraction[1:])), r
    errors = [_jacobian_difference_error(sim.scheme.newton, eps) for eps in (1e-5, 1e-6)]
    assert errors[1] < errors[0] / 50 and errors[1] < 1e-6, errors
    sim.state.restore(start)
    sim.interface.coupling = False
    uncoupled = sim.scheme.solve_step(t + dt, dt)
    assert uncoupled.newton_iterations > full.newton_iterations + 2, (full.residuals, uncoupled.residuals)


def _jacobian_difference_error(newton, eps):
    """|J d - (R(u + eps d) - R(u - eps d)) / (2 eps)| / |J d| at the solver's u, d random and zero at the
    Dirichlet dofs (all ranks); leaves u at the last perturbed state."""
    x = newton.x.duplicate()
    newton.u.x.petsc_vec.copy(x)
    d = x.duplicate()
    values = np.random.default_rng(3 + d.comm.rank).standard_normal(d.getLocalSize())
    for bc in newton.bcs:
        dofs = bc.dof_indices()[0]
        values[dofs[dofs < len(values)]] = 0.0
    d.setArray(values)
    J_d = x.duplicate()
    newton.assemble_jacobian(x).mult(d, J_d)
    residuals = []
    for sign in (1.0, -1.0):
        y, b = x.copy(), x.duplicate()
        y.axpy(sign * eps, d)
        newton.assemble_residual(y, b)
        residuals.append(b)
    difference = residuals[0] - residuals[1]
    difference.scale(1.0 / (2 * eps))
    difference.axpy(-1.0, J_d)
    return difference.norm() / J_d.norm()


@pytest.mark.parametrize("facet", ["quadratic", "smooth"])
def test_closest_point_on_distorted_facets_matches_brute_force(facet):
    """The closest-point search against an independent one: the zona's interface facets bent strongly
    (mid-side nodes moved by 0.03 R_i on facets 0.16 R_i long), blastocyst points pushed up to 0.06 R_i
    into and away from the zona; the distance to the chosen facet must equal the minimum over all facets
    sampled at 20001 points each (wherever that minimum lies inside the surface, not at the rim corner)."""
    params = P.load("case1", ["mesh.n_meridian=24", "mesh.n_thickness=2", f"contact.facet={facet}"])
    sim = Simulation(params)
    itf = sim.interface
    zona, blastocyst = itf.surfaces["zona"], itf.surfaces["blastocyst"]
    rng = np.random.default_rng(7)
    u = sim.state.u.x.array.reshape(-1, 2)  # serial: local node = global node
    mid = np.unique(zona.seg_nodes[:, 2])
    u[mid] = rng.uniform(-0.03, 0.03, (len(mid), 2))
    b_nodes = blastocyst.seg_nodes[:, [0, 2, 1]].ravel()  # the nodes at xi = 0, 1/2, 1 of each facet
    X = blastocyst.seg_X.reshape(-1, 2)
    u[b_nodes] = X / np.linalg.norm(X, axis=1)[:, None] * rng.uniform(-0.06, 0.06, (len(b_nodes), 1))
    u_nodes = itf.interface_displacements()
    _, _, cp = itf.evaluate("blastocyst", "zona", u_nodes)

    x_s = blastocyst.points_X + np.einsum("pa,pac->pc", blastocyst.point_basis, u_nodes[blastocyst.point_rows])
    y = zona.master_X + np.einsum("sjb,sbc->sjc", zona.master_basis, u_nodes[zona.master_rows])

    def basis(t):  # quadratic on the nodes 0, 1/2, 1 (written out here, independently of contact.py); smooth
        if facet == "smooth":  # its quadratic part and the corrections xi (1 - xi)^2 (1 - 5 xi / 2), -c0(1 - xi)
            s = 1 - t
            return np.stack([2 * (t - 0.5) * (t - 1), -4 * t * (t - 1), 2 * t * (t - 0.5),
                             t * s**2 * (1 - 2.5 * t), -s * t**2 * (1 - 2.5 * s)], axis=1)
        return np.stack([2 * (t - 0.5) * (t - 1), -4 * t * (t - 1), 2 * t * (t - 0.5)], axis=1)

    curves = np.einsum("qj,sjc->sqc", basis(np.linspace(0.0, 1.0, 20001)), y).reshape(-1, 2)
    d = np.linalg.norm(x_s[:, None, :] - curves[None], axis=-1)
    nearest = d.argmin(axis=1)
    brute = d.min(axis=1)
    at_rim_corner = nearest < 50  # the nearest sample is the free end of facet 0
    chosen = y[cp.seg]
    found = np.linalg.norm(x_s - np.einsum("pj,pjc->pc", basis(np.clip(cp.xi, 0, 1)), chosen), axis=1)
    inside = ~at_rim_corner & (brute < 0.2)
    assert inside.sum() > 40
    np.testing.assert_allclose(found[inside], brute[inside], atol=1e-7)


@pytest.mark.parametrize("end_facet", ["vertices", "quadratic"])
def test_continuation_beyond_the_free_end_ignores_the_end_facets_mid_node_only_when_moved_by_its_vertices(
        end_facet):
    """Beyond the zona's free end (the rim corner) a spring's gap is measured to the end facet's tangent line.
    On the default end facet, moved by its two vertices only, moving its mid-side node by 0.02 R_i changes no
    gap there; on a quadratic end facet the end tangent x'(0) = 4 y1 - 3 y0 - y2 turns with the mid-side
    node, and the gap of a point at xi < 0 beyond the end changes by about 4 |xi| |delta y1|
    (docs/model.md §8.5: the crushed rim corner of case 6)."""
    params = P.load("case1", ["mesh.n_meridian=24", "mesh.n_thickness=2", f"contact.end_facet={end_facet}"])
    itf = Simulation(params).interface
    zona, u = itf.surfaces["zona"], itf.state.u.x.array.reshape(-1, 2)  # serial: local node = global node
    assert zona.free_start and not zona.free_end  # facet 0 ends at the rim corner, the last one on the axis
    _, _, rest = itf.evaluate("blastocyst", "zona", itf.interface_displacements())
    beyond = (rest.seg == 0) & (rest.xi < 0) & (rest.phi > 0)
    assert beyond.sum() >= 2
    mid = zona.seg_nodes[0, 2]
    u[mid] = 0.02 * zona.seg_X[0, 1] / np.linalg.norm(zona.seg_X[0, 1])  # the mid-side node moved outward
    _, _, moved = itf.evaluate("blastocyst", "zona", itf.interface_displacements())
    change = np.abs(moved.g[beyond] - rest.g[beyond])
    if end_facet == "vertices":
        assert change.max() < 1e-12
    else:
        lever = 4 * -rest.xi[beyond] * 0.02
        assert np.all(change > 0.3 * lever), (change, lever)


@pytest.mark.parametrize("refine, end_facet, lever", [(1, "vertices", 1.0), (2, "unrefined", 1.0),
                                                       (2, "vertices", 2.0)])
def test_the_unrefined_end_facet_keeps_the_rim_corners_lever_on_every_level(refine, end_facet, lever):
    """Beyond the rim corner a spring's gap is measured to the end facet's tangent line, a rigid lever on the
    facet's two vertices: moving the inner vertex by delta (normal to the surface) turns the line by
    delta / L_end and changes the gap at a distance s beyond the corner by delta s / L_end.  With the end
    facet of the unrefined mesh (``contact.end_facet = "unrefined"``) L_end is the published mesh's end facet
    on every level, measured here on the refine-1 mesh; with ``"vertices"`` at refine 2 it is half of it, so
    the corner's lever doubles with each refinement (case 6's rim corner at refine 2, docs/model.md §8.5)."""
    coarse = ["mesh.n_meridian=24", "mesh.n_thickness=2"]
    reference = Simulation(P.load("case1", coarse)).interface.surfaces["zona"]
    L_end = np.linalg.norm(reference.seg_X[0, 2] - reference.seg_X[0, 0])  # the refine-1 end facet's chord
    itf = Simulation(P.load("case1", [*coarse, f"mesh.refine={refine}", f"contact.end_facet={end_facet}"])).interface
    zona, u = itf.surfaces["zona"], itf.state.u.x.array.reshape(-1, 2)  # serial: local node = global node
    assert zona.free_start
    _, _, rest = itf.evaluate("blastocyst", "zona", itf.interface_displacements())
    beyond = (rest.seg == 0) & (rest.xi < 0) & (rest.phi > 0)
    assert beyond.sum() >= 2
    delta, inner = 1e-6, zona.seg_X[0, 2]
    u[zona.seg_nodes[0, 1]] = delta * inner / np.linalg.norm(inner)  # the end facet's inner vertex, outward
    _, _, moved = itf.evaluate("blastocyst", "zona", itf.interface_displacements())
    s = -rest.xi[beyond] * np.linalg.norm(rest.tau[beyond], axis=1)  # distance beyond the corner [R_i]
    per_length = np.abs(moved.g[beyond] - rest.g[beyond]) / (delta * s)  # 1 / L_end of the lever
    assert per_length * L_end == pytest.approx(np.full(beyond.sum(), lever), rel=0.05)


def _kinks_deg(zona) -> np.ndarray:
    """Angles between the rest tangents of consecutive facets of a surface where they meet [deg]."""
    X = zona.seg_X
    end = X[:-1, 0] - 4 * X[:-1, 1] + 3 * X[:-1, 2]  # dX/dxi of the quadratic facet at xi = 1
    start = -3 * X[1:, 0] + 4 * X[1:, 1] - X[1:, 2]  # and at xi = 0 of the next
    cos = np.sum(end * start, axis=1) / (np.linalg.norm(end, axis=1) * np.linalg.norm(start, axis=1))
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


@pytest.mark.parametrize("rim", [False, True])
def test_a_rounded_rim_is_one_smooth_master_surface_from_its_free_end(rim):
    """geometry.rim_radius > 0: the zona's contact surface is one chain of facets (each facet's last vertex
    the next one's first) that turns over the fillet without a kink (the quadratic facets' tangents meet to
    within the Q2 error of a 45 deg arc), from its free end on the rim face (T2, or the outer rim corner
    with the rim face, contact.rim) to the axis; with a sharp rim and the rim face the corner is a 90 deg
    kink."""
    coarse = ["mesh.n_meridian=24", "mesh.n_thickness=3", f"contact.rim={str(rim).lower()}"]
    params = P.load("case1", [*coarse, "geometry.rim_radius=0.06"])
    zona = Simulation(params).interface.surfaces["zona"]
    assert zona.free_start and not zona.free_end
    assert np.array_equal(zona.seg_nodes[:-1, 1], zona.seg_nodes[1:, 0])
    assert _kinks_deg(zona).max() < 3.0
    g, theta0 = params.geometry, np.radians(P.meshed_theta0(params))
    first = zona.seg_X[0, 0]
    assert np.arctan2(first[0], first[1]) == pytest.approx(theta0, abs=1e-9)  # on the rim face
    d = g.R_s + g.rim_radius
    assert np.linalg.norm(first) == pytest.approx(g.R_o if rim else np.sqrt(d * d - g.rim_radius ** 2), rel=1e-9)
    if rim:
        sharp = Simulation(P.load("case1", coarse)).interface.surfaces["zona"]
        assert _kinks_deg(sharp).max() == pytest.approx(90.0, abs=1.0)


def test_zigzag_is_zero_on_smooth_curves_and_corners_and_its_closed_form_on_bowed_edges():
    """element_quality.zigzag: 0 on a finely sampled circle, at a lone 90 deg corner and at the inflection of
    an S of two arcs; 2 atan(d / c) where every second node stands d off a straight line of node spacing c; 0
    on the rest of a line of which only a stretch zigzags."""
    phi = np.linspace(0.0, 0.4 * np.pi, 41)
    assert zigzag(np.column_stack([1.2 * np.sin(phi), 1.2 * np.cos(phi)])).max() < 1e-9
    corner = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [2.0, 1.0], [2.0, 2.0]])
    assert zigzag(corner).max() == 0.0
    arc = np.column_stack([np.sin(phi[:11]), 1 - np.cos(phi[:11])])
    s_curve = np.vstack([arc, 2 * arc[-1] - arc[-2::-1]])  # the arc, then its point reflection: an inflection
    assert zigzag(s_curve).max() < 1e-9
    c, d = 0.01, 0.002
    x = c * np.arange(21)
    y = np.where(np.arange(21) % 2 == 1, d, 0.0) * ((x > 0.05) & (x < 0.15))
    z = zigzag(np.column_stack([x, y]))
    assert z.max() == pytest.approx(np.degrees(2 * np.arctan(d / c)), rel=1e-12)
    assert np.all(z[:3] == 0.0) and np.all(z[-3:] == 0.0)


def test_the_surfaces_have_no_zigzag_at_rest_and_the_history_reports_it(tmp_path):
    """At rest both interfaces are arcs of uniformly spaced nodes (vertices and mid-side nodes): zigzag 0 to
    roundoff (the rounded rim's fillet included); a short run's history carries both columns."""
    coarse = ["mesh.n_meridian=24", "mesh.n_thickness=3", "geometry.rim_radius=0.06"]
    sim = Simulation(P.load("case1", coarse))
    u = sim.interface.interface_displacements()
    for surface in sim.interface.surfaces.values():
        assert zigzag(surface.current_polyline(u)).max() < 1e-6
    result = run(P.load("case1", [*coarse, "run.max_steps=3"]), tmp_path, progress=False)
    row = result.history[-1]
    assert 0.0 <= row["surface_zigzag_blastocyst"] < 5.0 and 0.0 <= row["surface_zigzag_zona"] < 5.0


def test_large_sliding_keeps_contact_without_penetration_spikes(tmp_path):
    """Case 1 (32x2) to V/V0 = 2.5: blastocyst points stay in contact while their closest zona facet moves on
    by five facets or more; the contact force never vanishes and the largest spring compression phi |g|
    stays below 4 p/(K/delta_n) (the spring pressure is a few times the cavity pressure at the rim corner;
    a point snagging on a vertex would spike far above)."""
    params = P.load("case1", ["mesh.n_meridian=32", "mesh.n_thickness=2", "run.volume_end=2.5"])
    sim = Simulation(params)
    facets, in_contact, penetration_ratio, force = [], [], [], []

    def on_step(sim, row):
        _, _, cp = sim.interface.evaluate("blastocyst", "zona", sim.interface.interface_displacements())
        facets.append(cp.seg)
        in_contact.append(cp.active)
        penetration_ratio.append(row["max_penetration"] * params.contact.penalty / row["pressure"])
        force.append(row["contact_force"])

    run(params, shared_dir(tmp_path), progress=False, sim=sim, on_step=on_step)
    always = np.all(in_contact, axis=0)
    travel = np.abs(np.array(facets) - facets[0]).max(axis=0)
    assert (travel[always] >= 5).sum() >= 5, travel[always]
    assert min(force) > 0
    assert max(penetration_ratio) < 4.0


def patch_run(tmp_path, refine: int, two_pass: bool, facet: str = "smooth", blastocyst_facets: int = 23):
    """Closed zona on non-matching interface meshes (23 blastocyst / 17 zona facets per half circle, both odd so
    that no point sits on a vertex of the other surface by symmetry; 24 / 17: blastocyst points on zona
    vertices), pressed together by the cavity pressure: the largest |p / p_exact - 1| of each pass's points."""
    params = P.load("closed", [f"mesh.n_meridian={blastocyst_facets}", "mesh.n_meridian_zona=17",
                               "mesh.n_thickness=2", f"mesh.refine={refine}", "run.volume_end=1.5",
                               f"contact.two_pass={str(two_pass).lower()}", f"contact.facet={facet}"])
    sim = Simulation(params)
    result = run(params, shared_dir(tmp_path) / f"patch{refine}{two_pass}{facet}{blastocyst_facets}",
                 progress=False, sim=sim)
    assert result.termination == "end volume reached"
    V = result.history[-1]["volume_ratio"]
    p_exact = 3.0 * interface_overlap(V, RADII, MODULI, [params.blastocyst.nu, params.zona.nu], 3.0,
                                      two_pass=two_pass)
    return {body: np.abs(pc / p_exact - 1).max() for body, (_, pc) in sim.interface.contact_pressures().items()}


def test_patch_non_matching_two_pass_transmits_uniform_pressure(tmp_path):
    """Every slave point of both passes carries the spherical interface pressure within 2 % (46/34 facets);
    the deviation is a discretisation error: it falls on refinement; and the smooth surface (the default) is
    at least as accurate as the quadratic facets (23/17)."""
    coarse, fine = patch_run(tmp_path, 1, True), patch_run(tmp_path, 2, True)
    assert max(fine.values()) < 0.02, fine
    assert max(fine.values()) < max(coarse.values()) / 1.5, (coarse, fine)
    quadratic = patch_run(tmp_path, 1, True, facet="quadratic")
    assert max(coarse.values()) <= max(quadratic.values()), (coarse, quadratic)


def test_patch_with_points_on_the_vertices_of_the_other_surface(tmp_path):
    """24 / 17 facets: by symmetry blastocyst points sit exactly on zona vertices, where quadratic facets kink
    (that run stalls near V/V0 = 1.3); on the smooth surface it reaches V/V0 = 1.5 with every point within 2 %."""
    deviation = patch_run(tmp_path, 1, True, blastocyst_facets=24)
    assert max(deviation.values()) < 0.02, deviation


def test_patch_non_matching_one_pass(tmp_path):
    deviation = patch_run(tmp_path, 1, False)
    assert set(deviation) == {"blastocyst"} and deviation["blastocyst"] < 0.01, deviation


@pytest.mark.mpi
def test_contact_history_parallel_equals_serial(tmp_path):
    params = P.load("closed", [*COARSE, "run.volume_end=1.1"])
    assert_parallel_equals_serial(params, tmp_path, ("time", "volume_ratio", "max_penetration", "contact_force", "tau1_max"))


@pytest.mark.parametrize("area", ["reference", "current"])
def test_stiffness_row_sums_bound_the_assembled_spring_jacobian(area):
    """The explicit scheme's stable step counts the springs through ``stiffness_row_sums``: against the assembled
    spring Jacobian (closed zona, the blastocyst pushed 1e-4 R_i into it) it is a bound of every row's sum |K_ij|
    over the free columns, and not more than twice the largest one (the stable step cut by at most sqrt 2)."""
    params = P.load("closed", ["mesh.n_meridian=16", "mesh.n_thickness=2", "numerics.element=Q", f"contact.area={area}"])
    sim = Simulation(params)
    itf, state, bcs = sim.interface, sim.state, sim.scheme.bcs
    X = state.V.tabulate_dof_coordinates()[:, :2]
    rho = np.hypot(X[:, 0], X[:, 1])
    u = state.u.x.array.reshape(-1, 2)  # serial: local node = global node
    blastocyst = rho < 1.2 - 1e-9  # its interior, and its interface nodes (the zona's lie at the same places)
    blastocyst[np.unique(itf.surfaces["blastocyst"].seg_nodes)] = True
    u[blastocyst] = 1e-4 * (X / rho[:, None])[blastocyst]
    A = assembled_spring_jacobian(sim)
    assert itf.observables()["contact_fraction"] > 0.9
    free, start = itf.free_dofs(bcs), A.getOwnershipRange()[0]
    rows = [A.getRow(start + i) for i in range(2 * state.V.dofmap.index_map.size_local)]
    assembled = np.array([np.abs(values[free[cols]]).sum() for cols, values in rows])
    bound = itf.stiffness_row_sums(bcs)
    touched = assembled > 0
    assert touched.sum() > 10
    assert (assembled[touched] <= bound[touched] * (1 + 1e-12)).all()
    assert bound.max() <= 2 * assembled.max()


def test_the_candidates_hold_every_acting_spring_and_leave_out_the_points_beyond_the_fading():
    """At a step's start the candidate points (begin_step) against every point projected onto every facet: each
    point whose spring acts (penetrating, not beyond the fading past the zona's free end) is a candidate, and no
    candidate is one beyond the fading farther than SEARCH_RADIUS from the surface - which exist once part of
    the blastocyst has come out of the opening (case 1 at V/V0 = 3)."""
    from hatching_fenicsx.mechanics.contact.interface import SEARCH_RADIUS

    sim = Simulation(P.load("case1", ["mesh.n_meridian=46", "mesh.n_thickness=3"]))
    while sim.observables.volume_ratio() < 3.0:
        sim.step()
    sim.scheme.predict(0.2)
    itf = sim.interface
    itf.begin_step()
    u_nodes = itf.interface_displacements()
    beyond_seen = 0
    for slave, master, _ in itf.passes:
        idx, _ = itf.candidates[(slave, master)]
        _, _, every = itf.evaluate(slave, master, u_nodes)
        candidate = np.isin(np.arange(len(every.g)), idx)
        assert every.active.any() and candidate[every.active].all()
        beyond = (every.phi == 0) & (every.g < 0) & (every.dist >= SEARCH_RADIUS)
        assert not candidate[beyond].any()
        beyond_seen += int(beyond.sum())
    assert beyond_seen > 0
