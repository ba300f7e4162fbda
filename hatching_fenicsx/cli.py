"""The ``hatching`` command line: ``presets``, ``show``, ``mesh``, ``run``, ``compare``, ``plot``, ``render``,
``refine``, ``sweep``, ``validate``.

Exit status: 0 success or a physical stop, 2 bad input (one-line message, no
traceback, nothing computed), 3 a failed run (a numerical failure of the solve,
an unphysical state, a full disk), 4 interrupted by SIGINT/SIGTERM (a checkpoint
is written: ``hatching run --resume DIR``).
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
from pathlib import Path

from .version import __version__
from . import parameters as P
from .errors import (EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_NUMERICAL_FAILURE, FolderError, collectively,
                     every_rank_ends_on_error, exit_status)
from .simulation.folder import default_folder, make_folder
from .studies.sweep import MAX_RUNS

log = logging.getLogger("hatching_fenicsx")


#: the remedies of errors.UserError in this command line's flags
REMEDIES = {"used folder": "give another --out, --overwrite to replace it, or --resume to continue it",
            "other folder": "give another --out"}
#: --out's default as _out_dir chooses it (run, mesh, compare)
OUT_HELP = ("output folder (default results/NAME-<hash>: the case's name and 8 hex digits of its parameters, "
            "the end criteria left out)")
#: --resume of the studies whose runs take hours (refine, sweep)
STUDY_RESUME_HELP = ("continue each run checkpointed in its folder under --out (interrupted, or stopped by SIGTERM) "
                     "and keep each finished one, where its parameters are the study's; the others run anew")


def _add_model_arguments(parser: argparse.ArgumentParser, out_help: str = OUT_HELP) -> None:
    parser.add_argument("model", nargs="?", default=None, help="preset name (see 'hatching presets') or a TOML file")
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help="override a parameter, e.g. --set geometry.theta0=30 (repeatable)")
    parser.add_argument("--refine", type=int, default=None, help="multiply both element counts by N")
    parser.add_argument("--out", type=Path, default=None, help=out_help)


def _overrides(args, refine: int | None = None) -> list[str]:
    """The overrides of the model: --set, the --until-* end criteria, --scheme, then --refine (or ``refine``)
    as mesh.refine."""
    scheme = getattr(args, "scheme", None)
    refine = refine if refine is not None else getattr(args, "refine", None)
    return [*args.set, *_until_overrides(args), *([f"run.scheme={scheme}"] if scheme is not None else []),
            *([f"mesh.refine={refine}"] if refine is not None else [])]


def _parameters(args, refine: int | None = None) -> P.Parameters:
    """The model's parameters with :func:`_overrides`, validated."""
    if args.model is None:
        raise P.ParameterError(f"{args.command}: give a preset (see 'hatching presets') or a TOML file")
    return P.load(args.model, _overrides(args, refine))


def _out_dir(args, params: P.Parameters) -> Path:
    """--out, or results/NAME-<hash of the parameters> (folder.default_folder)."""
    return args.out if args.out is not None else default_folder(params, args.model)


def cmd_presets(args) -> int:
    """``hatching presets``: each preset's name and description."""
    for name, description in P.preset_descriptions().items():
        print(f"{name:16s} {description}")
    return 0


def cmd_show(args) -> int:
    """Every parameter of a preset or TOML file (with --set overrides) as commented TOML."""
    print(P.to_toml(_parameters(args)), end="")
    return 0


def cmd_mesh(args) -> int:
    """``hatching mesh``: build the two-shell mesh, write mesh.msh, mesh.json (counts), mesh.png, config.toml."""
    params = _parameters(args)
    from mpi4py import MPI

    from .mechanics import mesh as M
    from .simulation.pictures import mesh_picture

    comm = MPI.COMM_WORLD
    out = _out_dir(args, params)
    collectively(comm, lambda: make_folder(out))
    shell_mesh = M.create(params, comm)
    info = M.summary(shell_mesh)
    outlines = M.cell_outlines(shell_mesh)
    if comm.rank == 0:
        M.write_msh(params, out / "mesh.msh")
        (out / "mesh.json").write_text(json.dumps(info, indent=2) + "\n")
        (out / "config.toml").write_text(P.to_toml(params))
        title = (f"{params.name}: {info['cells']['blastocyst']} + {info['cells']['zona']} cells, "
                 f"opening {info['theta0_deg']:.2f} deg")
        mesh_picture(outlines, title, out / "mesh.png")
        cells = info["cells"]
        print(f"{params.name}: blastocyst {cells['blastocyst']} cells, zona {cells['zona']} cells, "
              f"{info['nodes']} nodes, opening {info['n_open']} elements = {info['theta0_deg']:.4f} deg")
        print("facets: " + ", ".join(f"{k} {v}" for k, v in info["facets"].items()))
        print(f"wrote {out}/mesh.msh, mesh.json, mesh.png, config.toml")
    return 0


