"""Every demo in its reduced form (--quick) with the physics each one shows: as a script, serial and under
mpiexec -n 2; and as a notebook would run it, cell by cell."""

import math
import pickle
import runpy
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import shared_dir

from hatching_fenicsx.simulation.history import history_rows
from hatching_fenicsx.studies.engine import under_mpi_launcher

DEMOS = Path(__file__).resolve().parent.parent / "demos"
ALL_DEMOS = sorted(p.stem for p in DEMOS.glob("*.py"))

#: a fresh python runs the demo as ``python demo.py ARGS`` would (as __main__, its folder first on sys.path,
#: sys.argv[0] the demo) and pickles the module globals it named: argv = [pickle file, names, demo, ARGS...]
_AS_SCRIPT = """
import os, pickle, runpy, sys
result_file, names, sys.argv = sys.argv[1], sys.argv[2].split(","), sys.argv[3:]
sys.path[0] = os.path.dirname(sys.argv[0])
namespace = runpy.run_path(sys.argv[0], run_name="__main__")
with open(result_file, "wb") as f:
    pickle.dump({name: namespace[name] for name in names if name}, f)
"""


def run_demo(name: str, tmp_path, monkeypatch, *args: str, keep: tuple[str, ...] = ()):
    """``demos/<name>.py --quick --out OUT ARGS`` as a script; returns the module globals named in ``keep``
    (what the demo leaves there: REPORT, ROWS) and OUT.  Serially the demo runs in a subprocess; when the test
    itself runs under mpiexec, it runs in this process on every rank (as ``mpiexec -n 2 python demo.py``)."""
    out = shared_dir(tmp_path) / "out"
    argv = [str(DEMOS / f"{name}.py"), "--quick", "--out", str(out), *args]
    if under_mpi_launcher():
        monkeypatch.setattr(sys, "argv", argv)
        namespace = runpy.run_path(argv[0], run_name="__main__")
        return {k: namespace[k] for k in keep}, out
    result_file = tmp_path / "globals.pickle"
    proc = subprocess.run([sys.executable, "-c", _AS_SCRIPT, str(result_file), ",".join(keep), *argv],
                          capture_output=True, text=True)
    assert proc.returncode == 0, f"{name} exit {proc.returncode}:\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}"
    assert "wrote " in proc.stdout  # the demo printed its table(s) and where its pictures are
    return pickle.loads(result_file.read_bytes()), out


def notebook_cells(path: Path) -> list[tuple[str, str]]:
    """The cells of a jupytext percent script in order, (kind, source) with kind "code" or "markdown"; the
    comment lines before the first ``# %%`` (the YAML header) are the notebook's metadata, not a cell."""
    cells, kind, lines = [], None, []
    for line in path.read_text().splitlines(keepends=True):
        if line.startswith("# %%"):
            if kind is not None:
                cells.append((kind, "".join(lines)))
            kind, lines = ("markdown" if "[markdown]" in line else "code"), []
        elif kind is None:
            assert not line.strip() or line.startswith("#"), f"{path.name}: code before the first cell: {line!r}"
        else:
            lines.append(line)
    cells.append((kind, "".join(lines)))
    return cells


def fake_kernel(monkeypatch) -> list:
    """IPython as a Jupyter kernel's process has it (a shell whose config names IPKernelApp, with the event
    hooks matplotlib's pyplot registers with), its display recording what it is given; returns the list of the
    files displayed."""
    import types

    displayed = []
    ipython, display = types.ModuleType("IPython"), types.ModuleType("IPython.display")
    shell = types.SimpleNamespace(config={"IPKernelApp": {}}, events=types.SimpleNamespace(register=lambda *a: None),
                                  enable_gui=lambda gui: None)
    ipython.get_ipython, ipython.version_info = lambda: shell, (9, 0)
    display.Image = display.SVG = lambda filename: filename
    display.display = displayed.append
    monkeypatch.setitem(sys.modules, "IPython", ipython)
    monkeypatch.setitem(sys.modules, "IPython.display", display)
    return displayed


