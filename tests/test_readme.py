"""The README as a newcomer meets it: every command in its ```bash fences is recognised and checked, the quick
start runs as written (on a coarse mesh, in a temporary folder), and its links into docs/ resolve.

A README command is a line of a ```bash fence (comments stripped, ``\\`` continuations joined) starting with
``make``, ``hatching`` or ``.venv/bin/hatching``; any other line there fails the test. ``make`` lines: the
Makefile has the targets. ``hatching`` lines: the whole command line parses, and ``python -m hatching_fenicsx
... --help`` exits with 0. The quick start's commands (its section of the README) then run in order in
tmp_path, each run on the 23 x 2 mesh to V/V0 = 1.1.
"""

import importlib.util
import os
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from hatching_fenicsx import cli

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
HATCHING = ("hatching", ".venv/bin/hatching")
#: what the test appends to a quick-start command that solves (the brief's coarse mesh and early stop)
COARSE = ["--set", "mesh.n_meridian=23", "--set", "mesh.n_thickness=2"]
UNTIL = ["--until-volume", "1.1"]
#: subcommands cheap enough to run in the test (on the coarse mesh); others in the quick start fail the test
CHEAP = {"presets", "show", "mesh", "run", "plot", "render"}
#: the docs pages the README must link to (issue 32 item 4)
DOCS_PAGES = ("usage.md", "benchmarks.md", "validation.md", "verification.md", "demos.md", "model.md")


def readme_commands() -> list[tuple[str, list[str]]]:
    """(section title, tokens) of every command line in the README's ```bash fences, in order."""
    commands, section, in_bash, pending = [], "", False, ""
    for line in README.read_text().splitlines():
        stripped = line.strip()
        if stripped.startswith("```"):
            in_bash = not in_bash and stripped == "```bash"
            continue
        if not in_bash:
            if line.startswith("## "):
                section = line[3:].strip()
            continue
        if stripped.endswith("\\"):
            pending += stripped[:-1] + " "
            continue
        tokens = shlex.split(pending + stripped, comments=True)
        pending = ""
        if tokens:
            commands.append((section, tokens))
    return commands


def hatching_argv(tokens: list[str]) -> list[str] | None:
    """The arguments after ``hatching`` (None for another program)."""
    return tokens[1:] if tokens[0] in HATCHING else None


def subcommand(argv: list[str]) -> str:
    return next(a for a in argv if not a.startswith("-"))


def make_targets() -> set[str]:
    return set(re.findall(r"^([A-Za-z][\w-]*)\s*:(?!=)", (ROOT / "Makefile").read_text(), re.MULTILINE))


