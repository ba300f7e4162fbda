"""The two-shell mesh against the closed-form reference geometry (docs/model.md section 1)."""

import json
import math

import numpy as np
import pytest
from mpi4py import MPI

import dolfinx.fem as fem
import ufl

from hatching_fenicsx import cli
from hatching_fenicsx.mechanics import mesh as M
from hatching_fenicsx import parameters as P


def integrate(shell_mesh, integrand, measure):
    value = fem.assemble_scalar(fem.form(integrand * measure))
    return shell_mesh.comm.allreduce(value, MPI.SUM)


def exact_geometry(p: P.Parameters) -> dict:
    g = p.geometry
    th0 = math.radians(P.meshed_theta0(p))
    return {
        "area_blastocyst": 0.5 * math.pi * (g.R_s**2 - g.R_i**2),
        "area_zona": 0.5 * (math.pi - th0) * (g.R_o**2 - g.R_s**2),
        "volume_blastocyst": 4 * math.pi / 3 * (g.R_s**3 - g.R_i**3),
        "volume_zona": 2 * math.pi / 3 * (g.R_o**3 - g.R_s**3) * (1 + math.cos(th0)),
        "pressure": math.pi * g.R_i,
        "interface_blastocyst": math.pi * g.R_s,
        "interface_zona": (math.pi - th0) * g.R_s,
        "zona_outer": (math.pi - th0) * g.R_o,
        "opening_rim": g.R_o - g.R_s,
        "axis_blastocyst": 2 * (g.R_s - g.R_i),
        "axis_zona": g.R_o - g.R_s,
    }


def measured_geometry(shell_mesh) -> dict:
    r = ufl.SpatialCoordinate(shell_mesh.mesh)[0]
    out = {}
    for body in ("blastocyst", "zona"):
        out[f"area_{body}"] = integrate(shell_mesh, 1.0, shell_mesh.dx(body, points=4))
        out[f"volume_{body}"] = integrate(shell_mesh, 2 * math.pi * r, shell_mesh.dx(body, points=4))
    for name in ("pressure", "interface_blastocyst", "interface_zona", "zona_outer", "opening_rim",
                 "axis_blastocyst", "axis_zona"):
        out[name] = integrate(shell_mesh, 1.0, shell_mesh.ds(name, points=4))
    return out


@pytest.mark.parametrize("preset, refine, blastocyst, zona", [
    ("case1", 1, 5 * 92, 5 * (92 - 24)),
    ("case5", 1, 5 * 92, 5 * (92 - 11)),
    ("case1", 2, 10 * 184, 10 * (184 - 48)),
])
def test_published_element_counts(preset, refine, blastocyst, zona):
    p = P.load(preset, [f"mesh.refine={refine}"])
    info = M.summary(M.create(p))
    assert info["cells"] == {"blastocyst": blastocyst, "zona": zona}
    n = 92 * refine
    assert info["facets"]["pressure"] == n and info["facets"]["interface_blastocyst"] == n
    assert info["facets"]["interface_zona"] == n - P.opening_elements(p)
    assert info["facets"]["opening_rim"] == 5 * refine


@pytest.mark.mpi
def test_published_mesh_matches_closed_forms():
    p = P.load("case1")
    measured, exact = measured_geometry(M.create(p)), exact_geometry(p)
    for key, value in exact.items():
        assert measured[key] == pytest.approx(value, rel=1e-6), key


def test_closed_zona_has_no_rim():
    p = P.load("closed", ["mesh.n_meridian=16", "mesh.n_thickness=2"])
    shell_mesh = M.create(p)
    info = M.summary(shell_mesh)
    assert info["facets"]["opening_rim"] == 0 and info["facets"]["axis_zona"] == 4
    volume = integrate(shell_mesh, 2 * math.pi * ufl.SpatialCoordinate(shell_mesh.mesh)[0],
                       shell_mesh.dx("zona", points=4))
    assert volume == pytest.approx(4 * math.pi / 3 * (1.4**3 - 1.2**3), rel=1e-4)


