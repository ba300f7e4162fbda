"""Gmsh geometry of the two shells in the meridian half-plane (docs/model.md §1).

Polar angle theta from the +z axis (north pole, theta = 0) to the south pole
(theta = 180 deg); r = rho sin(theta), z = rho cos(theta).

* blastocyst: R_i <= rho <= R_s, 0 <= theta <= 180
* zona:       R_s <= rho <= R_o, theta0 <= theta <= 180 (opening around +z)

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

#: Largest arc per Gmsh circle, in meridian elements' worth of angle (arcs must be < 180 deg).
_MAX_ARC_DEG = 90.0


def _chunks(k_start: int, k_end: int, n_meridian: int) -> list[int]:
    """Element indices that split [k_start, k_end] into arcs of at most 90 degrees."""
    per_chunk = max(1, int(_MAX_ARC_DEG * n_meridian / 180.0 + 1e-9))
    pieces = max(1, math.ceil((k_end - k_start) / per_chunk))
    return [k_start + round(i * (k_end - k_start) / pieces) for i in range(pieces + 1)]


def _add_shell(geo, rho_in: float, rho_out: float, k_start: int, k_end: int,
               n_meridian: int, n_thickness: int) -> dict[str, list[int]]:
    """Add one annular sector as transfinite patches; return its curve and surface tags by role."""
    centre = geo.addPoint(0.0, 0.0, 0.0)
    ks = _chunks(k_start, k_end, n_meridian)

    def point(rho: float, k: int) -> int:
        theta = math.pi * k / n_meridian
        return geo.addPoint(rho * math.sin(theta), rho * math.cos(theta), 0.0)

    inner = [point(rho_in, k) for k in ks]
    outer = [point(rho_out, k) for k in ks]
    radial = [geo.addLine(a, b) for a, b in zip(inner, outer)]
    roles: dict[str, list[int]] = {"inner": [], "outer": [], "surfaces": []}
    for j in range(len(ks) - 1):
        arc_in = geo.addCircleArc(inner[j], centre, inner[j + 1])
        arc_out = geo.addCircleArc(outer[j], centre, outer[j + 1])
        loop = geo.addCurveLoop([arc_in, radial[j + 1], -arc_out, -radial[j]])
        surface = geo.addPlaneSurface([loop])
        n_el = ks[j + 1] - ks[j]
        roles["inner"].append(arc_in)
        roles["outer"].append(arc_out)
        roles["surfaces"].append((surface, arc_in, arc_out, n_el))
    roles["first_radial"] = [radial[0]]
    roles["last_radial"] = [radial[-1]]
    roles["radial"] = radial
    roles["centre"] = [centre]
    return roles


def build(gmsh, R_i: float = 1.0, R_s: float = 1.2, R_o: float = 1.4, n_open: int = 24,
          n_meridian: int = 92, n_thickness: int = 5, with_zona: bool = True, n_meridian_zona: int = 0) -> None:
    """Build the geometry and the 9-node quadrilateral mesh in the current Gmsh model.

    ``n_open`` zona meridian elements form the opening (theta0 = n_open * 180 / n_meridian_zona);
    ``n_open = 0`` gives a complete zona.  ``n_meridian_zona`` (0: the same as the blastocyst)
    gives the zona its own meridian count: non-matching interface meshes.
    """
    n_zona = n_meridian_zona or n_meridian
    if not 0 <= n_open < n_zona:
        raise ValueError(f"n_open = {n_open} must be in 0 .. {n_zona - 1}")
    gmsh.model.add("two_shells")
    geo = gmsh.model.geo
    bodies = {"blastocyst": _add_shell(geo, R_i, R_s, 0, n_meridian, n_meridian, n_thickness)}
    if with_zona:
        bodies["zona"] = _add_shell(geo, R_s, R_o, n_open, n_zona, n_zona, n_thickness)
    geo.synchronize()

    mesh = gmsh.model.mesh
    for roles in bodies.values():
        for line in roles["radial"]:
            mesh.setTransfiniteCurve(line, n_thickness + 1)
        for surface, arc_in, arc_out, n_el in roles["surfaces"]:
            mesh.setTransfiniteCurve(arc_in, n_el + 1)
            mesh.setTransfiniteCurve(arc_out, n_el + 1)
            mesh.setTransfiniteSurface(surface)
            mesh.setRecombine(2, surface)

    def group(dim: int, tags: list[int], name: str, table: dict[str, int]) -> None:
        gmsh.model.addPhysicalGroup(dim, tags, table[name], name=name)

    b = bodies["blastocyst"]
    group(2, [s[0] for s in b["surfaces"]], "blastocyst", CELL_TAGS)
    group(1, b["inner"], "pressure", FACET_TAGS)
    group(1, b["outer"], "interface_blastocyst", FACET_TAGS)
    group(1, b["first_radial"] + b["last_radial"], "axis_blastocyst", FACET_TAGS)
    if with_zona:
        z = bodies["zona"]
        group(2, [s[0] for s in z["surfaces"]], "zona", CELL_TAGS)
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
    mesh.generate(2)
    mesh.setOrder(2)


def _main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--R_i", type=float, default=1.0)
    parser.add_argument("--R_s", type=float, default=1.2)
    parser.add_argument("--R_o", type=float, default=1.4)
    parser.add_argument("--theta0", type=float, default=47.0, help="opening half-angle [deg]")
    parser.add_argument("--n_meridian", type=int, default=92)
    parser.add_argument("--n_thickness", type=int, default=5)
    parser.add_argument("--out", default="two_shells.msh")
    parser.add_argument("--gui", action="store_true", help="open the result in the Gmsh GUI")
    args = parser.parse_args()
    import gmsh

    gmsh.initialize()
    n_open = round(args.theta0 / (180.0 / args.n_meridian))
    build(gmsh, args.R_i, args.R_s, args.R_o, n_open, args.n_meridian, args.n_thickness)
    gmsh.write(args.out)
    print(f"wrote {args.out}: opening of {n_open} elements = {n_open * 180.0 / args.n_meridian:.4f} deg")
    if args.gui:
        gmsh.fltk.run()
    gmsh.finalize()


if __name__ == "__main__":
    _main()
