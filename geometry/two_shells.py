"""Gmsh geometry of the two shells in the meridian half-plane (docs/model.md §1).

Polar angle theta from the +z axis (north pole, theta = 0) to the south pole
(theta = 180 deg); r = rho sin(theta), z = rho cos(theta).

* blastocyst: R_i <= rho <= R_s, 0 <= theta <= 180
* zona:       R_s <= rho <= R_o, theta0 <= theta <= 180 (opening around +z), its rim's corner on the
  interface sharp or rounded with a radius of its own (``rim_radius``)

The mesh is structured (transfinite, recombined) with 9-node quadrilaterals:
``n_thickness`` elements across each shell, ``n_meridian`` from pole to pole,
the opening being ``n_open`` whole meridian elements.  The two shells are
separate Gmsh surfaces with their own points and curves, so they share no
node on the interface.

Run ``python geometry/two_shells.py --theta0 47 --gui`` to open it in the
Gmsh GUI.  The package imports it as ``hatching_fenicsx.geometry.two_shells``.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

#: Physical tags of the cells (dim 2) and facets (dim 1).
CELL_TAGS = {"blastocyst": 1, "zona": 2}
FACET_TAGS = {
    "pressure": 1,
    "interface_blastocyst": 2,
    "interface_zona": 3,
    "zona_outer": 4,
    "opening_rim": 5,
    "axis_blastocyst": 6,
    "axis_zona": 7,
}

#: Largest arc per Gmsh circle, in degrees (arcs must be < 180 deg).
_MAX_ARC_DEG = 90.0


def _chunks(n_el: int, span_deg: float) -> list[int]:
    """Element indices that split n_el elements spanning span_deg into arcs of at most 90 degrees."""
    per_chunk = max(1, int(_MAX_ARC_DEG * n_el / span_deg + 1e-9))
    pieces = max(1, math.ceil(n_el / per_chunk))
    return [round(i * n_el / pieces) for i in range(pieces + 1)]


class _Patches:
    """Gmsh geo entities of transfinite patches; each curve gets its element count when it is made."""

    def __init__(self, geo):
        self.geo = geo
        self.surfaces: list[tuple[int, list[int]]] = []  #: (surface, its corner points; [] for a 4-curve loop)

    def point(self, x: tuple[float, float]) -> int:
        return self.geo.addPoint(x[0], x[1], 0.0)

    def line(self, a: int, b: int, n_el: int) -> int:
        tag = self.geo.addLine(a, b)
        self.geo.mesh.setTransfiniteCurve(tag, n_el + 1)
        return tag

    def arc(self, a: int, centre: int, b: int, n_el: int) -> int:
        tag = self.geo.addCircleArc(a, centre, b)
        self.geo.mesh.setTransfiniteCurve(tag, n_el + 1)
        return tag

    def patch(self, curves: list[int], corners: list[int] | None = None) -> int:
        """A surface bounded by the signed ``curves`` (counter-clockwise in (r, z), as every patch here), whose
        transfinite ``corners`` must be named when it has more than 4 curves."""
        surface = self.geo.addPlaneSurface([self.geo.addCurveLoop(curves)])
        self.surfaces.append((surface, corners or []))
        return surface


def _polar(rho: float, theta: float) -> tuple[float, float]:
    return rho * math.sin(theta), rho * math.cos(theta)


def _add_shell(b: _Patches, rho_in: float, rho_out: float, thetas: list[float], n_thickness: int,
               start: tuple[int, int, list[int]] | None = None) -> dict[str, list[int]]:
    """Add the annular sector rho_in..rho_out over the polar angles ``thetas`` (its element boundaries,
    radians) as patches of at most 90 degrees; return its curve and surface tags by role.

    ``start``: (inner point, outer point, signed curves from the outer to the inner point) of an existing
    first radial side, used instead of a new straight one (the rounded rim's)."""
    centre = b.point((0.0, 0.0))
    ks = _chunks(len(thetas) - 1, math.degrees(thetas[-1] - thetas[0]))
    first = 0 if start is None else 1  # the index of the first new radial side
    inner = ([] if start is None else [start[0]]) + [b.point(_polar(rho_in, thetas[k])) for k in ks[first:]]
    outer = ([] if start is None else [start[1]]) + [b.point(_polar(rho_out, thetas[k])) for k in ks[first:]]
    radial = {j: b.line(inner[j], outer[j], n_thickness) for j in range(first, len(ks))}
    first_side = [-radial[0]] if start is None else list(start[2])
    roles: dict[str, list[int]] = {"inner": [], "outer": [], "surfaces": []}
    for j in range(len(ks) - 1):
        arc_in = b.arc(inner[j], centre, inner[j + 1], ks[j + 1] - ks[j])
        arc_out = b.arc(outer[j], centre, outer[j + 1], ks[j + 1] - ks[j])
        side = first_side if j == 0 else [-radial[j]]
        corners = [inner[j], inner[j + 1], outer[j + 1], outer[j]] if len(side) > 1 else None
        roles["surfaces"].append(b.patch([arc_in, radial[j + 1], -arc_out] + side, corners))
        roles["inner"].append(arc_in)
        roles["outer"].append(arc_out)
    roles["first_radial"] = [radial[0]] if start is None else []
    roles["last_radial"] = [radial[len(ks) - 1]]
    return roles


def rim_radius_fits(R_s: float, R_o: float, rim_radius: float) -> bool:
    """Whether a rim radius [R_i] lies in 0 .. half the zona's thickness (R_o - R_s) / 2, that bound itself
    accepted however its subtraction rounds."""
    return 0 <= rim_radius <= (R_o - R_s) / 2 * (1 + 1e-12)


def fillet_end(R_s: float, theta0: float, rim_radius: float) -> float:
    """Polar angle theta_c = theta0 + asin(rho_c / (R_s + rho_c)) where the rim's fillet meets the interface
    (radians, as theta0)."""
    return theta0 + math.asin(rim_radius / (R_s + rim_radius))


def rim_corner_elements(R_s: float, R_o: float, n_thickness: int, rim_radius: float) -> int:
    """Elements across the rounded rim's corner block on the unrefined mesh (``n_thickness`` through the
    zona): its radius in such elements, at least 2; a refined mesh multiplies it by its factor."""
    return max(2, round(rim_radius * n_thickness / (R_o - R_s)))


def _add_rounded_zona(b: _Patches, R_s: float, R_o: float, theta0: float, n_zona: int, n_thickness: int,
                      rim_radius: float, n_c: int) -> dict[str, list[int]]:
    """The zona theta0..180 deg whose rim corner on the interface (R_s, theta0) is a circular fillet of
    radius rim_radius, tangent to the interface and to the rim face.

    The fillet's centre C is at radius R_s + rho_c and angle theta_c = theta0 + asin(rho_c / (R_s + rho_c));
    it touches the interface at T1 = (R_s, theta_c) and the rim face at T2, at radius
    sqrt((R_s + rho_c)^2 - rho_c^2).  The corner block C-T1-T2 is three patches around its middle G (a
    rhombus at C and two beside the fillet, whose halves meet at its mid-point M), so every patch corner
    on the smooth fillet is shared by two patches (no 180 deg element angle); the strip between the rim
    face, C and the outer surface is one patch, the rest of the zona the sector theta_c..180 deg.
    ``n_c`` elements span C-T1 and C-T2, 2 ceil(n_c / 2) the fillet."""
    if not rim_radius_fits(R_s, R_o, rim_radius):
        raise ValueError(f"rim_radius = {rim_radius:g} is out of range: 0 to half the zona's thickness, "
                         f"{(R_o - R_s) / 2:g}")
    n_strip = n_thickness - n_c
    if n_strip < 1:
        raise ValueError(f"a rim corner of {n_c} elements needs more than {n_c} zona elements through the thickness")
    theta_c = fillet_end(R_s, theta0, rim_radius)
    if theta_c > math.pi * (1 - 1 / n_zona):
        raise ValueError(f"a fillet of rim_radius = {rim_radius:g} ends at {math.degrees(theta_c):.4g} deg, "
                         "in the zona's last element")
    n_core, n_edge = n_c - n_c // 2, n_c // 2
    d = R_s + rim_radius
    c = np.array(_polar(d, theta_c))
    t1, t2 = np.array(_polar(R_s, theta_c)), np.array(_polar(math.sqrt(d * d - rim_radius**2), theta0))
    bisector = (t1 - c) + (t2 - c)
    m = c + rim_radius * bisector / np.linalg.norm(bisector)
    e1, e2 = c + (t1 - c) * n_core / n_c, c + (t2 - c) * n_core / n_c
    O, C, T1, T2, M, E1, E2, G = (b.point(tuple(x)) for x in ((0.0, 0.0), c, t1, t2, m, e1, e2, e1 + e2 - c))
    top_0, top_c = b.point(_polar(R_o, theta0)), b.point(_polar(R_o, theta_c))
    ce1, e1t1, e1g = b.line(C, E1, n_core), b.line(E1, T1, n_edge), b.line(E1, G, n_core)
    ce2, e2t2, e2g = b.line(C, E2, n_core), b.line(E2, T2, n_edge), b.line(E2, G, n_core)
    gm, fillet_1, fillet_2 = b.line(G, M, n_edge), b.arc(T1, C, M, n_core), b.arc(M, C, T2, n_core)
    rim, top, up = b.line(T2, top_0, n_strip), b.arc(top_0, O, top_c, n_c), b.line(C, top_c, n_strip)
    corner = [b.patch([ce2, e2g, -e1g, -ce1]), b.patch([e1g, gm, -fillet_1, -e1t1]),
              b.patch([e2t2, -fillet_2, -gm, -e2g])]
    strip = b.patch([up, -top, -rim, -e2t2, -ce2], [C, top_c, top_0, T2])
    n_rest = max(1, round((math.pi - theta_c) / (math.pi / n_zona)))
    thetas = [theta_c + (math.pi - theta_c) * k / n_rest for k in range(n_rest + 1)]
    roles = _add_shell(b, R_s, R_o, thetas, n_thickness, start=(T1, top_c, [-up, ce1, e1t1]))
    roles["surfaces"] += corner + [strip]
    roles["inner"] += [fillet_1, fillet_2]
    roles["outer"].append(top)
    roles["first_radial"] = [rim]
    return roles


def build(gmsh, R_i: float = 1.0, R_s: float = 1.2, R_o: float = 1.4, n_open: int = 24,
          n_meridian: int = 92, n_thickness: int = 5, with_zona: bool = True, n_meridian_zona: int = 0,
          rim_radius: float = 0.0, rim_elements: int = 2) -> None:
    """Build the geometry and the 9-node quadrilateral mesh in the current Gmsh model.

    ``n_open`` zona meridian elements form the opening (theta0 = n_open * 180 / n_meridian_zona);
    ``n_open = 0`` gives a complete zona.  ``n_meridian_zona`` (0: the same as the blastocyst)
    gives the zona its own meridian count: non-matching interface meshes.  ``rim_radius`` [R_i] > 0
    rounds the rim's corner on the interface with ``rim_elements`` across its corner block
    (``_add_rounded_zona``, ``rim_corner_elements``); 0 keeps it sharp.
    """
    n_zona = n_meridian_zona or n_meridian
    if not 0 <= n_open < n_zona:
        raise ValueError(f"n_open = {n_open} must be in 0 .. {n_zona - 1}")
    gmsh.model.add("two_shells")
    patches = _Patches(gmsh.model.geo)

    def meridian(k_start: int, k_end: int, n: int) -> list[float]:
        return [math.pi * k / n for k in range(k_start, k_end + 1)]

    bodies = {"blastocyst": _add_shell(patches, R_i, R_s, meridian(0, n_meridian, n_meridian), n_thickness)}
    if with_zona and rim_radius > 0 and n_open > 0:
        bodies["zona"] = _add_rounded_zona(patches, R_s, R_o, math.pi * n_open / n_zona, n_zona, n_thickness,
                                           rim_radius, rim_elements)
    elif with_zona:
        bodies["zona"] = _add_shell(patches, R_s, R_o, meridian(n_open, n_zona, n_zona), n_thickness)
    for surface, corners in patches.surfaces:
        gmsh.model.geo.mesh.setTransfiniteSurface(surface, cornerTags=corners)
        gmsh.model.geo.mesh.setRecombine(2, surface)
    gmsh.model.geo.synchronize()

    def group(dim: int, tags: list[int], name: str, table: dict[str, int]) -> None:
        gmsh.model.addPhysicalGroup(dim, tags, table[name], name=name)

    b = bodies["blastocyst"]
    group(2, b["surfaces"], "blastocyst", CELL_TAGS)
    group(1, b["inner"], "pressure", FACET_TAGS)
    group(1, b["outer"], "interface_blastocyst", FACET_TAGS)
    group(1, b["first_radial"] + b["last_radial"], "axis_blastocyst", FACET_TAGS)
    if with_zona:
        z = bodies["zona"]
        group(2, z["surfaces"], "zona", CELL_TAGS)
        group(1, z["inner"], "interface_zona", FACET_TAGS)
        group(1, z["outer"], "zona_outer", FACET_TAGS)
        if n_open > 0:
            group(1, z["first_radial"], "opening_rim", FACET_TAGS)
            group(1, z["last_radial"], "axis_zona", FACET_TAGS)
        else:
            group(1, z["first_radial"] + z["last_radial"], "axis_zona", FACET_TAGS)

    gmsh.option.setNumber("Mesh.ElementOrder", 2)
    gmsh.option.setNumber("Mesh.SecondOrderIncomplete", 0)  # 9-node quadrilaterals
    gmsh.option.setNumber("Mesh.RecombineAll", 1)
    gmsh.model.mesh.generate(2)
    gmsh.model.mesh.setOrder(2)


def _main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--R_i", type=float, default=1.0)
    parser.add_argument("--R_s", type=float, default=1.2)
    parser.add_argument("--R_o", type=float, default=1.4)
    parser.add_argument("--theta0", type=float, default=47.0, help="opening half-angle [deg]")
    parser.add_argument("--rim_radius", type=float, default=0.0, help="radius of the rim's rounded corner [R_i]")
    parser.add_argument("--n_meridian", type=int, default=92)
    parser.add_argument("--n_thickness", type=int, default=5)
    parser.add_argument("--out", default="two_shells.msh")
    parser.add_argument("--gui", action="store_true", help="open the result in the Gmsh GUI")
    args = parser.parse_args()
    import gmsh

    gmsh.initialize()
    n_open = round(args.theta0 / (180.0 / args.n_meridian))
    try:
        build(gmsh, args.R_i, args.R_s, args.R_o, n_open, args.n_meridian, args.n_thickness,
              rim_radius=args.rim_radius,
              rim_elements=rim_corner_elements(args.R_s, args.R_o, args.n_thickness, args.rim_radius))
    except ValueError as error:
        gmsh.finalize()
        parser.error(str(error))
    gmsh.write(args.out)
    print(f"wrote {args.out}: opening of {n_open} elements = {n_open * 180.0 / args.n_meridian:.4f} deg")
    if args.gui:
        gmsh.fltk.run()
    gmsh.finalize()


if __name__ == "__main__":
    _main()