def test_curved_geometry_error_falls_under_refinement():
    errors = []
    for refine in (1, 2):
        p = P.load("case1", ["mesh.n_meridian=8", "mesh.n_thickness=1", f"mesh.refine={refine}"])
        measured, exact = measured_geometry(M.create(p)), exact_geometry(p)
        errors.append(max(abs(measured[k] / exact[k] - 1) for k in ("volume_blastocyst", "volume_zona",
                                                                    "pressure", "zona_outer")))
    assert errors[0] > 1e-9
    assert errors[1] < errors[0] / 8  # Q2 arcs: error O(h^4)


def test_interface_coincides_but_shares_no_node():
    p = P.load("case1", ["mesh.n_meridian=24", "mesh.n_thickness=2"])
    shell_mesh = M.create(p)
    msh = shell_mesh.mesh
    import dolfinx.mesh as dmesh

    def nodes(name):
        facets = shell_mesh.facets(name)
        geometry_nodes = dmesh.entities_to_geometry(msh, 1, facets)
        return np.unique(geometry_nodes)

    inner, outer = nodes("interface_blastocyst"), nodes("interface_zona")
    assert len(np.intersect1d(inner, outer)) == 0
    x = msh.geometry.x[:, :2]
    for ids in (inner, outer):
        assert np.allclose(np.hypot(x[ids, 0], x[ids, 1]), 1.2, rtol=1e-12)
    # every zona interface node has a blastocyst node at the same place (Gmsh places arc nodes to ~1e-9)
    distance = np.linalg.norm(x[outer][:, None, :] - x[inner][None, :, :], axis=2).min(axis=1)
    assert distance.max() < 1e-8


@pytest.mark.mpi
def test_tag_counts_sum_over_ranks():
    p = P.load("case1", ["mesh.n_meridian=24", "mesh.n_thickness=2"])
    info = M.summary(M.create(p))
    assert info["cells"] == {"blastocyst": 48, "zona": 2 * (24 - 6)}
    assert info["facets"] == {"pressure": 24, "interface_blastocyst": 24, "interface_zona": 18,
                              "zona_outer": 18, "opening_rim": 2, "axis_blastocyst": 4, "axis_zona": 2}
    assert info["nodes"] == (2 * 2 + 1) * (2 * 24 + 1) + (2 * 2 + 1) * (2 * 18 + 1)


def test_mesh_command_writes_three_files(tmp_path):
    assert cli.main(["mesh", "case1", "--set", "mesh.n_meridian=16", "--out", str(tmp_path)]) == 0
    info = json.loads((tmp_path / "mesh.json").read_text())
    assert set(info) >= {"cells", "theta0_deg", "facets", "nodes"}
    assert (tmp_path / "mesh.msh").stat().st_size > 0
    assert (tmp_path / "mesh.png").read_bytes()[:4] == b"\x89PNG"


def rounded_rim(p: P.Parameters) -> dict:
    """The rounded rim's fillet in closed form: its centre, radius, angle and the points where it touches."""
    g = p.geometry
    rc, th0 = g.rim_radius, math.radians(P.meshed_theta0(p))
    d = g.R_s + rc
    dth = math.asin(rc / d)
    return {"centre": (d * math.sin(th0 + dth), d * math.cos(th0 + dth)), "radius": rc,
            "angle": math.acos(rc / d), "theta_c": th0 + dth, "rho_t": math.sqrt(d * d - rc * rc)}


