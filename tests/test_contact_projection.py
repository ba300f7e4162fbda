"""The closest-point projection (no DOLFINx) against closed forms: a circle represented by quadratic facets,
a vertex approached from both sides, a straight surface's free end, the candidate window; the smooth surface's
one normal at a vertex and its projection against brute force on strongly bent facets (docs/model.md §3)."""

import math

import numpy as np
import pytest

from hatching_fenicsx.mechanics.contact.projection import (VERTEX_HYSTERESIS, MasterCurve, closest_points,
                                                           facet_basis)
from hatching_fenicsx.mechanics.contact.smooth import smooth_facets

R = 1.2  #: radius of the master circle (the interface radius R_s) [R_i]


def circle_facets(n: int, span=(0.0, math.pi)) -> tuple[MasterCurve, np.ndarray]:
    """A meridian circle r = R sin(theta), z = R cos(theta) as n quadratic facets through points on the circle,
    ordered by theta (outward normal: radial, sign +1), both ends on the axis (not free); and the vertex angles."""
    theta = np.linspace(*span, n + 1)
    nodes = np.stack([theta[:-1], 0.5 * (theta[:-1] + theta[1:]), theta[1:]], axis=1)
    facets = R * np.stack([np.sin(nodes), np.cos(nodes)], axis=-1)
    return MasterCurve(facets, np.ones(n)), theta


def smooth(curve: MasterCurve, rest: MasterCurve | None = None) -> MasterCurve:
    """The smooth surface (smooth.py) through the points of a chain of quadratic facets, deformed from ``rest``
    (default: the chain itself, undeformed)."""
    rest = curve if rest is None else rest
    S = len(curve.facets)
    nodes = np.stack([np.arange(S), np.arange(1, S + 1), S + 1 + np.arange(S)], axis=1)  # (vertex, vertex, mid)
    points_to_nodes = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])  # xi = 0, 1/2, 1
    master, control, basis = smooth_facets(nodes, rest.facets, np.broadcast_to(points_to_nodes, (S, 3, 3)))
    u = np.zeros((2 * S + 1, 2))
    u[nodes] = np.einsum("jb,sjc->sbc", points_to_nodes, curve.facets - rest.facets)
    control = control + np.einsum("skb,sbc->skc", basis, u[master])
    return MasterCurve(control, curve.sign, curve.free_start, curve.free_end, curve.end_rounding)


def bent_circle(n: int, bend: float) -> MasterCurve:
    """circle_facets(n) with every mid-side point moved radially outward by ``bend`` facet lengths (scallops)."""
    curve, _ = circle_facets(n)
    facets = curve.facets.copy()
    radial = facets[:, 1] / np.linalg.norm(facets[:, 1], axis=1)[:, None]
    facets[:, 1] += (bend * R * math.pi / n) * radial
    return MasterCurve(facets, curve.sign)


def interpolation_error(n: int) -> float:
    """Bound on the distance between the circle and its quadratic interpolant on n facets over pi [R_i]:
    |x - x_h| <= max|x'''| max|xi (xi - 1/2)(xi - 1)| / 3! with |x'''| = R h^3 (h the facets' angle)."""
    h = math.pi / n
    return R * h**3 * (1 / (12 * math.sqrt(3))) / 6


@pytest.mark.parametrize("n", [12, 24])
def test_gap_on_circle_is_the_distance_to_the_circle_within_the_facets_error(n):
    """Points within 0.1 R_i inside and outside the circle: the gap equals |x| - R (the signed distance to the
    circle) within the facets' geometric error, the normal is radial to O(h^2), and the chosen facet is the one
    whose angular range holds the point (away from the vertices)."""
    curve, theta = circle_facets(n)
    rng = np.random.default_rng(11)
    angle = rng.uniform(0.05, math.pi - 0.05, 400)
    radius = R + rng.uniform(-0.1, 0.1, 400)
    x = radius[:, None] * np.stack([np.sin(angle), np.cos(angle)], axis=1)
    cp = closest_points(x, curve)
    err = interpolation_error(n)
    assert np.abs(cp.g - (radius - R)).max() <= err * (1 + 1e-9) + 1e-13
    radial = x / np.linalg.norm(x, axis=1)[:, None]
    assert np.abs(np.einsum("pc,pc->p", cp.n, radial) - 1).max() < (math.pi / n) ** 2
    h = math.pi / n
    inside = np.abs((angle / h) - np.round(angle / h)) > 0.05  # not within 5 % of a facet from a vertex
    assert np.array_equal(cp.seg[inside], np.floor(angle[inside] / h).astype(int))
    assert ((cp.xi >= -VERTEX_HYSTERESIS) & (cp.xi <= 1 + VERTEX_HYSTERESIS)).all()
    np.testing.assert_array_equal(cp.active, radius < R)