def environment() -> dict:
    """This checkout's package first on the path of the subprocesses (whatever their working folder)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    env.setdefault("MPLBACKEND", "Agg")
    return env


def test_the_readme_is_short_and_every_command_in_it_is_recognised():
    assert len(README.read_text().splitlines()) <= 250
    commands = readme_commands()
    assert any(t[0] == "make" for _, t in commands) and any(hatching_argv(t) for _, t in commands)
    subcommands = cli.build_parser()._subparsers._group_actions[0].choices
    for _, tokens in commands:
        if tokens[0] == "make":
            continue
        argv = hatching_argv(tokens)
        assert argv is not None, f"README command not recognised (not make or hatching): {shlex.join(tokens)}"
        assert subcommand(argv) in subcommands, f"README: unknown subcommand in {shlex.join(tokens)}"


def test_the_readmes_make_targets_exist():
    targets = make_targets()
    for _, tokens in readme_commands():
        if tokens[0] == "make":
            named = [t for t in tokens[1:] if "=" not in t and not t.startswith("-")]
            assert named and set(named) <= targets, f"{shlex.join(tokens)}: Makefile targets {sorted(targets)}"


def test_every_readme_hatching_command_parses_and_answers_help():
    """Every command line parses (in this process: nothing runs), and for each subcommand used, its first
    README command line with ``--help`` exits with 0 (python -m hatching_fenicsx, a process each)."""
    argvs = [argv for _, tokens in readme_commands() if (argv := hatching_argv(tokens)) is not None]
    parser = cli.build_parser()
    for argv in argvs:
        args = parser.parse_args(argv[:_redirect(argv)])
        assert args.command == subcommand(argv)
    first = list({subcommand(argv): argv for argv in reversed(argvs)}.values())  # one per subcommand
    procs = [subprocess.Popen([sys.executable, "-m", "hatching_fenicsx", *argv[:_redirect(argv)], "--help"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=environment())
             for argv in first]
    for argv, proc in zip(first, procs):
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0 and f"usage: hatching {subcommand(argv)}" in out, (argv, err)


def _redirect(argv: list[str]) -> int:
    """Where a shell redirection ``> FILE`` starts in argv (len(argv) if none)."""
    return argv.index(">") if ">" in argv else len(argv)


def test_the_quick_start_runs_as_written(tmp_path):
    """The quick start's commands in order in tmp_path (runs on the coarse mesh to V/V0 = 1.1), each exit 0
    with the files it says it writes; nothing is written into the checkout."""
    quick = [t for section, t in readme_commands() if section == "Quick start" and hatching_argv(t) is not None]
    assert quick, "README: no hatching command in the Quick start section"
    before = sorted(p.name for p in ROOT.iterdir())
    for tokens in quick:
        argv = hatching_argv(tokens)
        command, redirect = subcommand(argv), _redirect(argv)
        assert command in CHEAP, f"quick start: {command} is too costly for this test: {shlex.join(tokens)}"
        if command == "render" and importlib.util.find_spec("pyvista") is None:
            continue  # the extra 'view' is not installed: the command's parse and --help are checked above
        run_argv = argv[:redirect]
        if command in ("run", "mesh"):
            assert "--out" in run_argv, \
                f"quick start: give --out (the default results/NAME-<hash> cannot be named by later steps): {tokens}"
            run_argv += COARSE + (UNTIL if command == "run" else [])
        done = subprocess.run([sys.executable, "-m", "hatching_fenicsx", *run_argv], cwd=tmp_path,
                              capture_output=True, text=True, env=environment(), timeout=300)
        assert done.returncode == 0, f"{shlex.join(tokens)}:\n{done.stdout}\n{done.stderr}"
        if redirect < len(argv):
            (tmp_path / argv[redirect + 1]).write_text(done.stdout)
        _check_outputs(tmp_path, command, run_argv, done.stdout)
    assert sorted(p.name for p in ROOT.iterdir()) == before


def _check_outputs(tmp_path: Path, command: str, argv: list[str], stdout: str) -> None:
    """What each quick-start command says it writes is there."""
    option = lambda name, default=None: argv[argv.index(name) + 1] if name in argv else default  # noqa: E731
    if command == "presets":
        assert all(f"case{i}" in stdout for i in range(1, 7))
    elif command == "show":
        assert tomllib.loads(stdout)["name"] == subcommand(argv[1:])
    elif command == "run":
        out = tmp_path / option("--out")
        assert all((out / f).is_file() for f in ("config.toml", "history.csv", "summary.json", "pv.png"))
        assert (out / "fields.bp").is_dir()
    elif command == "render":
        run = tmp_path / subcommand(argv[1:])
        picture = option("--out", run / ("render_cut.png" if "--cut" in argv else "render.png"))
        assert (tmp_path / picture).stat().st_size > 0
    elif command == "plot":
        assert (tmp_path / option("--out", "pv.png")).stat().st_size > 0


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def _anchors(page: Path) -> set[str]:
    return {_slug(line.lstrip("#")) for line in page.read_text().splitlines() if line.startswith("#")}


@pytest.mark.parametrize("page", ["README.md", "docs/usage.md", "docs/benchmarks.md", "docs/verification.md",
                                  "docs/demos.md"])
def test_links_resolve(page):
    """Every relative link and picture of the page names an existing file (and heading, after a #)."""
    path = ROOT / page
    links = re.findall(r"\]\(([^)\s]+)\)", path.read_text())
    assert links
    for link in links:
        if re.match(r"[a-z]+://", link):
            continue
        target, _, anchor = link.partition("#")
        file = (path.parent / target).resolve() if target else path
        assert file.is_file(), f"{page}: link {link} names no file"
        if anchor:
            assert anchor in _anchors(file), f"{page}: link {link}: no such heading in {target or page}"


def test_the_readme_links_to_the_docs_pages():
    linked = {Path(link).name for link in re.findall(r"\]\(docs/([^)#\s]+)", README.read_text())}
    assert set(DOCS_PAGES) <= linked, sorted(set(DOCS_PAGES) - linked)