def _refuse_options_a_resume_ignores(args) -> None:
    """ParameterError for an option ``run --resume`` would ignore (the run continues with what it was started
    with)."""
    given = [option for option, value in (("a model", args.model), ("--out", args.out), ("--scheme", args.scheme),
                                          ("--snapshots", args.snapshots),
                                          ("--snapshot-pressures", args.snapshot_pressures),
                                          ("--snapshot-last", args.snapshot_last), ("--overwrite", args.overwrite))
             if value]
    if given:
        raise P.ParameterError(f"--resume {args.resume}: {given[0]} cannot be given with --resume (the run "
                               "continues with what it was started with; only run.* end criteria may change: "
                               "--set or --until-*)")


def cmd_run(args) -> int:
    """``hatching run``: one run (or ``--resume``) into its folder (simulation/job.py); exit 0 finished, 3 failed,
    4 interrupted."""
    from mpi4py import MPI

    from .simulation import job

    if args.resume is not None:
        _refuse_options_a_resume_ignores(args)
        params = job.resume_parameters(args.resume, _overrides(args))
        if (finished := job.finished_termination(args.resume, params)) is not None:
            print(f"{args.resume}: the run is finished ({finished}); nothing to do: a later run.* end (--set or "
                  "--until-*) continues it")
            return 0
        out = args.resume
    else:
        if args.model is None:
            raise P.ParameterError("run: give a preset or TOML file, or --resume DIR")
        params = _parameters(args)
        out = _out_dir(args, params)
    snapshots = tuple(args.snapshots)
    if args.movie and not snapshots and not args.snapshot_pressures:
        from .simulation.snapshots import DEFAULT_MOVIE_VOLUMES

        snapshots = DEFAULT_MOVIE_VOLUMES
    comm = MPI.COMM_WORLD
    result = job.run(params, out, comm=comm, options=job.RunOptions(
        overwrite=args.overwrite, resume=args.resume is not None, snapshots=snapshots,
        snapshot_pressures=tuple(args.snapshot_pressures), snapshot_last=args.snapshot_last))
    if args.movie and comm.rank == 0:
        from .simulation.snapshots import write_movie

        movie = write_movie(out)
        if movie is not None:
            print(f"wrote {movie}")
    if comm.rank == 0:
        final = result.summary["final"]
        ended = result.termination if result.termination == result.status else f"{result.termination} ({result.status})"
        print(f"{params.name} [{params.run.scheme}]: {ended} after "
              f"{result.summary['steps']} steps, {result.summary['rejected_steps']} rejected, "
              f"{result.summary['newton_iterations']} Newton iterations, {result.summary['wall_seconds']:.1f} s")
        kPa = f" ({final['pressure_kPa']:.4g} kPa)" if "pressure_kPa" in final else ""
        print(f"final: t = {final['time']:.4g} t_i ({final['hours']:.2f} h), p = {final['pressure']:.5g} E_i^a{kPa}, "
              f"V/V0 = {final['volume_ratio']:.4f}; results in {out}")
        if result.status == "interrupted":
            print(f"continue it with: hatching run --resume {out}")
    return result.exit_status


def _until_overrides(args) -> list[str]:
    overrides = []
    for key, value in (("run.t_end", getattr(args, "until_time", None)),
                       ("run.t_end_hours", getattr(args, "until_hours", None)),
                       ("run.p_end", getattr(args, "until_pressure", None)),
                       ("run.volume_end", getattr(args, "until_volume", None))):
        if value is not None:
            overrides.append(f"{key}={value}")
    return overrides


