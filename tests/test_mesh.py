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