@pytest.mark.parametrize("surface", ["quadratic", "smooth"])
def test_gap_error_falls_with_the_third_power_of_the_facet_size(surface):
    """Halving the facets divides the largest gap error by 2^3 or more (interpolation through the points at
    xi = 0, 1/2, 1: O(h^3); on the smooth surface too, whose tangent corrections are O(h^3) on a circle)."""
    rng = np.random.default_rng(5)
    angle = rng.uniform(0.05, math.pi - 0.05, 600)
    radius = R + rng.uniform(-0.05, 0.05, 600)
    x = radius[:, None] * np.stack([np.sin(angle), np.cos(angle)], axis=1)
    make = (lambda n: circle_facets(n)[0]) if surface == "quadratic" else (lambda n: smooth(circle_facets(n)[0]))
    errors = [np.abs(closest_points(x, make(n)).g - (radius - R)).max() for n in (8, 16, 32)]
    assert errors[1] < errors[0] / 8 and errors[2] < errors[1] / 8, errors


def test_smooth_surface_has_one_tangent_at_every_vertex_of_strongly_bent_facets():
    """Mid-side points of a circle's facets moved out by 0.1 facet lengths kink the facets by ~0.75 rad at every
    vertex; on the smooth surface through the same points both facets meet each inner vertex at the same point
    with the same tangent direction (C1), and it passes through every vertex."""
    n = 12
    bent = bent_circle(n, 0.1)
    ends = np.array([1.0, 0.0])  # xi = 1 on facet k, xi = 0 on facet k + 1

    def tangents_at_vertices(curve):
        L, dL, _ = facet_basis(ends, curve.smooth)
        x = np.einsum("ej,sjc->sec", L, curve.facets)
        t = np.einsum("ej,sjc->sec", dL, curve.facets)
        t /= np.linalg.norm(t, axis=-1)[..., None]
        return x[:-1, 0], x[1:, 1], np.arccos(np.clip(np.einsum("sc,sc->s", t[:-1, 0], t[1:, 1]), -1, 1))

    _, _, kink = tangents_at_vertices(bent)
    assert kink.min() > 0.6
    left, right, kink = tangents_at_vertices(smooth(bent, circle_facets(n)[0]))
    np.testing.assert_allclose(left, right, atol=1e-14)
    np.testing.assert_allclose(left, bent.facets[1:, 0], atol=1e-14)
    assert kink.max() < 1e-7


@pytest.mark.parametrize("depth", [-0.01, 0.01])
def test_projection_on_the_smooth_surface_is_the_closest_point_and_continuous_across_vertices(depth):
    """Points swept at 0.01 R_i inside (penetrating) and outside the strongly bent surface of the test above,
    across all its inner vertices: no point of any facet sampled at 2001 points is closer than the closest point
    found (it is the global minimum, not a local one); at a vertex the two facets give one gap and
    one normal; and the normal turns continuously: no step of the sweep turns it by more than 5x the median
    step (on the quadratic facets the steps at the vertices are the kinks, over 50x the median)."""
    n = 12
    bent = bent_circle(n, 0.1)
    sweep = np.linspace(0.3, math.pi - 0.3, 1201)
    x = (R + depth) * np.stack([np.sin(sweep), np.cos(sweep)], axis=1)
    samples = np.linspace(0.0, 1.0, 2001)
    turn = {}
    for name, curve in (("quadratic", bent), ("smooth", smooth(bent, circle_facets(n)[0]))):
        cp = closest_points(x, curve)
        L, _, _ = facet_basis(samples, curve.smooth)
        dense = np.einsum("qj,sjc->sqc", L, curve.facets).reshape(-1, 2)
        brute = np.linalg.norm(x[:, None, :] - dense[None], axis=-1).min(axis=1)
        Lc, _, _ = facet_basis(np.clip(cp.xi, 0, 1), curve.smooth)
        found = np.linalg.norm(x - np.einsum("pj,pjc->pc", Lc, curve.facets[cp.seg]), axis=1)
        if name == "smooth":
            assert np.all(found <= brute + 1e-10), (found - brute).max()  # no sample is closer: the global minimum
            assert np.all((cp.xi >= -1e-9) & (cp.xi <= 1 + 1e-9))
        steps = np.arccos(np.clip(np.einsum("pc,pc->p", cp.n[1:], cp.n[:-1]), -1, 1))
        turn[name] = steps.max() / np.median(steps)
    assert turn["smooth"] < 5 and turn["quadratic"] > 50, turn
    curve = smooth(bent, circle_facets(n)[0])
    for k in range(3, 9):  # a point on each vertex's normal line, projected on either facet alone
        vertex = curve.facets[k, 0]
        _, dL, _ = facet_basis(np.array([0.0]), True)
        tangent = dL[0] @ curve.facets[k]
        point = vertex + depth * np.array([tangent[1], -tangent[0]]) / np.linalg.norm(tangent)
        a = closest_points(point[None], curve, candidates=np.array([[k - 1]]))
        b = closest_points(point[None], curve, candidates=np.array([[k]]))
        assert a.g[0] == pytest.approx(b.g[0], abs=1e-12) and np.abs(a.n - b.n).max() < 1e-9