def cmd_compare(args) -> int:
    """``hatching compare``: the implicit and the explicit scheme on the same case, compare.json/png."""
    params = _parameters(args)
    from mpi4py import MPI

    from .studies.compare import compare

    comm = MPI.COMM_WORLD
    out = _out_dir(args, params)
    with every_rank_ends_on_error(comm):
        report = compare(params, out, comm, resume=args.resume, overwrite=args.overwrite)
    if comm.rank == 0:
        print(f"{'':10s} {'wall s':>9s} {'steps':>9s} {'residuals':>10s}  termination")
        for scheme, r in report["schemes"].items():
            print(f"{scheme:10s} {r['wall_seconds']:9.1f} {r['steps']:9d} {r['residual_assemblies']:10d}  {r['termination']}")
        ratios = report["ratios_explicit_over_implicit"]
        difference = report["max_relative_pressure_difference"]
        shown = f"{100 * difference:.3g} %" if difference is not None else \
            "none to compare (the two runs reached no V/V0 level in common)"
        print(f"explicit/implicit: wall {ratios['wall_seconds']:.1f}x, steps {ratios['steps']:.0f}x; "
              f"max relative pressure difference at equal V/V0: {shown}")
        print(f"wrote {out}/compare.json, compare.png")
    return 0


def cmd_refine(args) -> int:
    """``hatching refine``: a mesh-refinement study, refine.json/png and the observed order."""
    from .studies.refine import comparable, refine_levels, refinement_study
    from .studies.engine import check_jobs

    if args.refine is not None:
        raise P.ParameterError(f"refine: --refine {args.refine} is not used here: give the levels with --levels")
    overrides = _overrides(args)
    levels = refine_levels(args.levels)
    check_jobs(args.jobs, args.ranks)
    for r in levels:  # every level's input is checked (incl. its memory estimate) before anything runs
        params = _parameters(args, refine=r)
    out = args.out if args.out is not None else Path("results") / f"{params.name}_refine"
    report = refinement_study(args.model, overrides, levels, out, jobs=args.jobs, ranks=args.ranks,
                              scale_time_tolerance=not args.same_time_tolerance, resume=args.resume)
    print(f"{'refine':>6s} {'cells':>7s} {'dofs':>7s} {'steps':>6s} {'wall s':>8s}  termination")
    for row in report["levels"]:
        print(f"{row['refine']:6d} {row['cells'] or 0:7d} {row['dofs'] or 0:7d} {row['steps'] or 0:6d} "
              f"{row['wall_seconds'] or 0:8.1f}  {row['termination']} (exit {row['exit_status']})")
    shown = comparable(report)
    if not shown:
        print(f"refine: no quantity was reached on two levels (see each level's run.log in {out}/refine_N)",
              file=sys.stderr)
        return EXIT_NUMERICAL_FAILURE
    width = max(len(q["name"]) for q in shown)
    for q in shown:
        values = " ".join("           -" if v is None else f"{v:12.6g}" for v in q["values"])
        bar = f"GCI {100 * q['gci']:.2g} %" if q["gci"] is not None else q["note"]
        order = f", order {q['order']:.2f}" if q["order"] is not None else ""
        print(f"{q['name']:<{width}s} [{q['unit']}] {values}  {bar}{order}")
    print(f"wrote {out}/refine.json, refine.png (each level's run in {out}/refine_N)")
    return 0 if all(row["exit_status"] == 0 for row in report["levels"]) else EXIT_NUMERICAL_FAILURE


def cmd_sweep(args) -> int:
    """``hatching sweep``: the product of the --vary values, a run each, sweep.csv/json/png (exit 3 if a run failed)."""
    from .studies.sweep import parse_vary, run_sweep, summary_table
    from .studies.engine import is_writer

    params = _parameters(args)
    overrides = _overrides(args)
    vary = parse_vary(args.vary)
    out = args.out if args.out is not None else Path("results") / f"{params.name}_sweep"
    rows = run_sweep(args.model, overrides, vary, out, args.jobs, args.ranks, args.engine, args.scheduler,
                     args.max_runs, resume=args.resume)
    if is_writer():
        print(summary_table(rows, list(vary)))
        print(f"wrote {out}/sweep.csv, sweep.json, sweep.png (each run in its folder there)")
    return 0 if all(row["exit_status"] == 0 for row in rows) else EXIT_NUMERICAL_FAILURE


