"""The command line: contracts of docs/outputs.md, exit codes, round trips."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from problems import catalog
from problems.app.cli import main
from problems.tomlfile import parse

SUMMARY_KEYS = {
    "name", "success", "status", "method", "final_time", "cost", "running_unweighted", "miss", "reached",
    "reach_tolerance", "final_error", "objective", "iterations", "seconds", "evaders_final", "drivers_final", "verification",
}


@pytest.mark.parametrize("alias", catalog.aliases())
def test_show_parses_back_into_the_same_problem(alias, capsys):
    assert main(["show", alias]) == 0
    text = capsys.readouterr().out
    assert parse(text) == catalog.get(alias)


@pytest.fixture(scope="module")
def fig7_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("fig7")
    assert main(["solve", "fig7", "--out", str(out), "--quiet"]) == 0
    return out


def test_solve_writes_the_contracted_files(fig7_out):
    header = (fig7_out / "trajectory.csv").read_text().splitlines()[0]
    assert header == "t,driver1_x,driver1_y,driver1_vx,driver1_vy,evader1_x,evader1_y,evader1_vx,evader1_vy,kappa_p1,kappa_c1"
    summary = json.loads((fig7_out / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(summary)
    assert set(summary["cost"]) == {"total", "terminal", "running", "time"}
    assert summary["method"]["transcription"] == "collocation" and {"intervals", "degree", "scheme"} <= set(summary["method"])
    assert set(summary["seconds"]) >= {"build", "solve"}
    assert summary["solver"]["ipopt_defaults"]["theta_max_fact"] == 1.0 and summary["solver"]["tol"] == 1e-8
    # the paper's "final position error": the terminal term of OCP0, from the evaders' final positions
    final = np.array(summary["evaders_final"]) - [-1.0, 1.0]
    assert summary["final_error"] == pytest.approx(np.mean(np.sum(final**2, axis=1)), rel=1e-12)
    assert summary["final_error"] == pytest.approx(summary["cost"]["terminal"], rel=1e-9)
    assert summary["objective"] == {"kind": "guidance", "target": [-1.0, 1.0], "delta_running": 0.001, "delta_time": 0.01, "driver_terms": "mean"}
    from ocp import blas

    assert summary["solver"]["blas"] is blas.status()["active"]  # the CLI ran in this process
    assert list(summary) == sorted(summary)  # stable, sorted keys
    assert (fig7_out / "trajectory.png").stat().st_size > 10_000


def test_csv_last_row_and_cost_recomputed_from_it(fig7_out):
    data = np.genfromtxt(fig7_out / "trajectory.csv", delimiter=",", names=True)
    summary = json.loads((fig7_out / "summary.json").read_text())
    assert len(data) == summary["method"]["intervals"] + 1
    last = data[-1]
    assert [last["evader1_x"], last["evader1_y"]] == pytest.approx(summary["evaders_final"][0], abs=1e-12)
    t, kc = data["t"], data["kappa_c1"]
    running = np.sum(np.diff(t) * kc[:-1] ** 2)
    terminal = (last["evader1_x"] + 1.0) ** 2 + (last["evader1_y"] - 1.0) ** 2
    J = terminal + 0.001 * running + 0.01 * t[-1]
    assert J == pytest.approx(summary["cost"]["total"], rel=1e-9)
    assert summary["verification"]["max_position_error"] < 1e-4


def test_csv_reads_with_pandas_when_installed(fig7_out):
    pd = pytest.importorskip("pandas")
    frame = pd.read_csv(fig7_out / "trajectory.csv")
    assert list(frame.columns)[0] == "t" and len(frame) == 101


def test_exit_2_for_unknown_problem_and_bad_file(tmp_path, capsys):
    assert main(["solve", "fig77"]) == 2
    assert "fig7" in capsys.readouterr().err  # did you mean
    assert main(["solve", "fig8"]) == 2
    assert "fig8a" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    main(["show", "fig7"])
    text = capsys.readouterr().out.replace("delta_time =", "delta_tme =")
    bad.write_text(text)
    assert main(["solve", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "delta_tme" in err and "delta_time" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_exit_3_when_the_solver_does_not_converge(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["solve", "fig7", "--max-iter", "1", "--out", str(out), "--no-plot", "--quiet"]) == 3
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success"] is False
    assert summary["status"] == "Maximum_Iterations_Exceeded"
    assert (out / "trajectory.csv").exists()
    assert "did not converge" in capsys.readouterr().err


def test_simulate_fig3_lands_on_the_target(tmp_path):
    out = tmp_path / "fig3"
    assert main(["simulate", "fig3", "--out", str(out), "--no-plot", "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert np.linalg.norm(np.array(summary["evaders_final"][0]) - [-1.0, 1.0]) < 0.01
    offset = np.array(summary["evaders_final"][0]) - [-1.0, 1.0]
    assert summary["final_error"] == pytest.approx(offset @ offset, rel=1e-12) and summary["miss"] == pytest.approx(np.linalg.norm(offset))
    assert not {"cost", "objective", "method", "iterations"} & set(summary)  # nothing was optimised
    data = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True)
    assert 2.0 in data["t"] and 9.256 in data["t"]  # switching times are rows


@pytest.mark.slow
def test_compare_fig8_orders_the_variants(tmp_path):
    out = tmp_path / "cmp"
    assert main(["compare", "fig8", "--out", str(out), "--no-plot", "--quiet", "--method", "multiple-shooting", "--intervals", "40"]) == 0
    result = json.loads((out / "comparison.json").read_text())
    running, timed = result["variants"]
    assert running["variant"] == "running cost" and timed["variant"] == "minimum time"
    assert timed["final_time"] < running["final_time"]
    assert running["running_unweighted"] < timed["running_unweighted"]
    assert (out / "comparison.csv").read_text().startswith("variant,success,status,J")


def test_analyze_prints_the_section_2_radii(capsys):
    assert main(["analyze", "--kappa-c", "1", "--nu", "2"]) == 0
    out = capsys.readouterr().out
    assert "1.1547" in out and "1.58424" in out and "0.840168" in out
    from models.analysis import QUANTITIES

    lines = out.splitlines()
    assert len(lines) == 14 and all(QUANTITIES[line.split(":")[0].strip()] in line for line in lines)  # every number says what it is
    assert main(["analyze", "--kappa-c", "3", "--nu", "1"]) == 0
    assert "bound" in capsys.readouterr().out


# --------------------------------------------------------------------------- BLAS, waypoints


def _gbr(*argv, env=None):
    """``gbr ARGV`` in a fresh process (ocp.blas's state is per process); ``(returncode, stdout, stderr)``."""
    import os
    import subprocess
    import sys

    environment = {k: v for k, v in os.environ.items() if k != "GBR_BLAS"} | (env or {})
    run = subprocess.run([sys.executable, "-m", "problems.app.cli", *argv], capture_output=True, text=True, env=environment, timeout=600)
    return run.returncode, run.stdout, run.stderr


def test_blas_casadi_leaves_casadis_blas(tmp_path):
    out = tmp_path / "fig7"
    code, _, err = _gbr("--blas", "casadi", "solve", "fig7", "--no-plot", "--quiet", "--out", str(out))
    assert code == 0, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success"] and summary["solver"]["blas"] is False


def test_commands_that_do_not_solve_leave_the_blas_alone():
    import subprocess
    import sys

    script = ("from problems.app.cli import main; from ocp import blas; "
              "assert main(['list']) == 0 and main(['show', 'fig7']) == 0 and main(['analyze']) == 0; print(blas.status()['reason'])")
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip().splitlines()[-1] == "not activated"


def test_bad_input_to_a_solve_is_refused_before_the_blas_is_touched():
    import subprocess
    import sys

    script = ("from problems.app.cli import run_here; from ocp import blas; "
              "assert run_here(['solve', 'fig77']) == 2 and run_here(['solve', 'fig7', '--intervals', '-3']) == 2 "
              "and run_here(['mpc', 'fig8']) == 2; print(blas.status()['reason'])")
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip().splitlines()[-1] == "not activated" and run.stderr.count("gbr: error:") == 3


def test_blas_option_is_global_and_checked(capsys):
    assert main(["--blas", "mkl", "solve", "fig7"]) == 2
    err = capsys.readouterr().err
    assert "--blas" in err and len(err.splitlines()) == 1  # one line, no usage block


WAYPOINTS = """
name = "two-points"
[agents]
drivers = [[-3.0, 0.0]]
evaders = [[0.0, 0.0]]
[objective]
kind = "waypoints"
waypoints = [[3.0, 3.0], [4.5, 5.0]]
delta_running = 0.002
delta_time = 0.02
reach_tolerance = 0.1
[controls]
pursuit = [0.5, 1.0]
circumvention = [-4.0, 4.0]
[method]
intervals = 12
substeps = 3
[solver]
max_iter = 77
tol = 1e-6
options = { acceptable_tol = 1e-4 }
"""


class _Stop(Exception):
    pass


def test_a_waypoints_file_reaches_the_solver(tmp_path, monkeypatch):
    import ocp.waypoints

    seen = {}

    def fake(problem, method, solver, **rest):
        seen.update(problem=problem, method=method, solver=solver)
        raise _Stop

    monkeypatch.setattr(ocp.waypoints, "solve_waypoints", fake)
    path = tmp_path / "two-points.toml"
    path.write_text(WAYPOINTS)
    from types import SimpleNamespace

    from problems.app.runner import load_spec, run_solve

    # The runner in this process (main() would run it in a child, out of the monkeypatch's reach).
    args = SimpleNamespace(no_plot=True, quiet=True, max_iter=None, verbose=False)
    with pytest.raises(_Stop):
        run_solve(load_spec(str(path)), args, tmp_path / "o")
    problem, method, solver = seen["problem"], seen["method"], seen["solver"]
    assert problem.kind == "waypoints" and problem.waypoints.tolist() == [[3.0, 3.0], [4.5, 5.0]]
    assert (problem.delta_running, problem.delta_time, problem.reach_tolerance) == (0.002, 0.02, 0.1)
    assert problem.controls.pursuit == (0.5, 1.0) and problem.controls.circumvention == (-4.0, 4.0)
    assert (method.name, method.intervals, method.substeps) == ("multiple-shooting", 12, 3)
    assert (solver.max_iter, solver.tol, solver.options) == (77, 1e-6, {"acceptable_tol": 1e-4})
    # the command line's method options and --max-iter apply to a file too
    seen.clear()
    with pytest.raises(_Stop):
        run_solve(load_spec(str(path), {"intervals": 8, "transcription": "collocation"}),
                  SimpleNamespace(no_plot=True, quiet=True, max_iter=5, verbose=False), tmp_path / "o")
    assert (seen["method"].name, seen["method"].intervals, seen["solver"].max_iter) == ("collocation", 8, 5)


def test_waypoints_defaults_are_figure_4s():
    spec = catalog.get("fig4")  # no [method] table: 30 intervals per waypoint, multiple shooting
    assert spec["method"]["intervals"] == 30 and spec["method"]["transcription"] == "multiple-shooting"
    method = spec.method()
    assert (method.name, method.intervals, method.substeps) == ("multiple-shooting", 30, 4)
    problem = spec.problem()
    assert (problem.delta_running, problem.delta_time, problem.reach_tolerance) == (0.001, 0.01, 0.05)
    assert problem.controls.pursuit == (1.0, 1.0) and problem.controls.circumvention == (-5.0, 5.0)
    assert catalog.get("fig4", {"intervals": 40}).method().intervals == 40


# --------------------------------------------------------------------------- what a newcomer reads


RESULTS = Path(__file__).resolve().parent.parent / "results"


@pytest.mark.parametrize("name, kind", [("fig12-mpc", "stabilization"), ("fig18-mpc", "guidance")])
def test_a_comparisons_table_names_the_terms_of_its_own_kind(name, kind):
    """gbr compare's table: every row in words, J's terms those of the comparison's kind and only those."""
    from problems.app.compare import ROW_NAMES, _table

    data = json.loads((RESULTS / name / "comparison.json").read_text())
    labels = [line[:line.index("  ")] for line in _table(data["variants"], data["columns"]).splitlines()[1:]]
    terms = [label for label in labels if label.startswith("J: ")]
    assert terms == {"stabilization": ["J: running term", "J: evaders term", "J: state term"],
                     "guidance": ["J: terminal term", "J: running term", "J: time term"]}[kind]
    assert set(labels) <= set(ROW_NAMES.values()) and "J (total)" in labels  # no bare column names such as "evaders"


def test_list_shows_the_comparisons_and_cuts_titles_at_a_word(capsys):
    from problems.app.cli import LIST_WIDTH

    assert main(["list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert all(len(line) <= LIST_WIDTH for line in lines)
    rows = {line.split()[0]: line for line in lines[1:] if line and line.split()[0] in set(catalog.aliases()) | set(catalog.COMPARISONS)}
    for name in catalog.COMPARISONS:  # marked as what they are
        assert rows[name].split()[2] == "comparison", rows[name]
    entries = {e["alias"]: e["title"] for e in catalog.entries()}
    for alias, line in rows.items():
        if alias in entries and not line.endswith(entries[alias]):  # shortened: a prefix of the title ending at a word, then …
            assert line.endswith(" …"), line
            kept = line[:-2].split(None, 3)[3]
            assert entries[alias].startswith(kept) and entries[alias][len(kept)] == " ", line
    assert not rows["fig5-caption"].endswith(entries["fig5-caption"])  # the long title that used to be cut mid-word
    assert main(["list", "-v"]) == 0
    verbose = capsys.readouterr().out
    assert all(f"gbr compare {name}" in verbose for name in catalog.COMPARISONS)


@pytest.mark.parametrize("command", ["show", "solve", "mpc"])
def test_a_comparison_given_as_a_problem_points_at_gbr_compare(command, capfd):
    assert main([command, "fig12-mpc"]) == 2
    err = capfd.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "closed-loop comparison" in err and "`gbr compare fig12-mpc` runs it" in err, err


def test_each_commands_help_says_its_own_default_folder():
    """simulate takes no method options, so its --out help names none; mpc's and compare's name their own folders."""
    from problems.app.cli import build_parser

    parser = build_parser()
    helps = {name: action.choices[name].format_help() for action in parser._subparsers._group_actions for name in ("simulate", "mpc", "compare")}
    assert "method" not in helps["simulate"] and "K200" not in helps["simulate"] and "--intervals" not in helps["simulate"]
    assert "out/fig7-K40-mpc" in " ".join(helps["mpc"].split()) and "out/compare-fig8" in " ".join(helps["compare"].split())


def test_default_folders_follow_one_rule():
    from problems.app.cli import build_parser, default_out

    parser = build_parser()
    cases = [("solve fig7 --method multiple-shooting --intervals 200", "out/fig7-multiple-shooting-K200"), ("simulate fig18", "out/fig18"),
             ("mpc fig7 --intervals 40", "out/fig7-K40-mpc"), ("compare fig8", "out/compare-fig8")]
    for line, folder in cases:
        args = parser.parse_args(line.split())
        spec = None if args.command == "compare" else catalog.get(args.problem)
        assert default_out(args, spec) == Path(folder), line


def test_one_evader_mpc_says_nothing_of_a_herd():
    from problems.app.cli import _mpc_line

    summary = {"status": "closed loop: 70 steps, 0 failed", "cost": {"total": 0.07}, "final_time": 6.9, "miss": 0.01, "time_to_target": 6.8,
               "max_herd_radius": 0.0, "step_solve_seconds": {"median": 0.02, "max": 0.05}, "size": "1x1"}
    assert "herd" not in _mpc_line("fig7", summary)
    assert "herd radius <= 0.3" in _mpc_line("fig18", summary | {"size": "1x16", "max_herd_radius": 0.3})


def test_a_run_that_stops_at_arrival_says_what_arrival_is(capsys):
    """fig18 stops at its arrival yet is not reached: the closing line says what each means."""
    from types import SimpleNamespace

    from problems.app.cli import _print_summary

    summary = json.loads((RESULTS / "fig18" / "summary.json").read_text())
    _print_summary(SimpleNamespace(quiet=False), summary)
    line = capsys.readouterr().out
    assert (f"stopped at arrival (the barycenter's first pass within 0.05 of the target) at t = {summary['final_time']:.4g}, "
            "before the cap t = 25") in line
    assert "not reached (miss > the reach tolerance 0.05)" in line
    _print_summary(SimpleNamespace(quiet=False), summary | {"horizon": {"stop": "arrival", "cap": 25.0, "arrived": False}})
    assert "no arrival (the barycenter's first pass within 0.05 of the target) before the cap t = 25: ran to it" in capsys.readouterr().out

# --------------------------------------------------------------------------- what a command loads, one --debug

# Modules that mean the solver was loaded: CasADi itself, and the solve machinery above the settings.
SOLVER_MODULES = ("casadi", "ocp.engine", "ocp.entry", "ocp.transcription")


def _loaded_after(code: str) -> list:
    """The solver modules a fresh interpreter holds after ``code``."""
    import subprocess
    import sys
    from pathlib import Path

    probe = f"{code}\nimport sys\nprint([m for m in {SOLVER_MODULES!r} if m in sys.modules])"
    run = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, cwd=Path(__file__).resolve().parents[1])
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout.strip().splitlines()[-1].replace("'", '"'))


def test_checking_a_problem_file_loads_no_solver(tmp_path):
    from problems.tomlfile import dumps

    path = tmp_path / "mine.toml"
    path.write_text(dumps(catalog.get("fig12")))  # a guidance problem with [plant] and [mpc]: every table's defaults read
    text = repr(path.read_text())
    # one interpreter for the four ways in (a module any of them loads stays loaded: the list is of all four)
    assert _loaded_after(f"import problems, problems.spec, tomllib\nproblems.load({str(path)!r})\nproblems.parse({text})\n"
                         f"problems.from_dict(tomllib.loads({text}))\nproblems.spec.validate(tomllib.loads({text}))") == []


def test_help_and_show_load_no_solver():
    argvs = [["--help"], ["solve", "--help"], ["sweep", "--help"], ["mpc", "--help"], ["animate", "--help"], ["show", "fig7"]]
    code = f"from problems.app.cli import main\nfor argv in {argvs!r}:\n    try:\n        main(argv)\n    except SystemExit:\n        pass"
    assert _loaded_after(code) == []


def test_gbr_list_loads_no_solver():
    assert _loaded_after("from problems.app.cli import main; main(['list'])") == []


def test_one_debug_flag_before_or_after_the_command():
    from problems.app.cli import build_parser

    parser = build_parser()
    assert parser.parse_args(["--debug", "solve", "fig7"]).debug is True  # the command's parser no longer resets it
    assert parser.parse_args(["solve", "fig7", "--debug"]).debug is True
    assert parser.parse_args(["solve", "fig7"]).debug is False
    for command in (["list"], ["show", "fig7"], ["simulate", "fig3"], ["sweep", "--list"], ["animate", "out"], ["analyze"], ["bench"]):
        assert parser.parse_args(["--debug", *command]).debug is True and parser.parse_args(command).debug is False