def rounded_zona_volume(p: P.Parameters, n: int = 200_000) -> float:
    """2 pi int r dA of the zona with a rounded rim, by Green's theorem (int r dA = oint r^2/2 dz, the
    trapezoidal rule) on its exact boundary sampled at n points per piece: an implementation of its own."""
    g, f = p.geometry, rounded_rim(p)
    th0, thc, (cx, cz) = math.radians(P.meshed_theta0(p)), f["theta_c"], f["centre"]
    s = np.linspace(0.0, 1.0, n)
    start = math.atan2(-(cx - g.R_s * math.sin(thc)), -(cz - g.R_s * math.cos(thc)))  # direction C -> T1
    pieces = [
        np.column_stack([g.R_s * np.sin(thc + (math.pi - thc) * s), g.R_s * np.cos(thc + (math.pi - thc) * s)]),
        np.column_stack([(g.R_s + (g.R_o - g.R_s) * s) * 0, -(g.R_s + (g.R_o - g.R_s) * s)]),  # the axis
        np.column_stack([g.R_o * np.sin(math.pi - (math.pi - th0) * s), g.R_o * np.cos(math.pi - (math.pi - th0) * s)]),
        np.column_stack([(g.R_o + (f["rho_t"] - g.R_o) * s) * math.sin(th0),
                         (g.R_o + (f["rho_t"] - g.R_o) * s) * math.cos(th0)]),  # the rim face, inwards
        # the fillet from T2 back to T1: the direction from C turns by f["angle"] to the direction C -> T1
        np.column_stack([cx + f["radius"] * np.sin(start + f["angle"] * (1 - s)),
                         cz + f["radius"] * np.cos(start + f["angle"] * (1 - s))]),
    ]
    xy = np.vstack(pieces)
    r, z = xy[:, 0], xy[:, 1]
    return abs(2 * math.pi * float(np.sum(0.5 * (r[1:] ** 2 + r[:-1] ** 2) / 2 * np.diff(z))))


@pytest.mark.mpi
def test_rounded_rim_matches_its_closed_form_and_converges_on_refinement():
    """geometry.rim_radius: the fillet's nodes lie on its circle; the rim face and outer surface are those of
    the rounded geometry; the corner's area and volume taken off and the fillet's length converge to their
    closed forms at the rate of Q2 arcs (O(h^4)), a refined mesh resolving the same fillet with twice the
    elements."""
    import dolfinx.mesh as dmesh
    errors = []
    for refine in (1, 2):
        p = P.load("case6", ["geometry.rim_radius=0.04", f"mesh.refine={refine}"])
        g, f = p.geometry, rounded_rim(p)
        shell_mesh = M.create(p)
        measured, sharp = measured_geometry(shell_mesh), exact_geometry(p)
        th0, thc, phi = math.radians(P.meshed_theta0(p)), f["theta_c"], f["angle"]
        exact = {"area": 0.5 * f["rho_t"] * f["radius"] - 0.5 * g.R_s ** 2 * (thc - th0)
                 - 0.5 * f["radius"] ** 2 * phi,  # taken off: the triangle O T2 C less R_s's sector and the fillet's
                 "volume": sharp["volume_zona"] - rounded_zona_volume(p), "fillet": f["radius"] * phi}
        meshed = {"area": sharp["area_zona"] - measured["area_zona"],
                  "volume": sharp["volume_zona"] - measured["volume_zona"],
                  "fillet": measured["interface_zona"] - g.R_s * (math.pi - thc)}
        assert min(exact.values()) > 1e-4
        errors.append(max(abs(meshed[k] / exact[k] - 1) for k in exact))
        assert measured["opening_rim"] == pytest.approx(g.R_o - f["rho_t"], rel=1e-6)
        assert measured["zona_outer"] == pytest.approx(sharp["zona_outer"], rel=1e-6)
        x = shell_mesh.mesh.geometry.x[:, :2]
        nodes = np.unique(dmesh.entities_to_geometry(shell_mesh.mesh, 1, shell_mesh.facets("interface_zona")))
        local = x[nodes[np.hypot(*x[nodes].T) > g.R_s + 1e-9]]
        on_fillet = np.unique(np.round(np.concatenate(shell_mesh.comm.allgather(local)), 12), axis=0)
        distance = np.hypot(on_fillet[:, 0] - f["centre"][0], on_fillet[:, 1] - f["centre"][1])
        assert np.allclose(distance, f["radius"], rtol=1e-9)
        assert len(on_fillet) == 4 * refine  # 2 refine elements: T2 and 4 refine - 1 nodes before T1
    assert errors[0] < 1e-2
    assert errors[1] < errors[0] / 8