def cmd_plot(args) -> int:
    """``hatching plot``: the p-V curves of run folders in one picture (studies/report.plot)."""
    from .studies.report import plot

    plot(args.runs, args.out, args.label, args.units)
    print(f"wrote {args.out}")
    return 0


def cmd_render(args) -> int:
    """``hatching render``: a 3-D picture of a run's fields.bp, the meridian section revolved (pyvista)."""
    from .render import movie, render

    if args.movie:
        out = movie(args.run, out=args.out, field=args.field, cut=args.cut, frames=args.frames)
    else:
        out = render(args.run, time=args.time, volume=args.volume, out=args.out, field=args.field, cut=args.cut)
    print(f"wrote {out}")
    return 0


def cmd_validate(args) -> int:
    """``hatching validate``: the published cases against the publication's statements, validation.md/json."""
    from .simulation.folder import holds_complete_run
    from .studies.engine import check_jobs, under_mpi_launcher
    from .studies.validate import RUNS, parameters_of, run_all, sensitivity, sensitivity_variants, write_report

    if under_mpi_launcher():
        raise P.ParameterError("validate runs each case as a process of its own: start it without mpiexec "
                               "(--jobs N runs N cases at a time)")
    labels = tuple(args.only) if args.only else None
    known = [r.label for r in RUNS]
    for label in labels or ():
        if label not in known:
            raise P.ParameterError(f"validate: --only {label!r}: valid are {', '.join(known)}")
    check_jobs(args.jobs, 1)
    for r in RUNS:  # every run's input is checked before anything runs
        parameters_of(r, tuple(args.set))
        for _, overrides, variant_runs in sensitivity_variants() if args.sensitivity else []:
            if r.label in variant_runs:
                parameters_of(r, (*args.set, *overrides))
    if args.refinement is not None and not args.refinement.is_dir():
        raise FolderError(f"validate --refinement {args.refinement}: no such folder (it holds the refinement "
                               "studies, one per case: hatching refine CASE --out DIR/CASE)")
    if args.beside is not None and not args.beside.is_dir():
        raise FolderError(f"validate --beside {args.beside}: no such folder (it holds finished runs of the "
                               "cases, as hatching validate --out DIR writes them)")
    runs = run_all(args.out, args.jobs, tuple(args.set), args.rerun, labels, not args.report_only)
    missing = [label for label, folder in runs.items() if not holds_complete_run(folder)]
    if args.report_only and len(missing) == len(runs):
        raise FolderError(f"validate --report-only: {args.out} holds no complete run to report on (run "
                          "hatching validate without --report-only first)")
    for label in missing:
        print(f"hatching: {label} did not go to its end (see {runs[label] / 'run.log'}): left out of the report",
              file=sys.stderr)
    done = {label: folder for label, folder in runs.items() if label not in missing}
    tables = sensitivity(args.out / "sensitivity", done, args.jobs, args.rerun, tuple(args.set),
                         not args.report_only) if args.sensitivity else None
    report = args.report if args.report is not None else args.out
    beside = None
    if args.beside is not None:
        beside_runs = {label: args.beside / label for label in done if holds_complete_run(args.beside / label)}
        if not beside_runs:
            raise FolderError(f"validate --beside {args.beside}: holds no complete run of these cases")
        beside = (args.beside_title, beside_runs)
    rows = write_report(done, report, tables, args.refinement, beside)
    for row in rows:
        print(f"[{row['statement']}] {row['quantity']}: publication {row['publication']}, "
              f"this solver {row['solver']:.4g} {row['unit']} ({row['verdict']})")
    print(f"wrote {report}/validation.md, validation.json and validation/ (p-V overlays, snapshots)")
    return 0 if not missing else EXIT_NUMERICAL_FAILURE


