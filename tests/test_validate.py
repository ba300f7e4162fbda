"""hatching validate: the definitions of the solver's values, and the command end to end on a tiny mesh."""

import json
import math

import numpy as np
import pytest

from hatching_fenicsx import cli
from hatching_fenicsx.studies import validate as V
from hatching_fenicsx.simulation.history import first_crossing
from hatching_fenicsx.studies.validate import _agreement_limit


class _Curve:
    def __init__(self, p, V):
        self.h = {"pressure": np.asarray(p), "volume_ratio": np.asarray(V)}


def test_first_crossing_interpolates_and_reports_none_reached():
    x, y = np.array([0.0, 1.0, 2.0]), np.array([10.0, 20.0, 40.0])
    assert first_crossing(x, y, 1.5) == pytest.approx(30.0)
    assert math.isnan(first_crossing(x, y, 3.0))


def test_agreement_limit_is_where_the_curves_part_by_the_tolerance():
    """V = 1 + p and V = 1 + p + (p - 0.5)_+ part by 2 % where (p - 0.5)/(1 + p) = 0.02, i.e. p = 1.52/0.98."""
    p = np.linspace(0.0, 2.0, 2001)
    a, b = _Curve(p, 1 + p), _Curve(p, 1 + p + np.maximum(p - 0.5, 0.0))
    assert _agreement_limit([a, b]) == pytest.approx(0.52 / 0.98, abs=2e-3)


def test_validate_runs_end_to_end_and_reuses_finished_runs(tmp_path):
    argv = ["validate", "--only", "case1", "case4", "--out", str(tmp_path), "--set", "mesh.n_meridian=8",
            "--set", "mesh.n_thickness=1", "--set", "run.t_end=34"]
    assert cli.main(argv) == 0
    report = json.loads((tmp_path / "validation.json").read_text())
    numbers = {row["statement"] for row in report["statements"]}
    assert {3, 4, 5, 7, 9} <= numbers  # those of cases 1 and 4 alone
    assert (tmp_path / "validation" / "pv_large_opening.png").is_file()
    assert (tmp_path / "validation" / "case4_t28.9.png").is_file()  # a figure time reached before t = 34
    unreached = [r for r in report["statements"] if r["quantity"] == "V/V0 of case 1 at p = 0.01382"]
    assert math.isnan(unreached[0]["solver"]) and unreached[0]["difference"] is None  # p not reached by t = 34
    mtime = (tmp_path / "case1" / "history.csv").stat().st_mtime
    assert cli.main(argv) == 0
    assert (tmp_path / "case1" / "history.csv").stat().st_mtime == mtime  # reused, not run again
    (tmp_path / "validation.md").unlink()
    assert cli.main([*argv, "--report-only", "--set", "contact.penalty=6"]) == 0  # other parameters: not run
    assert (tmp_path / "case1" / "history.csv").stat().st_mtime == mtime
    assert (tmp_path / "validation.md").is_file()


def test_sensitivity_reports_each_choice_against_the_defaults(tmp_path, monkeypatch):
    """Two choices on a tiny mesh: a stiffer penalty (both runs) and the log strain measure (cases 3, 4); the
    table lists each with its change, '-' for the statements of runs a choice does not include."""
    monkeypatch.setattr(V, "SENSITIVITY", (("K x 2", ("contact.penalty=6.0",)),
                                           ("log", ("blastocyst.strain_measure=log",), V.STIFFENING_RUNS)))
    tiny = ("mesh.n_meridian=8", "mesh.n_thickness=1", "run.t_end=5")
    base = V.run_all(tmp_path, 2, tiny, labels=V.sensitivity_runs())
    tables = V.sensitivity(tmp_path / "sensitivity", base, 2, extra=tiny)
    assert set(tables) == {"defaults", "K x 2", "log"}
    for name, labels in (("K x 2", ("case1", "case4")), ("log", ("case3", "case4"))):
        config = (tmp_path / "sensitivity" / name.replace(" ", "-") / labels[0] / "config.toml").read_text()
        assert "n_meridian = 8" in config  # the common overrides reach the variants too
    rows = {r["quantity"]: r for r in tables["K x 2"]}
    assert "V/V0 of case 3 at p = 0.01382" not in rows and "V/V0 of case 1 at p = 0.01382" not in {
        r["quantity"] for r in tables["log"]}
    text = V.sensitivity_markdown(tables)
    assert text.count("\n") == len(tables["defaults"]) + 2


def test_refinement_gives_each_statement_its_gci_and_beside_lists_what_differs(tmp_path):
    """Case 1 on a tiny mesh at refine 1 and 2 (`hatching refine`): the GCI column of a statement read from the
    two levels is Roache's two-grid index, 3 |f_2 - f_1| / |f_1| / (2^2 - 1); --beside lists a statement whose
    value another set of runs (another penalty) changes."""
    tiny = ["--set", "mesh.n_meridian=8", "--set", "mesh.n_thickness=1", "--set", "run.t_end=34"]
    assert cli.main(["refine", "case1", "--levels", "1", "2", "--out", str(tmp_path / "studies" / "case1"),
                     *tiny]) == 0
    assert cli.main(["validate", "--only", "case1", "--out", str(tmp_path / "other"), *tiny,
                     "--set", "contact.penalty=6"]) == 0
    assert cli.main(["validate", "--only", "case1", "--out", str(tmp_path / "runs"), *tiny,
                     "--refinement", str(tmp_path / "studies"), "--beside", str(tmp_path / "other")]) == 0
    rows = {r["quantity"]: r for r in json.loads((tmp_path / "runs" / "validation.json").read_text())["statements"]}
    row = rows["case 1: p at the start of separation (none before p ~ 0.0125)"]
    f2, f1 = row["level_values"]
    assert row["refines"] == [1, 2] and f1 != f2
    assert row["gci"] == pytest.approx(3 * abs(f2 - f1) / abs(f1) / 3)
    text = (tmp_path / "runs" / "validation.md").read_text()
    assert "| GCI |" in text and f"{100 * row['gci']:.2g} %" in text
    assert "`contact.penalty: 3.0 -> 6.0`" in text
    beside = text.split("## The same statements from other runs")[1]
    assert "case 1: p at the start of separation" in beside
