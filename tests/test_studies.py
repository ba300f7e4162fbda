"""Studies of many runs: sweeps in parallel processes, the mesh-refinement study (convergence order against a
closed form), implicit against explicit continued after an interruption."""

import json

import pytest

from hatching_fenicsx import parameters as P
from hatching_fenicsx.errors import FolderError
from hatching_fenicsx.mechanics.closed_forms import compressible_hencky_sphere_pressure
from hatching_fenicsx.studies.refine import (check_same_opening, convergence, observed_order, refine_levels,
                                             refinement_study)
from hatching_fenicsx.studies.engine import Case, check_jobs, run_cases

TINY = ["mesh.n_meridian=8", "mesh.n_thickness=1"]


def test_refinement_study_converges_to_the_closed_form(tmp_path):
    """Closed zona (elastic, springs): the pressure at V/V0 = 1.5 converges to the compressible Hencky shells
    joined by springs at high order (S2 elements, exact geometry of revolution up to the facets: ~h^4)."""
    report = refinement_study("closed", [*TINY, "run.volume_end=1.5"], [1, 2, 4], tmp_path, jobs=2)
    assert [row["exit_status"] for row in report["levels"]] == [0, 0, 0]
    assert (tmp_path / "refine.png").is_file()
    quantities = {q["name"]: q for q in json.loads((tmp_path / "refine.json").read_text())["quantities"]}
    at = quantities["pressure_at_volume.1.5"]
    exact = compressible_hencky_sphere_pressure(1.5, [1.0, 1.2, 1.4], [1.0, 4.286], [0.499, 0.499], penalty=3.0)
    errors = [abs(v - exact) for v in at["values"]]
    assert errors[0] / errors[1] > 8, errors  # at least third order from refine 1 to 2
    assert at["order"] > 3
    assert abs(at["values"][-1] - exact) <= at["gci"] * exact  # the error bar holds the closed form
    assert report["levels"][2]["cells"] == 16 * report["levels"][0]["cells"]
    assert [row["error_tolerance"] for row in report["levels"]] == pytest.approx([1e-3, 5e-4, 2.5e-4])


def test_a_resumed_refinement_study_continues_its_levels_bit_for_bit(tmp_path):
    """``resume``: each level stopped after 8 steps (an end that does not shape the steps) continues from its
    checkpoint to the study's end and ends as the whole run does, row for row; a level already at the study's
    end is kept untouched; changed physics runs anew."""
    from hatching_fenicsx.simulation.job import resumable
    from hatching_fenicsx.studies.engine import _kept, case_parameters

    split, whole = tmp_path / "split", tmp_path / "whole"
    refinement_study("closed", [*TINY, "run.volume_end=1.04", "run.max_steps=8"], [1, 2], split)
    run_ids = [json.loads((split / level / "summary.json").read_text())["run_id"] for level in ("refine_1", "refine_2")]
    resumed = refinement_study("closed", [*TINY, "run.volume_end=1.04"], [1, 2], split, resume=True)
    refinement_study("closed", [*TINY, "run.volume_end=1.04"], [1, 2], whole)
    for level in ("refine_1", "refine_2"):
        assert (split / level / "history.csv").read_text() == (whole / level / "history.csv").read_text()
        assert "max_steps = 8" not in (split / level / "config.toml").read_text()
    assert [row["exit_status"] for row in resumed["levels"]] == [0, 0]
    assert [json.loads((split / level / "summary.json").read_text())["run_id"]
            for level in ("refine_1", "refine_2")] == run_ids  # the same runs, continued
    history = split / "refine_1" / "history.csv"
    before = history.stat().st_mtime_ns
    refinement_study("closed", [*TINY, "run.volume_end=1.04"], [1, 2], split, resume=True)
    assert history.stat().st_mtime_ns == before  # finished at this end: nothing to do
    other = Case("refine 1", "closed", split / "refine_1", (*TINY, "run.volume_end=1.04", "contact.penalty=4.0"),
                 resume=True)
    assert not resumable(other.out, case_parameters(other))  # other physics: not a continuation
    same = Case("refine 1", "closed", split / "refine_1", (*TINY, "run.volume_end=1.04"), resume=True)
    summary_file = split / "refine_1" / "summary.json"
    summary = json.loads(summary_file.read_text())
    for status, termination, kept in (("finished", "end volume reached", 0),
                                      ("failed", "element folded (quality -0.1 ...)", 3),  # its path's end
                                      ("failed", "output error (disk full)", None), ("interrupted", "interrupted", None)):
        summary_file.write_text(json.dumps({**summary, "status": status, "termination": termination}))
        assert _kept(same, case_parameters(same)) == kept, (status, termination)