def build_parser() -> argparse.ArgumentParser:
    """The ``hatching`` argument parser: its subcommands and their options."""
    # -v/-q before or after the subcommand; they set this package's loggers only (not matplotlib's, ...)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-v", "--verbose", action="store_true", default=argparse.SUPPRESS,
                        help="this package's debug messages (a run: every step accepted or rejected; "
                             "--set petsc.snes_monitor='\"\"' prints the Newton residuals)")
    common.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS,
                        help="warnings and errors only")
    parser = argparse.ArgumentParser(prog="hatching", description="Mechanics of blastocyst hatching (FEniCSx)",
                                     parents=[common])
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("presets", parents=[common], help="list the presets").set_defaults(func=cmd_presets)
    show = sub.add_parser("show", parents=[common],
                          help="print every parameter of a preset with its meaning and unit (a TOML to copy)")
    show.add_argument("model", nargs="?", default=None, help="preset name or TOML file")
    show.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="override a parameter")
    show.set_defaults(func=cmd_show, refine=None)
    mesh = sub.add_parser("mesh", parents=[common], help="build the two-shell mesh, write mesh.msh/json/png")
    _add_model_arguments(mesh)
    mesh.set_defaults(func=cmd_mesh)
    _add_run_command(sub, common)
    plot = sub.add_parser("plot", parents=[common], help="overlay the p-V curves of run folders into pv.png")
    plot.add_argument("runs", nargs="+", type=Path, help="run folders (with history.csv and summary.json)")
    plot.add_argument("--out", type=Path, default=Path("pv.png"), help="picture to write (default pv.png)")
    plot.add_argument("--label", nargs="+", default=None, metavar="TEXT",
                      help="legend labels, one per run folder (default 'case [scheme]', and the folder's name where "
                           "runs share it)")
    plot.add_argument("--units", default="normalised", choices=("normalised", "physical"),
                      help="normalised: p / E_i^a and V / V0 (the default); physical: p in kPa and V in pL (the "
                           "runs' units.*); either with a time axis in hours where the runs share their pressure rate")
    plot.set_defaults(func=cmd_plot)
    _add_render_command(sub, common)
    _add_study_commands(sub, common)
    return parser


def _add_render_command(sub, common: argparse.ArgumentParser) -> None:
    """``hatching render`` and its options."""
    render = sub.add_parser("render", parents=[common], help="a 3-D picture of a run's fields.bp: the deformed "
                                                            "shells revolved about the axis (pyvista)")
    render.add_argument("run", type=Path, help="run folder (with fields.bp)")
    when = render.add_mutually_exclusive_group()
    when.add_argument("--time", type=float, default=None, metavar="T",
                      help="the written state nearest to time T [t_i]")
    when.add_argument("--volume", type=float, default=None, metavar="X",
                      help="the written state nearest to where V/V0 first reaches X")
    when.add_argument("--last", action="store_true", help="the last written state (the default)")
    when.add_argument("--movie", action="store_true",
                      help="an animated GIF of the written states (at most --frames of them, evenly spread)")
    render.add_argument("--frames", type=int, default=40, metavar="N", help="a movie's most frames (default 40)")
    render.add_argument("--out", type=Path, default=None,
                        help="PNG (a movie: GIF) to write (default RUN/render.png or .gif, with --cut "
                             "RUN/render_cut.png or .gif)")
    render.add_argument("--field", default="tau1_ratio",
                        help="the colour: tau1_ratio (tau_1 over each shell's current E, the default) or an "
                             "array of fields.bp (tau1, eps1, stiffened, displacement, ...)")
    render.add_argument("--cut", action="store_true",
                        help="a cut-away (revolved through 270 degrees) showing the walls and the opening")
    render.set_defaults(func=cmd_render)


def _add_time_ends(parser: argparse.ArgumentParser, whom: str) -> None:
    """--until-time (run.t_end) and --until-hours (run.t_end_hours) of ``parser``; ``whom``: "", "both ", ..."""
    parser.add_argument("--until-time", type=float, default=None, metavar="T",
                        help=f"stop {whom}at time T [t_i] (run.t_end)")
    parser.add_argument("--until-hours", type=float, default=None, metavar="H",
                        help=f"stop {whom}at H hours (run.t_end_hours; t_i = units.t_i_minutes, 20 min as in the "
                             "publication: 44.4 t_i = 14.8 h)")