def run_as_notebook(name: str, tmp_path, monkeypatch) -> dict:
    """Execute the demo's code cells in order in one namespace, as a Jupyter kernel would: the kernel's own
    command line in sys.argv, QUICK on through HATCHING_DEMO_QUICK=1, the results under tmp_path/results; the
    pictures it displays inline in ``DISPLAYED`` (its namespace)."""
    displayed = fake_kernel(monkeypatch)
    monkeypatch.setenv("HATCHING_DEMO_QUICK", "1")
    monkeypatch.setattr(sys, "argv", ["kernel", "-f", "/tmp/kernel.json"])
    monkeypatch.chdir(tmp_path)
    path = DEMOS / f"{name}.py"
    namespace = {"__name__": "__main__"}  # a kernel's namespace; no __file__
    for k, (kind, source) in enumerate(notebook_cells(path)):
        if kind == "code":
            exec(compile(source, f"{path.name}, cell {k}", "exec"), namespace)
    assert namespace["QUICK"] is True
    assert not Path(namespace["OUT"]).is_absolute()  # the default folder, not one from the command line
    namespace["DISPLAYED"] = displayed
    return namespace


# ---------------------------------------------------------------- what each demo shows (g: its globals)

def check_benchmark(g, out):
    assert g["SUMMARY"]["termination"] == "tau1 limit in blastocyst"
    assert (out / "summary.json").is_file()


def check_benchmark_published_cases(g, out):
    """Every case ran to its stop; the parts of a Newton iteration's cost do not add up to more than the whole."""
    rows = g["ROWS"]
    assert [r["case"] for r in rows] == [f"case{k}" for k in range(1, 7)]
    for r in rows:
        assert r["termination"] == "end volume reached" and r["newton_per_step"] >= 1
        assert r["ms_per_iteration"]["rest"] >= 0 and sum(r["ms_per_iteration"].values()) == pytest.approx(
            r["ms_per_iteration_total"], rel=1e-9)
        assert sum(r["rejections"].values()) == r["rejected"]
    assert (out / "benchmark.json").is_file()


def check_benchmark_refinement(g, out):
    """Both levels ran to their end; the parts of an iteration's cost add up to the whole; the explicit scheme's
    stable step is proportional to the element size (steps per t_i double with the refinement)."""
    rows = g["ROWS"]
    assert [r["refine"] for r in rows] == [1, 2]
    for r in rows:
        assert r["termination"] == "end time reached" and r["newton_iterations"] >= r["steps"]
        ms = dict(r["ms_per_iteration"])
        total = ms.pop("total")
        assert ms["rest"] >= 0 and sum(ms.values()) == pytest.approx(total, rel=1e-9)
    assert rows[1]["dofs"] > 3 * rows[0]["dofs"]
    rate = [r["explicit_steps"] / r["explicit_span"] for r in rows]
    assert rate[1] / rate[0] == pytest.approx(2.0, rel=0.1)
    assert (out / "benchmark.json").is_file() and (out / "refinement_cost.png").is_file()


def check_membrane(g, out):
    report = g["REPORT"]
    for row in report["elastic"]:
        assert row["p_fe"] == pytest.approx(row["p_thick"], rel=5e-3)  # exact thick sphere (nu = 0.499 vs 1/2)
        assert row["p_fe"] == pytest.approx(row["p_membrane"], rel=1e-2)  # thin-wall error ~ h0/R0 squared
    assert report["maximum"]["membrane_eq17"] == pytest.approx(report["maximum"]["thick_sphere"], rel=1e-2)
    for row in report["viscous"]:
        assert row["sigma_fe"] == pytest.approx(row["sigma_eq22"], rel=1e-2)
    assert (out / "membrane.png").is_file()


def check_large_opening(g, out):
    rows = g["ROWS"]
    assert [r["case"] for r in rows] == ["case1", "case2", "case3", "case4"]
    for r in rows:
        assert r["termination"] == "end volume reached" and "bulging_onset" in r["event_hours"]
    assert len(list((out / "case4").glob("snapshot_*.png"))) == 2
    assert (out / "pv_cases_1-4.png").is_file()


