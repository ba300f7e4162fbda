"""The zona's opening in the current configuration: which material lies beyond it.

The zona's *envelope* is the convex hull of its current shape.  The body is axisymmetric, so the envelope is
the convex hull of its meridian section mirrored across the axis (r -> -r), revolved.  The top of the envelope
is the disc that spans the opening through the zona's free edge (the circle where the rim face meets the outer
surface, while the rim is the zona's highest point); its sides follow the zona's outer surface and bridge
where that surface is concave.  A point of the blastocyst outside the envelope has passed through the opening:
beyond the plane of the free edge, or beside the zona outside it.

Unlike a sphere fitted to the zona, the envelope follows the zona when it turns into a cup (U-shaped) as the
blastocyst leaves it.  At rest the blastocyst's cap in the opening's chord lies beyond the plane already:
with theta_0 = 47 deg 6.7 % of its volume (the plane z = R_o cos theta_0 = 0.955 R_i cuts the shell
R_i..R_s), with 21.5 deg none (z = 1.30 R_i > R_s).

NumPy and C (no DOLFINx): points are (n, 2) arrays of (r, z) [any length unit].
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import compiled


def convex_hull(points: np.ndarray) -> np.ndarray:
    """(m, 2) vertices of the convex hull of (n >= 3, 2) points, counter-clockwise (Andrew's monotone chain,
    in C: convex_hull.c)."""
    pts = np.asarray(points, float).reshape(-1, 2)
    pts = pts[np.lexsort((pts[:, 1], pts[:, 0]))]  # sorted by x, then y (np.unique(axis=0) is ~10x slower)
    distinct = np.ones(len(pts), bool)
    distinct[1:] = np.any(pts[1:] != pts[:-1], axis=1)
    pts = np.ascontiguousarray(pts[distinct])
    if len(pts) < 3:
        raise ValueError(f"a convex hull needs 3 distinct points, got {len(pts)}")
    module = compiled.load(Path(__file__).with_name("convex_hull.c"))
    hull, work = np.empty(len(pts), np.int64), np.empty(len(pts), np.int64)
    count = module.lib.monotone_chain(len(pts), compiled.pointer(module.ffi, pts),
                                      compiled.pointer(module.ffi, hull, integer=True, writable=True),
                                      compiled.pointer(module.ffi, work, integer=True, writable=True))
    return pts[hull[:count]]


def envelope(meridian_points: np.ndarray) -> np.ndarray:
    """The envelope (module docstring) of a body given by (n, 2) points (r >= 0, z) of its meridian section:
    the convex hull of the points and their mirror images across the axis, counter-clockwise."""
    pts = np.asarray(meridian_points, float)
    return convex_hull(np.concatenate([pts, pts * np.array([-1.0, 1.0])]))


def outside(points: np.ndarray, hull: np.ndarray) -> np.ndarray:
    """(n,) True where (n, 2) points lie strictly outside the counter-clockwise convex polygon ``hull``: seen
    from the mean c of its vertices (inside it), each point lies in the angle of one edge, and is outside when
    beyond that edge's line (a binary search per point, not a test against every edge)."""
    pts = np.asarray(points, float)
    c = hull.mean(axis=0)
    vertex_angle = np.arctan2(hull[:, 1] - c[1], hull[:, 0] - c[0])
    order = np.argsort(vertex_angle)
    vertices, vertex_angle = hull[order], vertex_angle[order]  # still counter-clockwise, from the smallest angle
    k = np.searchsorted(vertex_angle, np.arctan2(pts[:, 1] - c[1], pts[:, 0] - c[0])) - 1  # -1: the closing edge
    a, b = vertices[k], vertices[(k + 1) % len(vertices)]
    return (b[:, 0] - a[:, 0]) * (pts[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (pts[:, 0] - a[:, 0]) < 0