def _add_run_command(sub, common: argparse.ArgumentParser) -> None:
    """``hatching run`` and its options."""
    run = sub.add_parser("run", parents=[common], help="run a case, write history.csv, summary.json, config.toml, fields.bp")
    _add_model_arguments(run)
    run.add_argument("--overwrite", action="store_true",
                     help="replace the run in --out (its history, summary, checkpoint, fields, pictures)")
    run.add_argument("--resume", type=Path, default=None, metavar="DIR",
                     help="continue the run in DIR from its last checkpoint (only run.* end criteria may change)")
    run.add_argument("--scheme", default=None, choices=P.SCHEMES,
                     help="implicit (Newton, adaptive steps; the default) or explicit (central differences, "
                          "the publication's)")
    _add_time_ends(run, "")
    run.add_argument("--until-pressure", type=float, default=None, metavar="P", help="stop at p = P [E_i^a]")
    run.add_argument("--until-volume", type=float, default=None, metavar="X", help="stop at V/V0 = X")
    run.add_argument("--snapshots", type=float, nargs="+", default=[], metavar="X",
                     help="draw snapshot_XXX.png when V/V0 first reaches each X (e.g. --snapshots 1.5 3 10)")
    run.add_argument("--snapshot-pressures", type=float, nargs="+", default=[], metavar="P",
                     help="draw snapshot_XXX.png at p = P [E_i^a] (the time stepper lands on each)")
    run.add_argument("--snapshot-last", action="store_true",
                     help="draw the last state as well (where the run ended, coloured by tau_1)")
    run.add_argument("--movie", action="store_true",
                     help="write movie.gif from the snapshots (default 60 frames at V/V0 = 1.02 ... 50, 6.8 %% apart, if none given)")
    run.set_defaults(func=cmd_run)


def _add_study_commands(sub, common: argparse.ArgumentParser) -> None:
    """``hatching compare``, ``refine``, ``sweep`` and ``validate`` and their options."""
    cmp = sub.add_parser("compare", parents=[common], help="run the implicit and the explicit scheme, write compare.json/png")
    _add_model_arguments(cmp)
    cmp.add_argument("--until-volume", type=float, default=None, metavar="X", help="stop both at V/V0 = X")
    _add_time_ends(cmp, "both ")
    cmp.add_argument("--overwrite", action="store_true",
                     help="replace the runs in --out/implicit and --out/explicit")
    cmp.add_argument("--resume", action="store_true",
                     help="read back a scheme's finished run in --out and continue a checkpointed one (a run of "
                          "other parameters is refused): an explicit run of hours can be interrupted and resumed")
    cmp.set_defaults(func=cmd_compare)
    ref = sub.add_parser("refine", parents=[common], help="mesh-refinement study of whole runs: every event, p at V/V0 levels, peak tau1, the end, with GCI error bars; refine.json/png")
    _add_model_arguments(ref, "output folder (default results/NAME_refine; each level in OUT/refine_N)")
    ref.add_argument("--levels", type=int, nargs="+", default=[3], metavar="N",
                     help="one number N: refine 1, 2, 4 ... (N levels, default 3); several: those refine factors")
    ref.add_argument("--until-volume", type=float, default=None, metavar="X", help="stop every level at V/V0 = X")
    _add_time_ends(ref, "every level ")
    ref.add_argument("--jobs", type=int, default=1, metavar="N", help="levels run at the same time (processes)")
    ref.add_argument("--ranks", type=int, default=1, metavar="N", help="MPI ranks of each level's run")
    ref.add_argument("--same-time-tolerance", action="store_true",
                     help="the same numerics.error_tolerance on every level (default: divided by refine)")
    ref.add_argument("--resume", action="store_true", help=STUDY_RESUME_HELP)
    ref.set_defaults(func=cmd_refine)
    swp = sub.add_parser("sweep", parents=[common], help="a run for every combination of the --vary values, "
                                                         "write sweep.csv/json/png")
    _add_model_arguments(swp, "output folder (default results/NAME_sweep; each run in OUT/KEY1_V1__KEY2_V2)")
    swp.add_argument("--vary", action="append", default=[], metavar="SECTION.KEY=V1,V2,...",
                     help="the values of a varied parameter, e.g. --vary geometry.theta0=20,30,47 (repeatable)")
    swp.add_argument("--max-runs", type=int, default=MAX_RUNS, metavar="N",
                     help=f"start at most N runs (default {MAX_RUNS}): a larger sweep is refused before any work")
    swp.add_argument("--until-volume", type=float, default=None, metavar="X", help="stop every run at V/V0 = X")
    _add_time_ends(swp, "every run ")
    swp.add_argument("--jobs", type=int, default=1, metavar="N", help="runs at the same time (processes, or the "
                                                                         "workers of the Dask LocalCluster)")
    swp.add_argument("--ranks", type=int, default=1, metavar="N", help="MPI ranks of each run")
    swp.add_argument("--engine", default="local", help="local (processes on this machine, default) or dask "
                                                      "(dask.distributed: pip install 'hatching-fenicsx[sweep]')")
    swp.add_argument("--scheduler", default=None, metavar="ADDRESS",
                     help="with --engine dask: an existing cluster's scheduler (tcp://host:8786); default a "
                          "LocalCluster of --jobs workers")
    swp.add_argument("--resume", action="store_true", help=STUDY_RESUME_HELP)
    swp.set_defaults(func=cmd_sweep)
    val = sub.add_parser("validate", parents=[common], help="run the published cases, compare with the publication's statements")
    val.add_argument("--out", type=Path, default=Path("results/validation"), help="run folders (one per case)")
    val.add_argument("--report", type=Path, default=None,
                     help="folder of validation.md/json and pictures (default: --out; docs/ for the checked-in one)")
    val.add_argument("--jobs", type=int, default=1, metavar="N", help="runs at the same time (processes)")
    val.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                     help="override a parameter in every run (a sensitivity study)")
    val.add_argument("--only", nargs="+", default=None, metavar="RUN", help="only these runs (e.g. case1 case4)")
    val.add_argument("--sensitivity", action="store_true",
                     help="also run cases 1 and 4 under each modelling/numerical choice (about 30 runs)")
    val.add_argument("--report-only", action="store_true",
                     help="run nothing: the report from the finished runs in --out")
    val.add_argument("--rerun", action="store_true", help="run again even where a finished run of the same "
                                                          "parameters exists")
    val.add_argument("--refinement", type=Path, default=None, metavar="DIR",
                     help="refinement studies, one per case (hatching refine CASE --out DIR/CASE): a GCI column")
    val.add_argument("--beside", type=Path, default=None, metavar="DIR",
                     help="finished runs of the same cases under other parameters (a validate --out of "
                          "theirs): the statements that differ, side by side")
    val.add_argument("--beside-title", default="The same statements from other runs", metavar="TEXT",
                     help="the title of the --beside section")
    val.set_defaults(func=cmd_validate)