def check_small_opening(g, out):
    assert [r["case"] for r in g["ROWS"]] == ["case5", "case6"]
    for case in ("case5", "case6"):
        assert len(list((out / case).glob("snapshot_*.png"))) == 3  # V/V0 = 1.1, 1.2 and the last state


def check_implicit_vs_explicit(g, out):
    assert g["REPORT"]["case2"]["max_relative_pressure_difference"] < 0.01
    assert (out / "case2" / "compare.png").is_file()


def check_mesh_refinement(g, out):
    quantities = {q["name"]: q for q in g["REPORT"]["quantities"]}
    at = quantities.get("pressure_at_volume.1.5")
    assert at is not None and None not in at["values"], f"V/V0 = 1.5 not crossed on every level: {g['REPORT']['levels']}"
    assert at["order"] > 3


def check_opening_sweep(g, out):
    """The publication's finding: the larger opening lets the blastocyst out faster and at lower pressure."""
    small, large = g["ROWS"]
    assert small["theta0_meshed_deg"] < large["theta0_meshed_deg"]
    assert large["hatching_hours"] < small["hatching_hours"]
    assert large["hatching_pressure"] < small["hatching_pressure"]
    assert (out / "sweep.png").is_file()


def check_volume_driven(g, out):
    """Driven by its volume, case 1 passes its pressure maximum and falls far down the branch beyond it; the
    pumped cavity hatches later than the driven one pumped at the same rate (its leak diverts fluid); the cycle
    holds the table (up to the mesh's V/V0 at rest, 1 - 1e-6) with viscous hysteresis and positive work."""
    report = g["REPORT"]
    driven, pumped = report["case1 volume"], report["case1 influx"]
    for r in (driven, pumped):
        assert r["termination"] == "end volume reached"
        assert r["volume_at_peak"] < 0.5 * r["final_volume"] and r["final_pressure"] < 0.2 * r["peak_pressure"]
    assert math.isfinite(driven["hatching_hours"]) and pumped["hatching_hours"] > driven["hatching_hours"]
    cycle = report["cycle"]
    assert cycle["table_error"] < 1e-5
    assert cycle["pressure_expanding"] > cycle["pressure_collapsing"] and cycle["work"] > 0
    assert (out / "pv_case1.png").is_file() and (out / "cycle.png").is_file()


def check_collapse_cycles(g, out):
    """Each case's valve opens (at least once in the quick run's 12 t_i, early in the bulging) where the run
    without it has none; pumped at the same Q, the collapses leave the cavity smaller than the sealed one's."""
    for case in ("case4", "case6"):
        without, valve = (r for r in g["ROWS"] if r["case"] == case)
        assert without["openings"] == 0 and valve["openings"] >= 1
        volumes = {r["collapse_stress"]: history_rows(r["folder"])[-1]["volume_ratio"] for r in (without, valve)}
        assert volumes[valve["collapse_stress"]] < volumes[without["collapse_stress"]]
    assert (out / "cycles.png").is_file() and (out / "hatching.png").is_file()


CHECKS = {"benchmark_free_blastocyst": check_benchmark, "demo_collapse_cycles": check_collapse_cycles,
          "demo_membrane": check_membrane,
          "benchmark_published_cases": check_benchmark_published_cases,
          "benchmark_refinement": check_benchmark_refinement, "demo_volume_driven": check_volume_driven,
          "demo_large_opening": check_large_opening, "demo_small_opening": check_small_opening,
          "demo_implicit_vs_explicit": check_implicit_vs_explicit, "demo_mesh_refinement": check_mesh_refinement,
          "demo_opening_sweep": check_opening_sweep}


# ---------------------------------------------------------------- as scripts (serial and under mpiexec -n 2)

@pytest.mark.mpi
def test_demo_membrane_matches_the_closed_forms(tmp_path, monkeypatch):
    check_membrane(*run_demo("demo_membrane", tmp_path, monkeypatch, keep=("REPORT",)))


def test_benchmark_published_cases(tmp_path, monkeypatch):
    check_benchmark_published_cases(*run_demo("benchmark_published_cases", tmp_path, monkeypatch, "--jobs", "2",
                                              keep=("ROWS",)))


