"""The share of the blastocyst beyond the zona's opening (mechanics/opening.py) against closed forms: the cap of a
spherical shell beyond the plane through the zona's free edge."""

import math

import numpy as np
import pytest

from hatching_fenicsx import parameters as P
from hatching_fenicsx.mechanics import mesh as M
from hatching_fenicsx.mechanics import opening
from hatching_fenicsx.mechanics.forms import VirtualWork
from hatching_fenicsx.mechanics.observables import Observables
from hatching_fenicsx.mechanics.state import MechanicsState


def cap_volume(a: float, d: float) -> float:
    """Volume of the part of a ball of radius a beyond a plane at distance d from its centre (closed form)."""
    h = min(max(a - d, 0.0), 2 * a)
    return math.pi * h * h * (3 * a - h) / 3


def shell_share_beyond(R_i: float, R_s: float, d: float) -> float:
    """Share of the volume of the spherical shell R_i..R_s beyond a plane at distance d from its centre."""
    return (cap_volume(R_s, d) - cap_volume(R_i, d)) / (4 * math.pi * (R_s**3 - R_i**3) / 3)


def test_convex_hull_and_outside_of_a_square():
    """The hull of a square's corners and interior points is the square, counter-clockwise; a point is outside
    it only beyond an edge."""
    rng = np.random.default_rng(0)
    corners = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    hull = opening.convex_hull(np.concatenate([rng.uniform(0.1, 0.9, (50, 2)), corners]))
    assert sorted(map(tuple, hull)) == sorted(map(tuple, corners))
    signed_area = 0.5 * np.sum(hull[:, 0] * np.roll(hull[:, 1], -1) - np.roll(hull[:, 0], -1) * hull[:, 1])
    assert signed_area == pytest.approx(1.0)
    assert opening.outside(np.array([[0.5, 0.5], [1.2, 0.5], [0.5, -0.1], [0.999, 0.999]]), hull).tolist() == \
        [False, True, True, False]



@pytest.mark.parametrize("n, grid", [(3, 0), (40, 0), (2000, 0), (400, 4)])
def test_convex_hull_is_strictly_convex_and_holds_every_point(n, grid):
    """By the hull's definition, checked point by point: its vertices are input points, each turn is strictly
    counter-clockwise, and no input point lies beyond an edge; on random points and on a coarse grid (repeated
    and collinear points)."""
    rng = np.random.default_rng(n)
    pts = rng.normal(size=(n, 2)) if not grid else np.round(rng.uniform(0, grid, (n, 2)))
    hull = opening.convex_hull(pts)
    assert {tuple(v) for v in hull} <= {tuple(p) for p in pts}
    a, b = hull, np.roll(hull, -1, axis=0)
    turns = (b[:, 0] - a[:, 0]) * (np.roll(b, -1, axis=0)[:, 1] - a[:, 1]) - \
        (b[:, 1] - a[:, 1]) * (np.roll(b, -1, axis=0)[:, 0] - a[:, 0])
    assert np.all(turns > 0)
    beyond = (b[:, None, 0] - a[:, None, 0]) * (pts[None, :, 1] - a[:, None, 1]) - \
        (b[:, None, 1] - a[:, None, 1]) * (pts[None, :, 0] - a[:, None, 0])
    assert np.all(beyond >= -1e-12)

def test_envelope_of_a_cup_is_closed_by_the_plane_of_its_rim():
    """A zona turned into a cup (a U: walls r = 1 for -1 <= z <= 2 on a hemispherical bottom): its envelope is
    closed by the plane z = 2 of the rim, whatever lies inside the cup; a point beside the cup is outside."""
    s = np.linspace(0, math.pi / 2, 30)
    bottom = np.column_stack([np.sin(s), -1 - np.cos(s)])
    wall = np.column_stack([np.ones(20), np.linspace(-1, 2, 20)])
    hull = opening.envelope(np.concatenate([bottom, wall]))
    inside_cup, above_rim, beside = [0.5, 1.99], [0.5, 2.01], [1.05, 0.0]
    assert opening.outside(np.array([inside_cup, above_rim, beside, [0.0, -1.99]]), hull).tolist() == \
        [False, True, True, False]


@pytest.mark.parametrize("preset, lift", [("case1", 0.0), ("case1", 0.3), ("case6", 0.0), ("case6", 0.2)])
def test_escaped_fraction_is_the_cap_beyond_the_plane_of_the_free_edge(preset, lift):
    """The blastocyst at rest (and lifted rigidly by ``lift`` R_i along z, the zona at rest): its share beyond
    the plane z = R_o cos theta_0 through the zona's free edge is the closed-form cap volume of the shell
    R_i..R_s (6.7 % at rest for 47 deg, none for 21.5 deg), to 0.1 % of its volume on a 46 x 3 mesh."""
    params = P.load(preset, ["mesh.n_meridian=46", "mesh.n_thickness=3"])
    shell_mesh = M.create(params)
    state = MechanicsState(shell_mesh, params)
    observables = Observables(state, VirtualWork(state))
    state.u_n.interpolate(lambda x: np.vstack([0 * x[0], lift + 0 * x[0]]), cells0=shell_mesh.cells("blastocyst"))
    g = params.geometry
    d = g.R_o * math.cos(math.radians(shell_mesh.theta0_deg)) - lift  # the plane's distance from the shell's centre
    assert observables.escaped_fraction() == pytest.approx(shell_share_beyond(g.R_i, g.R_s, d), abs=1e-3)
