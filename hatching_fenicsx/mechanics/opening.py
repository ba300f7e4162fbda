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

Pure NumPy (no DOLFINx): points are (n, 2) arrays of (r, z) [any length unit].
"""

from __future__ import annotations

import numpy as np


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """z-component of (a - o) x (b - o): > 0 when o -> a -> b turns counter-clockwise."""
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0])


def convex_hull(points: np.ndarray) -> np.ndarray:
    """(m, 2) vertices of the convex hull of (n >= 3, 2) points, counter-clockwise (Andrew's monotone chain)."""
    pts = np.unique(np.asarray(points, float), axis=0)  # sorted by x, then y
    if len(pts) < 3:
        raise ValueError(f"a convex hull needs 3 distinct points, got {len(pts)}")

    def chain(ordered):
        out = []
        for p in ordered:
            while len(out) >= 2 and _cross(out[-2], out[-1], p) <= 0:
                out.pop()
            out.append(p)
        return out[:-1]

    return np.array(chain(pts) + chain(pts[::-1]))


def envelope(meridian_points: np.ndarray) -> np.ndarray:
    """The envelope (module docstring) of a body given by (n, 2) points (r >= 0, z) of its meridian section:
    the convex hull of the points and their mirror images across the axis, counter-clockwise."""
    pts = np.asarray(meridian_points, float)
    return convex_hull(np.concatenate([pts, pts * np.array([-1.0, 1.0])]))


def outside(points: np.ndarray, hull: np.ndarray) -> np.ndarray:
    """(n,) True where (n, 2) points lie strictly outside the counter-clockwise convex polygon ``hull``."""
    pts = np.asarray(points, float)[:, None, :]
    return (_cross(hull[None, :, :], np.roll(hull, -1, axis=0)[None, :, :], pts) < 0).any(axis=1)