@pytest.mark.parametrize("depth", [-0.02, 0.02])
def test_vertex_facet_is_unique_from_either_side(depth):
    """A point moving across a vertex (penetrating, or outside) changes facet once, from the facet it comes from
    to the next, whichever side it comes from; re-evaluating with its own facet held never flips it, and both
    facets give the distance to the circle within the facets' error there."""
    n = 12
    curve, theta = circle_facets(n)
    k = n // 2
    err = interpolation_error(n)
    for sweep, first in ((np.linspace(theta[k] - 0.02, theta[k] + 0.02, 81), k - 1),
                         (np.linspace(theta[k] + 0.02, theta[k] - 0.02, 81), k)):
        x = (R + depth) * np.stack([np.sin(sweep), np.cos(sweep)], axis=1)
        held, facets = None, []
        for point in x:
            cp = closest_points(point[None], curve, held=held)
            again = closest_points(point[None], curve, held=cp.seg)
            assert again.seg[0] == cp.seg[0]  # a fixed point: no flip between the two facets
            assert abs(cp.g[0] - depth) <= err * (1 + 1e-9) + 1e-13
            held = cp.seg
            facets.append(int(cp.seg[0]))
        changes = np.flatnonzero(np.diff(facets))
        assert facets[0] == first and facets[-1] == (k if first == k - 1 else k - 1)
        assert len(changes) == 1, facets
    at_vertex = (R + depth) * np.array([[math.sin(theta[k]), math.cos(theta[k])]])
    from_left = closest_points(at_vertex, curve, held=np.array([k - 1]))
    from_right = closest_points(at_vertex, curve, held=np.array([k]))
    assert (from_left.seg[0], from_right.seg[0]) == (k - 1, k)
    assert from_left.g[0] == pytest.approx(from_right.g[0], abs=2 * err)


def straight_surface(n: int, end_rounding: float) -> MasterCurve:
    """The segment 0 <= r <= 1 of z = 0 as n straight facets, body below (normal +z), free at r = 1."""
    r = np.linspace(0.0, 1.0, n + 1)
    nodes = np.stack([r[:-1], 0.5 * (r[:-1] + r[1:]), r[1:]], axis=1)
    facets = np.stack([nodes, np.zeros_like(nodes)], axis=-1)
    return MasterCurve(facets, np.ones(n), free_start=False, free_end=True, end_rounding=end_rounding)


@pytest.mark.parametrize("rho", [1.0, 0.5, 0.0])
def test_spring_fades_beyond_a_free_end_as_a_rounded_corner(rho):
    """Beyond the free end the end facet continues straight: points at (1 + a, -d) have gap -d, xi = 1 + a/l on
    the last facet (l its length) and the end factor phi = (1 - r^2)^2, r = a/(l rho), 0 from r = 1 on (rho = 0:
    phi = 0 as soon as the point is beyond the end)."""
    n, d = 10, 0.01
    length = 1.0 / n
    a = (np.arange(-10, 20) * 0.05 + 0.0123) * length  # on the last facet, then up to a facet beyond its end
    x = np.stack([1.0 + a, -d * np.ones_like(a)], axis=1)
    cp = closest_points(x, straight_surface(n, rho))
    np.testing.assert_allclose(cp.g, -d, atol=1e-14)
    assert (cp.seg == n - 1).all()
    np.testing.assert_allclose(cp.xi, 1 + a / length, atol=1e-12)
    if rho > 0:
        r = np.maximum(a, 0.0) / (length * rho)
        expected = np.where(r < 1, (1 - np.minimum(r, 1) ** 2) ** 2, 0.0)
    else:
        expected = (a <= 0).astype(float)
    np.testing.assert_allclose(cp.phi, expected, atol=1e-12)
    np.testing.assert_array_equal(cp.active, expected > 0)