def test_benchmark_refinement(tmp_path, monkeypatch):
    check_benchmark_refinement(*run_demo("benchmark_refinement", tmp_path, monkeypatch, keep=("ROWS",)))


@pytest.mark.mpi
def test_demo_large_opening(tmp_path, monkeypatch):
    check_large_opening(*run_demo("demo_large_opening", tmp_path, monkeypatch, keep=("ROWS",)))


@pytest.mark.mpi
def test_demo_small_opening(tmp_path, monkeypatch):
    check_small_opening(*run_demo("demo_small_opening", tmp_path, monkeypatch, keep=("ROWS",)))


@pytest.mark.mpi
def test_demo_implicit_vs_explicit_agree(tmp_path, monkeypatch):
    check_implicit_vs_explicit(*run_demo("demo_implicit_vs_explicit", tmp_path, monkeypatch,
                                         "--until-volume", "1.03", keep=("REPORT",)))


@pytest.mark.mpi
def test_demo_mesh_refinement(tmp_path, monkeypatch):
    check_mesh_refinement(*run_demo("demo_mesh_refinement", tmp_path, monkeypatch, "--jobs", "2", keep=("REPORT",)))


@pytest.mark.mpi
def test_demo_volume_driven_passes_the_maximum_pumps_and_cycles(tmp_path, monkeypatch):
    check_volume_driven(*run_demo("demo_volume_driven", tmp_path, monkeypatch, keep=("REPORT",)))


def test_demo_collapse_cycles_open_the_valve_and_shrink_the_cavity(tmp_path, monkeypatch):
    check_collapse_cycles(*run_demo("demo_collapse_cycles", tmp_path, monkeypatch, keep=("ROWS",)))


@pytest.mark.mpi
def test_demo_opening_sweep_larger_opening_hatches_sooner_at_lower_pressure(tmp_path, monkeypatch):
    check_opening_sweep(*run_demo("demo_opening_sweep", tmp_path, monkeypatch, "--jobs", "2", keep=("ROWS",)))


# ---------------------------------------------------------------- as notebooks (jupytext percent cells)

@pytest.mark.parametrize("name", ALL_DEMOS)
def test_demo_is_a_notebook_of_top_level_cells(name):
    """Prose in markdown cells; every code cell compiles on its own (a cell indented inside a function
    would not: IndentationError); no main() to call."""
    cells = notebook_cells(DEMOS / f"{name}.py")
    assert cells[0][0] == "markdown" and cells[0][1].startswith("# # ")  # the title
    code = [source for kind, source in cells if kind == "code"]
    assert len(code) >= 4
    for k, (kind, source) in enumerate(cells):
        if kind == "markdown":
            assert all(not line.strip() or line.startswith("#") for line in source.splitlines()), (name, k)
        else:
            compile(source, f"{name}.py, cell {k}", "exec")
    assert not any("def main(" in source for source in code)


#: a few seconds each as notebooks; the others take 15-70 s each on a loaded 2-core machine (slow: their script
#: forms above already run in the default suite)
CHEAP_NOTEBOOKS = ("benchmark_free_blastocyst", "demo_membrane")


@pytest.mark.parametrize("name", [name if name in CHEAP_NOTEBOOKS else pytest.param(name, marks=pytest.mark.slow)
                                  for name in ALL_DEMOS])
def test_demo_runs_cell_by_cell_as_a_notebook(name, tmp_path, monkeypatch):
    """The cells in order in one namespace, with a Jupyter kernel's command line (-f kernel.json, ignored)
    and QUICK from HATCHING_DEMO_QUICK=1; the demo shows what it shows as a script, and its figures inline
    (each a picture it wrote; the cost benchmark draws none)."""
    namespace = run_as_notebook(name, tmp_path, monkeypatch)
    CHECKS[name](namespace, tmp_path / namespace["OUT"])
    shown = [tmp_path / path for path in namespace["DISPLAYED"]]
    assert bool(shown) == (name != "benchmark_published_cases"), shown
    assert all(path.read_bytes()[:4] in (b"\x89PNG", b"GIF8") for path in shown), shown
