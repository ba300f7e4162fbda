"""Parameters: presets as docs/model.md section 5, TOML round trip, and every bad input's clear error."""

import dataclasses
import math
import re
import tomllib

import pytest

from hatching_fenicsx import cli, errors
from hatching_fenicsx import parameters as P

MU_I = 2.0 / 3.0  # t_i = 3 mu / (2 E) = 1 with E = 1


@pytest.mark.parametrize(
    "case, theta0, mu_ratio, penalty, Eb, mub, eps_s, c",
    [
        (1, 47.0, 8, 3.0, 1, 1, math.inf, 0.0),
        (2, 47.0, 8, 3.0, 1, 1, math.inf, 0.0343),
        (3, 47.0, 8, 3.0, 3, 32, 0.90, 0.0),
        (4, 47.0, 8, 3.0, 3, 32, 0.90, 0.0343),
        (5, 21.5, 32, 6.0, 1, 1, math.inf, 0.0343),
        (6, 21.5, 32, 6.0, 3, 32, 0.90, 0.0343),
    ],
)
def test_presets_match_the_published_table(case, theta0, mu_ratio, penalty, Eb, mub, eps_s, c):
    p = P.load(f"case{case}")
    assert p.geometry.theta0 == theta0
    assert p.geometry.R_s / p.geometry.R_i == pytest.approx(1.2)
    assert p.geometry.R_o / p.geometry.R_i == pytest.approx(1.4)
    assert 3 * p.blastocyst.mu_a / (2 * p.blastocyst.E_a) == pytest.approx(1.0)  # t_i = 1
    assert p.zona.mu_a / p.blastocyst.mu_a == pytest.approx(mu_ratio)
    assert p.zona.E_a / p.blastocyst.E_a == pytest.approx(4.286)
    assert p.zona.E_b == p.zona.E_a and p.zona.mu_b == p.zona.mu_a
    assert p.contact.penalty == penalty
    assert p.blastocyst.E_b / p.blastocyst.E_a == pytest.approx(Eb)
    assert p.blastocyst.mu_b / p.blastocyst.mu_a == pytest.approx(mub)
    assert p.blastocyst.eps_s == eps_s
    assert p.medium.c == c
    assert p.loading.pdot == pytest.approx(0.375e-3)
    assert p.numerics.rho == pytest.approx(9.14e-3)


def test_toml_round_trip_is_exact(tmp_path):
    p = P.load("case4", ["geometry.theta0=30", "blastocyst.mu_a=inf"])
    path = tmp_path / "config.toml"
    path.write_text(P.to_toml(p))
    assert P.load(str(path)) == p


def test_set_overrides_and_types():
    p = P.load("case1", ["numerics.element=Q", "mesh.refine=2", "contact.two_pass=false", "zona.mu_a=inf"])
    assert p.numerics.element == "Q" and p.mesh.refine == 2
    assert p.contact.two_pass is False and math.isinf(p.zona.mu_a)


def test_opening_is_whole_elements():
    p = P.load("case5")
    assert P.opening_elements(p) == 11
    assert P.meshed_theta0(p) == pytest.approx(11 * 180 / 92)