def main(argv=None) -> int:
    """Run the command line ``argv`` (default sys.argv); returns the exit status (module docstring)."""
    for arg in sys.argv[1:] if argv is None else argv:  # a byte not UTF-8 is held as a lone surrogate, which
        try:                                             # DOLFINx's start-up (its argv) cannot take
            arg.encode()
        except UnicodeEncodeError:
            try:
                shown = repr(arg.encode(errors="surrogateescape"))  # the bytes as given
            except UnicodeEncodeError:  # a surrogate no byte decodes to (given from Python)
                shown = ascii(arg)
            print(f"hatching: error: argument {shown} is not UTF-8 text (valid: file names and values in UTF-8)",
                  file=sys.stderr)
            return EXIT_BAD_INPUT
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "verbose", False) and getattr(args, "quiet", False):
        print("hatching: error: -v (--verbose) and -q (--quiet) exclude each other: give one", file=sys.stderr)
        return EXIT_BAD_INPUT
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    level = logging.DEBUG if getattr(args, "verbose", False) else \
        logging.WARNING if getattr(args, "quiet", False) else logging.INFO
    logging.getLogger("hatching_fenicsx").setLevel(level)
    if threading.current_thread() is threading.main_thread():  # SIGTERM as SIGINT (a run's own handler takes over)
        signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        return args.func(args)
    except (Exception, KeyboardInterrupt) as exc:
        status = exit_status(exc, args.command, REMEDIES)
        if status is None:
            raise
        if _rank() == 0:  # an error before the collective work is the same on every rank: said once
            print(f"hatching: {'error: ' if status[0] != EXIT_INTERRUPTED else ''}{status[1]}", file=sys.stderr)
        return status[0]


def _rank() -> int:
    """This process's MPI rank (0 when MPI is not in use)."""
    mpi = sys.modules.get("mpi4py.MPI")
    return mpi.COMM_WORLD.rank if mpi is not None and mpi.Is_initialized() else 0


if __name__ == "__main__":
    sys.exit(main())