def test_observed_order_and_richardson_of_a_known_sequence():
    values = [1 + 0.5**2, 1 + 0.25**2, 1 + 0.125**2]  # Q(h) = 1 + h^2
    result = observed_order(values, 2.0)
    assert result["order"] == pytest.approx(2.0) and result["richardson"] == pytest.approx(1.0)
    assert observed_order([1.0, 1.1, 1.0], 2.0)["order"] is None  # oscillating: no order
    # Roache's GCI of the finest value: 1.25 |(f2 - f1)/f1| / (r^p - 1) = 1.25 (0.25^2 - 0.125^2) / (1 + 0.125^2) / 3
    assert result["gci"] == pytest.approx(1.25 * (0.25**2 - 0.125**2) / (1 + 0.125**2) / 3)


def test_two_levels_give_an_error_bar_with_the_assumed_order():
    """Two levels: the GCI takes order 2 and F_s = 3; a quantity not reached on the finest level has none."""
    two = convergence([1 + 0.5**2, 1 + 0.25**2], [1, 2])
    assert two["gci"] == pytest.approx(3 * (0.5**2 - 0.25**2) / (1 + 0.25**2) / 3)
    assert two["relative_changes"] == pytest.approx([(0.25**2 - 0.5**2) / (1 + 0.25**2)])
    assert convergence([1.0, None], [1, 2])["gci"] is None
    assert convergence([1.0, 1.1, 1.3], [1, 2, 3])["order"] is None  # 1, 2, 3: not a geometric sequence


def test_a_failed_case_does_not_stop_the_sweep(tmp_path):
    cases = [Case("bad", "closed", tmp_path / "bad", (*TINY, "geometry.theta0=-5")),
             Case("good", "closed", tmp_path / "good", (*TINY, "run.volume_end=1.02"))]
    bad, good = run_cases(cases, jobs=2)
    assert bad.exit_status == 2 and bad.summary is None and "geometry.theta0" in (tmp_path / "bad/run.log").read_text()
    assert good.ok and good.summary["termination"] == "end volume reached"


def test_sweep_input_is_checked():
    with pytest.raises(P.ParameterError, match="--jobs 0"):
        check_jobs(0, 1)
    with pytest.raises(P.ParameterError, match="--levels 9"):
        refine_levels([9])
    with pytest.raises(P.ParameterError, match="increasing"):
        refine_levels([2, 1])


@pytest.mark.parametrize("argv, message", [
    (["refine", "case1", "--levels", "9"], "--levels 9"),
    (["refine", "case1", "--jobs", "0"], "--jobs 0"),
    (["refine", "case1", "--refine", "2"], "--levels"),
    (["refine", "case1", "--set", "mesh.n_meridian=-3"], "mesh.n_meridian"),
])
def test_refine_command_refuses_bad_input_before_running(tmp_path, capsys, argv, message):
    from hatching_fenicsx import cli, errors

    assert cli.main([*argv, "--out", str(tmp_path / "study")]) == errors.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and not (tmp_path / "study").exists()


def test_refinement_refuses_levels_with_different_meshed_openings(tmp_path):
    """case 1's 47 deg on 6 meridian elements is 2 elements (60 deg), on 12 and 24 it is 45 deg: refused before
    any run; on 23 x 2^k elements it is 46.96 deg on every level."""
    with pytest.raises(P.ParameterError, match="60, 45, 45 deg"):
        refinement_study("case1", ["mesh.n_meridian=6", "mesh.n_thickness=1"], [1, 2, 4], tmp_path)
    assert not any(tmp_path.iterdir())
    check_same_opening("case1", ["mesh.n_meridian=23"], [1, 2, 4])