BAD = [
    ("geometry.R_s=0.9", "geometry.R_s", "R_i < R_s < R_o"),
    ("geometry.R_o=1.1", "geometry.R_o", "R_i < R_s < R_o"),
    ("geometry.R_i=-1", "geometry.R_i", "1: lengths are in units of R_i"),
    ("geometry.R_i=500", "geometry.R_i", "1: lengths are in units of R_i"),
    ("geometry.R_o=5000", "geometry.R_o", "0.001 to 1000 R_i"),
    ("geometry.theta0=180", "geometry.theta0", "0 <= theta0 < 180"),
    ("geometry.theta0=-5", "geometry.theta0", "0 <= theta0 < 180"),
    ("geometry.rim_radius=0.15", "geometry.rim_radius", "half the zona's thickness, 0.1 R_i"),
    ("geometry.rim_radius=-0.01", "geometry.rim_radius", "0 (a sharp rim)"),
    ("geometry.rim_radius=nan", "geometry.rim_radius", "0 (a sharp rim)"),
    (("geometry.rim_radius=0.04", "geometry.theta0=0"), "geometry.rim_radius", "0 with a closed zona"),
    (("geometry.rim_radius=0.1", "geometry.theta0=176"), "geometry.rim_radius", "leaves at least one zona element"),
    ("blastocyst.nu=0.5", "blastocyst.nu", "0 <= nu < 0.5"),
    ("zona.nu=-0.1", "zona.nu", "0 <= nu < 0.5"),
    ("blastocyst.E_a=0", "blastocyst.E_a", "1e-06 to 1e+06 E_i^a"),
    ("zona.E_b=-3", "zona.E_b", "1e-06 to 1e+06"),
    ("blastocyst.E_a=inf", "blastocyst.E_a", "1e-06 to 1e+06"),
    ("blastocyst.mu_a=0", "blastocyst.mu_a", "inf: elastic"),
    ("zona.mu_b=nan", "zona.mu_b", "inf: elastic"),
    ("blastocyst.eps_s=0", "blastocyst.eps_s", "> 0"),
    ("blastocyst.strain_measure=hencky", "blastocyst.strain_measure", '"nominal", "log" or "green"'),
    ("contact.area=deformed", "contact.area", '"current" or "reference"'),
    ('name="../../x"', "name", "without /"),
    ('name="a\\u0000b"', "name", "printable"),
    (f'name="{"x" * 300}"', "name", "1 to 100 printable characters"),
    ("loading.pdot=0", "loading.pdot", "finite run.t_end"),
    ("run.volume_end=0.9", "run.volume_end", "> 1"),
    ("contact.penalty=0", "contact.penalty", "1e-06 to 1e+09 E_i^a / R_i"),
    ("contact.penalty=5e-324", "contact.penalty", "a subnormal number"),
    ("blastocyst.nu=5e-324", "blastocyst.nu", "a subnormal number"),
    ("zona.mu_a=1e-310", "zona.mu_a", "a subnormal number"),
    ("numerics.rho=2e-320", "numerics.rho", "a subnormal number"),
    ("numerics.newton_rtol=4e-320", "numerics.newton_rtol", "a subnormal number"),
    ("blastocyst.mu_b=1e-300", "blastocyst.mu_b", ">= 1e-09 E_i^a t_i (inf: elastic)"),
    ("numerics.tau1_limit=1e-300", "numerics.tau1_limit", "1e-06 to inf (times the shell's current E"),
    ("numerics.newton_stol=2", "numerics.newton_stol", "1e-30 to 0.001"),
    ("numerics.newton_atol=1e308", "numerics.newton_atol", "1e-30 to 0.001"),
    ("numerics.error_tolerance=5", "numerics.error_tolerance", "1e-12 to 0.1 R_i"),
    ("numerics.dt_max=1e308", "numerics.dt_max", "1e-15 to 1e+06 t_i"),
    ("units.E_kPa=1e-300", "units.E_kPa", "1e-09 to 1e+09"),
    ('name="a\\nb"', "name", "printable"),
    ('name=" "', "name", "not starting or ending with a space"),
    ('name="x "', "name", "not starting or ending with a space"),
    ("contact.penalty=inf", "contact.penalty", "1e-06 to 1e+09"),
    ("mesh.n_thickness=0", "mesh.n_thickness", ">= 1"),
    ("mesh.refine=-2", "mesh.refine", ">= 1"),
    ("mesh.n_meridian=2.5", "mesh.n_meridian", "whole number"),
    ("mesh.refine=true", "mesh.refine", "whole number"),
    ("mesh.refine=1000", "mesh.refine", "would need about"),
    ("medium.c=-1", "medium.c", "0 to 1e+09 (0: no medium)"),
    ("contact.end_facet=cubic", "contact.end_facet", '"vertices", "unrefined" or "quadratic"'),
    ("contact.facet=cubic", "contact.facet", '"smooth", "quadratic" or "segment"'),
    ("numerics.step_integral_gain=0", "numerics.step_integral_gain", "0 < gain <= 1"),
    ("numerics.jacobian_lag=0", "numerics.jacobian_lag", "1 to max_newton_iterations = 12"),
    ("numerics.jacobian_lag=13", "numerics.jacobian_lag", "1 to max_newton_iterations = 12"),
    ("numerics.element=P", "numerics.element", '"S"'),
    ('numerics.error_norm="l2"', "numerics.error_norm", '"max" or "rms"'),
    ("numerics.dt_min=0", "numerics.dt_min", "1e-15 to 1e+06 t_i"),
    ("geometry.theta0=" + "[" * 600 + "]" * 600, "geometry.theta0", "nested too deeply"),
    ("petsc.ksp_type=" + "[" * 600 + "]" * 600, "petsc.ksp_type", "nested too deeply"),
    ("loading.pdot=abc", "loading.pdot", "expected a number"),
    ("geometry.thetta0=3", "did you mean 'geometry.theta0'", ""),
    ("geometri.theta0=3", "did you mean 'geometry'", ""),
    ("theta0", "section.key=value", ""),
]