def test_pairing_that_leaves_its_window_is_reported():
    """A penetrating point over facet 6 searched only in the window of facets 0-4 reports an escape; the same
    point with a window holding facet 6 does not, nor does a point not penetrating within half a facet beyond
    the window (its gap on the continued facet 4 is its distance, xi = 1.2); beyond that half facet (the search
    limit, here over facet 6) its gap is unknown and it is reported whatever its side."""
    curve = straight_surface(10, 1.0)
    x = np.array([[0.65, -0.01]])
    window = np.arange(5)[None, :]
    assert closest_points(x, curve, candidates=window).escaped
    assert not closest_points(x, curve, candidates=window + 3).escaped
    assert closest_points(x, curve, candidates=window + 3).seg[0] == 6
    outside = closest_points(np.array([[0.52, 0.01]]), curve, candidates=window)
    assert not outside.escaped and outside.xi[0] == pytest.approx(1.2) and outside.g[0] == pytest.approx(0.01)
    assert closest_points(x * [1, -1], curve, candidates=window).escaped


@pytest.mark.parametrize("sign", [1, -1])
def test_point_that_moved_on_by_several_facets_is_projected_or_reported(sign):
    """A penetrating point held on facet k (its previous evaluation) that has moved on by 2.5 to 4.5 facets within
    one evaluation (the master convex, sign +1, or concave, -1): searched in a window holding its facet it is
    projected there, with the gap the signed distance to the circle; in a window that ends short of it the
    escape is reported - never the held facet kept with the spring on the wrong facet or dropped."""
    n, k, depth = 24, 10, 0.01
    curve, theta = circle_facets(n)
    curve = MasterCurve(curve.facets, sign * np.ones(n))
    h = math.pi / n
    err = interpolation_error(n)
    for jump in (2.5, 3.0, 3.5, 4.5):
        angle = (k + 0.5 + jump) * h + 1e-3 * h  # just off a vertex at the half-facet jumps
        x = (R - sign * depth) * np.array([[math.sin(angle), math.cos(angle)]])
        held = np.array([k])
        wide = closest_points(x, curve, candidates=np.arange(k - 4, k + 9)[None, :], held=held)
        assert not wide.escaped and wide.seg[0] == math.floor(angle / h)
        assert abs(wide.g[0] + depth) <= err * (1 + 1e-9) + 1e-13
        assert closest_points(x, curve, candidates=np.arange(k - 4, k + 3)[None, :], held=held).escaped


def _fresh_build(monkeypatch, cache_home):
    """Compile closest_point.c anew into ``cache_home`` (bypassing the per-process cache of compiled.load)."""
    from pathlib import Path

    from hatching_fenicsx import compiled
    from hatching_fenicsx.mechanics.contact import projection

    monkeypatch.setenv("XDG_CACHE_HOME", str(cache_home))
    return compiled.load.__wrapped__(Path(projection.__file__).with_name("closest_point.c"))


def test_an_unwritable_cache_folder_is_one_error_naming_it(tmp_path, monkeypatch):
    from hatching_fenicsx.errors import UserError

    (tmp_path / "a-file").write_text("")
    with pytest.raises(UserError, match="cannot write the compiled C parts to .*a-file.*XDG_CACHE_HOME"):
        _fresh_build(monkeypatch, tmp_path / "a-file" / "cache")


def test_a_missing_compiler_is_one_error_and_leaves_no_build_behind(tmp_path, monkeypatch):
    from hatching_fenicsx.errors import UserError

    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    with pytest.raises(UserError, match="cannot compile closest_point.c"):
        _fresh_build(monkeypatch, tmp_path)
    assert list((tmp_path / "hatching_fenicsx").iterdir()) == []


@pytest.mark.parametrize("candidates", [np.array([[0, 1, 12]]), np.array([[-1, 0, 1]]), np.zeros((2, 3), int),
                                        np.zeros((1, 0), int)])
def test_candidate_windows_that_the_compiled_code_would_read_out_of_bounds_are_refused(candidates):
    curve, _ = circle_facets(12)
    with pytest.raises(ValueError, match="candidates"):
        closest_points(np.array([[0.5, 1.0]]), curve, candidates)