def test_an_interrupted_comparison_continues_where_it_was(tmp_path, monkeypatch):
    """compare(resume=True) with the explicit run interrupted (SIGINT at its third recorded row): called again,
    it reads the finished implicit run back (not run again) and continues the explicit one from its checkpoint
    to the same history as a comparison run straight through; the whole common curve is compared."""
    import os
    import signal
    from dataclasses import replace

    import hatching_fenicsx.studies.compare as C
    from hatching_fenicsx.simulation.history import history_rows

    params = P.load("case2", ["mesh.n_meridian=16", "mesh.n_thickness=1", "loading.pdot=3e-3", "run.volume_end=1.03"])
    straight = C.compare(params, tmp_path / "straight")
    run_through = C.job.run_claimed

    def interrupted(p, folder, comm, options):
        rows = []

        def stop_at_the_third_row(sim, row):
            rows.append(row)
            if len(rows) == 3:
                os.kill(os.getpid(), signal.SIGINT)
        on_step = stop_at_the_third_row if p.run.scheme == "explicit" else None
        return run_through(p, folder, comm, replace(options, on_step=on_step))

    monkeypatch.setattr(C.job, "run_claimed", interrupted)
    with pytest.raises(KeyboardInterrupt):
        C.compare(params, tmp_path / "continued", resume=True)
    monkeypatch.undo()
    implicit_summary = tmp_path / "continued" / "implicit" / "summary.json"
    written = implicit_summary.stat().st_mtime_ns
    continued = C.compare(params, tmp_path / "continued", resume=True)
    assert implicit_summary.stat().st_mtime_ns == written
    assert continued["schemes"]["explicit"]["steps"] == straight["schemes"]["explicit"]["steps"]
    ours, theirs = (history_rows(tmp_path / name / "explicit") for name in ("continued", "straight"))
    assert len(ours) == len(theirs) and all(a["pressure"] == pytest.approx(b["pressure"], rel=1e-12)
                                            and a["volume_ratio"] == pytest.approx(b["volume_ratio"], rel=1e-12)
                                            for a, b in zip(ours, theirs))
    whole = continued["whole_curve"]
    assert whole["volume_ratio_range"][1] >= 1.03 and whole["max_relative_pressure_difference"] >= max(
        continued["relative_pressure_difference"].values()) * (1 - 1e-12)


def test_a_resumed_comparison_reads_back_an_explicit_run_of_other_newton_settings_and_keeps_other_runs(tmp_path):
    """The explicit scheme reads none of the implicit solver's parameters (P.IMPLICIT_SOLVER_KEYS): run with
    other Newton settings it gives the same history, and compare(resume=True) reads its finished run back instead
    of running it again; a folder holding an implicit run of other parameters is refused and kept as it was."""
    import shutil
    from dataclasses import replace

    import hatching_fenicsx.studies.compare as C
    from hatching_fenicsx.simulation.runner import run

    params = P.load("case2", ["mesh.n_meridian=16", "mesh.n_thickness=1", "loading.pdot=3e-3", "run.volume_end=1.03"])
    first = C.compare(params, tmp_path / "cmp")
    kept = {s: (tmp_path / "cmp" / s / "history.csv").read_text() for s in ("implicit", "explicit")}
    edited = P.apply_overrides(params, ["numerics.jacobian_lag=1", "numerics.newton_rtol=1e-6"])
    with pytest.raises(FolderError, match="implicit holds a run of other parameters .numerics.jacobian_lag"):
        C.compare(edited, tmp_path / "cmp", resume=True)
    assert all((tmp_path / "cmp" / s / "history.csv").read_text() == kept[s] for s in kept)

    explicit_edited = replace(edited, run=replace(edited.run, scheme="explicit"))
    run(explicit_edited, tmp_path / "explicit_edited", progress=False)
    assert (tmp_path / "explicit_edited" / "history.csv").read_text() == kept["explicit"]
    shutil.move(tmp_path / "cmp" / "implicit", tmp_path / "implicit_first")
    summary = tmp_path / "cmp" / "explicit" / "summary.json"
    written = summary.stat().st_mtime_ns
    again = C.compare(edited, tmp_path / "cmp", resume=True)
    assert summary.stat().st_mtime_ns == written
    assert again["schemes"]["explicit"]["steps"] == first["schemes"]["explicit"]["steps"]