def test_a_rim_radius_of_half_the_zona_thickness_is_valid():
    """The largest rim radius the range names, (R_o - R_s) / 2, is accepted however the subtraction rounds."""
    assert P.load("case6", ["geometry.rim_radius=0.1"]).geometry.rim_radius == 0.1
    assert P.load("case6", ["geometry.R_o=1.3", "geometry.rim_radius=0.05"]).geometry.rim_radius == 0.05


@pytest.mark.parametrize("override, name, valid", BAD)
def test_bad_override_names_parameter_and_range(override, name, valid):
    with pytest.raises(P.ParameterError) as err:
        P.load("case1", [override] if isinstance(override, str) else list(override))
    message = str(err.value)
    assert name in message and valid in message
    assert "\n" not in message


def test_malformed_and_unknown_toml(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[geometry\nR_i = 1\n")
    with pytest.raises(P.ParameterError, match="malformed TOML"):
        P.load(str(bad))
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("[geometri]\nR_i = 1\n")
    with pytest.raises(P.ParameterError, match="unknown section 'geometri'.*did you mean 'geometry'"):
        P.load(str(unknown))
    missing = tmp_path / "missing.toml"
    with pytest.raises(P.ParameterError, match="does not exist"):
        P.load(str(missing))
    with pytest.raises(P.ParameterError, match="did you mean 'case1'"):
        P.load("cse1")
    deep = tmp_path / "deep.toml"
    deep.write_text("[geometry]\nR_s = " + "[" * 600 + "]" * 600 + "\n")
    with pytest.raises(P.ParameterError, match="malformed TOML in .*deep.toml: arrays or inline tables nested too"):
        P.load(str(deep))


def test_a_parameter_file_that_is_not_a_file_is_named_for_what_it_is(tmp_path):
    """A folder, a device, a named pipe (never opened: reading it would wait), a symbolic link loop."""
    import os

    (tmp_path / "dir.toml").mkdir()
    os.mkfifo(tmp_path / "pipe.toml")
    (tmp_path / "loop.toml").symlink_to(tmp_path / "loop.toml")
    for source, words in ((tmp_path / "dir.toml", "is a folder"), ("/dev/null", "is a device"),
                          (tmp_path / "pipe.toml", "is a named pipe"),
                          (tmp_path / "loop.toml", "cannot be read (Too many levels of symbolic links)"),
                          ("a\0.toml", "cannot be read (embedded null byte)"),
                          (tmp_path / "none.toml", "does not exist")):
        with pytest.raises(P.ParameterError, match=re.escape(words)):
            P.load(str(source))


@pytest.mark.parametrize("argv", [
    ["mesh", "case1", "--set", "geometry.R_s=0.9"],
    ["mesh", "nonexistent-preset"],
    ["mesh", "case1", "--set", "mesh.n_meridian=0"],
    ["mesh", "case1", "--refine", "0"],
])
def test_cli_bad_input_exits_2_with_one_line(argv, capsys, tmp_path):
    assert cli.main([*argv, "--out", str(tmp_path)]) == errors.EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip()
    assert err.startswith("hatching: error:") and len(err.splitlines()) == 1
    assert not (tmp_path / "mesh.msh").exists()


def test_every_parameter_has_a_meaning_and_show_prints_a_toml_that_loads_back(capsys):
    for section in P.SECTIONS:
        if section != P.FREE_SECTION:
            group = type(getattr(P.Parameters(), section))
            assert set(P.field_meanings(group)) == {f.name for f in dataclasses.fields(group)}, section
    assert cli.main(["show", "case4", "--set", "contact.penalty=6"]) == 0
    text = capsys.readouterr().out
    assert "# K / delta_n in units of E_i^a / R_i" in text
    assert P.from_dict(tomllib.loads(text)) == P.load("case4", ["contact.penalty=6"])


def test_a_stored_parameter_set_without_a_later_key_keeps_the_value_it_ran_with():
    """A run folder's config.toml or checkpoint written before contact.end_facet existed ran with quadratic end
    facets: read back as stored parameters (resume, reuse of finished runs) it keeps them, while the same text
    read as a new input takes today's default, and a set written with the key keeps what it says."""
    text = P.to_toml(P.load("case1"))
    assert P.loads_stored(text, "stored").contact.end_facet == "vertices"
    older = "\n".join(line for line in text.splitlines() if not line.startswith("end_facet"))
    assert "end_facet" not in "".join(line for line in older.splitlines() if not line.startswith("#"))
    assert P.loads(older).contact.end_facet == "vertices"
    assert P.loads_stored(older, "stored").contact.end_facet == "quadratic"
    # the same for the step controller's integral gain (0.7 before it became a parameter) and the Jacobian's lag (1)
    without_gain = "\n".join(line for line in text.splitlines() if not line.startswith("step_integral_gain"))
    assert P.loads(without_gain).numerics.step_integral_gain == 0.3
    assert P.loads_stored(without_gain, "stored").numerics.step_integral_gain == 0.7
    without_lag = "\n".join(line for line in text.splitlines() if not line.startswith("jacobian_lag"))
    assert P.loads(without_lag).numerics.jacobian_lag == P.Numerics().jacobian_lag
    assert P.loads_stored(without_lag, "stored").numerics.jacobian_lag == 1
    # a run stored before the escape stop existed ran on past the escape (a boolean read back as one)
    without_stop = "\n".join(line for line in text.splitlines() if not line.startswith("stop_when_escaped"))
    assert P.loads(without_stop).run.stop_when_escaped is True
    assert P.loads_stored(without_stop, "stored").run.stop_when_escaped is False


def test_physical_units_against_the_publication():
    """The publication's scale (t_i = 20 min, E_i^a = 7 kPa): 44.4 t_i is 14.8 h, mu_i^a = 93.3 kPa min is the
    normalised 2/3 (t_i = 3 mu / 2E); with R_i = 50 um the reference cavity 4 pi R_i^3 / 3 is 523.6 pL."""
    import math

    units = P.Units()
    assert P.hours(44.4, units) == pytest.approx(14.8)
    assert P.kilopascals(0.0135, units) == pytest.approx(0.0945)
    E, mu = P.from_physical(7.0, 93.333333, units)
    assert E == pytest.approx(1.0) and mu == pytest.approx(2 / 3, rel=1e-6)
    assert P.picolitres(4 * math.pi / 3, units) == pytest.approx(523.599, rel=1e-5)
