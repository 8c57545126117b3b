"""Every number the README quotes is read from results/ here: a change that moves one fails until the README follows.

Run ``python tests/test_readme.py`` to print the sentences as results/ has them now.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "results"


def _summary(alias: str) -> dict:
    return json.loads((RESULTS / alias / "summary.json").read_text())


def _bench() -> dict:
    return json.loads((RESULTS / "bench.json").read_text())


def _row(rows, problem, transcription=None) -> dict:
    return next(r for r in rows if r["problem"] == problem and (transcription is None or r.get("transcription") == transcription))


def fragments() -> dict[str, str]:
    """What the README says, each built from the result it reports."""
    bench = _bench()
    fig14 = _row(bench["stabilization"], "fig14")
    # collocation's rows (rows from before the reduced space have no transcription: they are collocation's)
    scale = {r["N"]: r for r in json.loads((RESULTS / "scaling.json").read_text())["rows"] if r.get("transcription", "collocation") == "collocation"}
    reduced = {r["N"]: r for r in json.loads((RESULTS / "scaling.json").read_text())["rows"] if r.get("transcription") == "single-shooting"}
    peer = {r["transcription"]: r for r in bench["peer"]["rows"]}
    fig5, fig11, fig13, fig13s = (_summary(a) for a in ("fig5", "fig11", "fig13", "fig13-sum"))
    c, m = peer["collocation"], peer["multiple-shooting"]
    closed = {r["variant"]: r for r in json.loads((RESULTS / "fig12-mpc" / "comparison.json").read_text())["variants"]}
    quick = bench["quick_look"]
    # what --all adds to the quick look: the herds, the gates and multiple shooting of every guidance problem but fig7 (already in it)
    more = sum(r["total_s"] for r in bench["stabilization"] + bench.get("world", []) if r["problem"] in ("fig14", "fig15", "gate", "gate-16"))
    more += sum(r["total_s"] for r in bench["guidance"] if r["transcription"] == "multiple-shooting" and r["problem"] != "fig7")
    return {
        "bench quick look": (f"this quick look took {round(quick['wall_s'], -1):.0f} s on {quick['cpus']} cores at a load average of "
                             f"{round(sum(quick['load_average']) / len(quick['load_average'])):.0f} (results/bench.json's `quick_look`), less on a quiet machine"),
        "bench all": f"whose solves alone take {round(more, -1):.0f} s more in results/bench.json",
        "fig14 time": f"solves in well under a minute ({fig14['total_s']:.0f} s on 2 cores",
        "fig7 time": f"solves in under a second ({_row(bench['guidance'], 'fig7', 'collocation')['total_s']:.2f} s, `gbr bench`)",
        "fig7 iterations": f"(Figure 7: {_summary('fig7')['iterations']}, `results/fig7`)",
        "scale": f"N = 16 evaders in {scale[16]['total_s']:.0f} s, N = 32 in {scale[32]['total_s'] / 60:.1f} min",
        "reduced": (f"solves N = 16 in {reduced[16]['total_s']:.0f} s, N = 32 in {reduced[32]['total_s']:.0f} s, N = 64 in "
                    f"{reduced[64]['total_s']:.0f} s and N = 128 in {reduced[128]['total_s']:.0f} s (peak memory {reduced[128]['peak_gb']:.2f} GB), "
                    f"each to IPOPT's full tolerance (Solve_Succeeded)"
                    f"{'' if all(reduced[n]['status'] == 'Solve_Succeeded' for n in (16, 32, 64, 128)) else ' (the status moved)'}"),
        "reduced verified": (f"{'every row verified' if all(reduced[n]['verified'] for n in (16, 32, 64, 128)) else 'NOT every row verified'} "
                             f"(the largest re-simulation gap {max(reduced[n]['max_position_error'] for n in (16, 32, 64, 128)):.1e}, at N = "
                             f"{max((16, 32, 64, 128), key=lambda n: reduced[n]['max_position_error'])}); with the verification each row took at most "
                             f"{max(reduced[n]['wall_s'] for n in (16, 32, 64, 128)):.0f} s"),
        "reduced evaluation": f"({reduced[64]['evaluation_ms']:.1f} ms per evaluation at N = 64)",
        "reduced 256": (f"N = 256 was attempted and is {'solved' if reduced[256]['verified'] else 'not solved'}: {reduced[256]['status']} after "
                        f"{reduced[256]['iterations']} iterations"),
        "peer": (f"rockit takes {c['total_s']:.1f} s by collocation and {m['total_s']:.1f} s by multiple shooting,\n"
                 f"against gbr's {c['gbr_total_s']:.2f} s and {m['gbr_total_s']:.2f} s ({c['rockit_over_gbr']:.0f}× and {m['rockit_over_gbr']:.0f}×)"),
        "fig5": f"κc ≈ {fig5['fit']['kappa_c']:.4f}, t_f ≈ {fig5['fit']['final_time']:.3f}",
        "fig11": f"gives {fig11['final_error']:.4f} and {fig11['running_unweighted']:.1f} against the paper's",
        "fig13-sum": f"error {fig13s['final_error']:.6f} and running {fig13s['running_unweighted']:.2f} against the paper's",
        "fig13": f"(`fig13`) is {fig13['final_error']:.1e} and {fig13['running_unweighted']:.2f}",
        "fig12-mpc": f"the open-loop plan ends {closed['open loop']['miss']:.1f} from the target, the loop within {closed['MPC']['miss']:.0e} of it",
    }


def test_gbr_bench_help_quotes_the_quick_look_as_measured():
    """gbr bench --help's promise is results/bench.json's measurement of the quick look (the same rounding as the README's)."""
    from problems.app.cli import QUICK_LOOK, QUICK_LOOK_TEXT, build_parser

    quick = _bench()["quick_look"]
    assert QUICK_LOOK == {"seconds": round(quick["wall_s"], -1), "cores": quick["cpus"],
                          "load_average": round(sum(quick["load_average"]) / len(quick["load_average"]))}
    bench = next(a for a in build_parser()._subparsers._group_actions).choices["bench"]
    assert " ".join(QUICK_LOOK_TEXT.split()) in " ".join(bench.format_help().split())


def test_the_quick_look_records_its_duration_and_other_runs_keep_it(tmp_path, monkeypatch, capsys):
    """bench.json's quick_look (what the promise above quotes) is written by the quick look alone; --only and --all runs
    keep the last one (nothing is solved here: the children are stubbed)."""
    import problems.app.benchmark as bench
    import problems.app.peer as peer
    from problems.app.cli import main

    def fake(spec_dict, repeats, wall_limit, peer=None, blas="numpy"):
        return {"status": "Solve_Succeeded", "success": True, "verified": True, "iterations": 1, "cost": {"total": 0.1}, "J": 0.1, "build_s": 0.1,
                "warm_start_s": 0.0, "solve_s": 0.1, "total_s": 0.2, "peak_gb": 0.1, "runs": 1, "blas": False, "max_interval_error": 0.0}

    monkeypatch.setattr(bench, "_timed", fake)
    monkeypatch.setattr(peer, "rockit_available", lambda: False)
    assert main(["bench", "--only", "fig7", "--out", str(tmp_path)]) == 0
    assert "quick_look" not in json.loads((tmp_path / "bench.json").read_text())
    assert main(["bench", "--out", str(tmp_path)]) == 0
    quick = json.loads((tmp_path / "bench.json").read_text())["quick_look"]
    assert set(quick) == {"wall_s", "measured", "cpus", "load_average"} and quick["wall_s"] > 0 and len(quick["load_average"]) == 2
    for argv in (["--only", "fig9a"], ["--all"], ["--repeats", "2", "--only", "fig7"]):
        assert main(["bench", *argv, "--out", str(tmp_path)]) == 0
        assert json.loads((tmp_path / "bench.json").read_text())["quick_look"] == quick, argv
    capsys.readouterr()


def test_the_readme_quotes_results_as_they_are():
    readme = " ".join((ROOT / "README.md").read_text().split())  # line breaks and indentation do not count
    missing = {name: text for name, text in fragments().items() if " ".join(text.split()) not in readme}
    assert not missing, f"README.md does not say (results/ has moved?): {missing}"


if __name__ == "__main__":
    for name, text in fragments().items():
        print(f"{name}: {text}")


def test_the_readmes_python_example_runs_and_plots(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    text = (ROOT / "README.md").read_text()
    start = text.index("```python", text.index("From Python")) + len("```python")
    code = text[start:text.index("```", start)]
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md", "exec"), {})
    assert (tmp_path / "fig7.png").stat().st_size > 10_000


def test_results_notes_read_their_numbers_from_the_summaries():
    """results/README.md's prose takes every number it cites from a summary.json that gbr reproduce writes."""
    from problems import catalog
    from problems.app import results_notes, results_readme

    summaries = results_readme.read_summaries(RESULTS)  # each summary.json, and a study written beside it (fig19's readings.json)
    notes = catalog.notes()
    for alias, text in notes.items():
        cited = {m.group(1) for m in results_notes.PLACEHOLDER.finditer(text)}
        assert cited <= set(catalog.aliases()), (alias, cited - set(catalog.aliases()))
        filled = results_notes.note(alias, results_notes.with_readings(summaries))
        assert "not in this run" not in filled, (alias, filled)
    # a placeholder that names a missing number says so instead of inventing one
    assert "not in this run" in results_notes.note("fig4", {})


def test_results_readme_rebuilds_byte_for_byte_from_the_committed_results():
    """The known answer of the README's assembly: results/ holds every summary, bench.json, scaling.json, the sweeps'
    tables and the comparisons' comparison.json that gbr reproduce read when it wrote results/README.md."""
    from problems.app import results_readme

    assert results_readme.text(RESULTS, results_readme.read_summaries(RESULTS)) == (RESULTS / "README.md").read_text()


def test_gbr_reproduce_writes_that_readme_from_the_folder_it_finds(tmp_path, capsys):
    """gbr reproduce --only fig2 (the kernels' plot: no solve) into a copy of results/'s summaries, bench and scale files,
    sweep tables and comparisons rewrites README.md byte for byte: the running and the assembly are wired as before."""
    import shutil

    from problems.app.reproduce import reproduce

    # results/'s ownership marker too: gbr reproduce writes only into a reproduce tree of its own (or a new folder)
    for path in [*RESULTS.glob("*/summary.json"), *RESULTS.glob("*/readings.json"), *RESULTS.glob("*/comparison.json"), RESULTS / "bench.json", RESULTS / "scaling.json",
                 *RESULTS.glob("sweeps/**/table.csv"), RESULTS / ".gbr-output.json"]:
        target = tmp_path / path.relative_to(RESULTS)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(path, target)
    assert reproduce(tmp_path, only=["fig2"]) == 0
    assert (tmp_path / "README.md").read_text() == (RESULTS / "README.md").read_text()
    assert (tmp_path / "index.json").read_text() == (RESULTS / "index.json").read_text()
    assert (tmp_path / "fig2" / "kernels.png").is_file()
    capsys.readouterr()


def test_every_note_is_data_a_built_package_carries(tmp_path):
    """The notes are problems/notes/<alias>.md, one per experiment that has one, and the package as setuptools builds it
    (what a wheel holds: its build_py) finds every one of them, away from the source tree."""
    import shutil
    import subprocess
    import sys

    from problems import catalog

    files = sorted(p.stem for p in (ROOT / "problems" / "notes").iterdir())
    assert files and set(files) <= set(catalog.aliases())  # every file is an experiment's note
    assert sorted(catalog.notes()) == files
    source = tmp_path / "source"
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, source / name)
    for package in ("models", "ocp", "problems"):
        shutil.copytree(ROOT / package, source / package, ignore=shutil.ignore_patterns("__pycache__"))
    build = subprocess.run([sys.executable, "-c", "import setuptools; setuptools.setup()", "-q", "build_py", "--build-lib", str(tmp_path / "lib")],
                           cwd=source, capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stderr
    script = "import json; from problems import catalog; print(catalog.__file__); print(json.dumps(catalog.notes()))"
    run = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, timeout=300,
                         env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(tmp_path / "lib")})
    assert run.returncode == 0, run.stderr
    where, found = run.stdout.splitlines()
    assert where.startswith(str(tmp_path / "lib")) and json.loads(found) == catalog.notes()


def test_the_notes_readings_of_the_switching_structure_and_the_printed_cost():
    from problems.app import results_notes

    fig9a = {"final_time": 10.0, "arcs": {"kappa_p": [[[0.0, 1.5, "between"], [1.5, 10.0, "upper"]], [[0.0, 10.0, "upper"]]]}}
    fig11 = {"arcs": {"kappa_p": [[[0.0, 2.0, "upper"], [2.0, 3.0, "lower"], [3.0, 5.0, "upper"], [5.0, 6.0, "between"], [6.0, 8.5, "lower"],
                                   [8.5, 9.0, "upper"]]]}}
    fig13 = {"cost": {"total": 20.0}}
    fig13_sum = {"size": "4x1", "running_unweighted": 10.0, "cost": {"evaders": 10.0, "running": 4.0, "state": 8.0, "total": 22.0},
                 "cost_as_printed": {"evaders": 10.0, "running": 1.0, "state": 2.5, "total": 13.5}}
    fig8b = {"objective": {"delta_running": 0.001, "delta_time": 0.01}, "paper": {"running_unweighted": 5.0, "final_time": 7.0},
             "cost": {"total": 0.07}}
    r = results_notes.readings({"fig8b": fig8b, "fig9a": fig9a, "fig11": fig11, "fig13": fig13, "fig13-sum": fig13_sum})
    assert r["fig8b"] == {"paper_cost_at_least": pytest.approx(0.075), "than_ours": "more than"}
    assert r["fig9a"] == {"pursuit_on_0_3": [0.5, 1.0], "pursuit_on": [0.85, 1.0]}
    assert r["fig11"] == {"longest_release": [6.0, 8.5]}  # the longest arc at kappa_p = 0
    # fig13-sum's trajectory priced by the printed cost is its summary's cost_as_printed (the state term is not the summed one
    # divided by M: only the drivers' part of it is summed, tests/test_stabilization.py prices it independently)
    assert r["fig13-sum"] == {"printed_cost": {"evaders": 10.0, "running": 1.0, "state": 2.5, "total": 13.5, "over_fig13": 13.5 / 20.0 - 1.0},
                              "running_summed": 40.0}
    # list entries are read by index; an index past the end is a missing number, said as such
    summaries = {"fig8a": {"mean_controls": {"kappa_c": [-0.2, 0.1]}}}
    assert "-0.200 and +0.100" in results_notes.fill("{fig8a.mean_controls.kappa_c.0:+.3f} and {fig8a.mean_controls.kappa_c.1:+.3f}", summaries)
    assert "not in this run" in results_notes.fill("{fig8a.mean_controls.kappa_c.2:+.3f}", summaries)


def test_results_readme_lists_each_experiments_local_optima():
    from problems.app import results_readme

    starts = [{"start": {"kind": "constant"}, "J": 0.9796, "success": True}, {"start": {"kind": "feedback"}, "J": 1.0692, "success": True},
              {"start": {"kind": "off-bang-off"}, "J": None, "success": False, "status": "Maximum_Iterations_Exceeded"},
              {"start": {"kind": "off-bang-off"}, "J": None, "success": False, "status": "error: off-bang-off warm start: turns = 2, ..."},
              {"start": {"kind": "constant"}, "J": 0.97960000001, "success": True},
              {"start": {"kind": "feedback"}, "J": 0.5, "success": True, "verified": False}]
    lines = results_readme.local_optima({"fig10b": {"warm_start": {"kind": "multi-start", "starts": starts, "chosen": 0}},
                               "fig7": {"warm_start": {"kind": "constant"}}})
    rows = [line for line in lines if line.startswith("| fig")]
    # one optimum counted once; a start that raised is an error, not a failure to converge; fig7 was not multi-started
    assert rows == ["| fig10b | 6 | 1 | 1 | 0.5*, 0.9796, 1.0692 | 0.9796 | 0 (constant) |"]  # the best is the chosen (verified) one
    assert results_readme.local_optima({}) == []


def test_results_readme_summarises_the_seed_studies(tmp_path):
    from problems.app import results_readme

    folder = tmp_path / "sweeps" / "fig18-seeds"
    folder.mkdir(parents=True)
    rows = ["agents.evaders.seed,status,t_radius_exceeds"] + [f"{k},done,{t}" for k, t in enumerate((4.0, 5.0, 6.0, 7.0, 8.0))] + ["5,done,", "6,failed,"]
    (folder / "table.csv").write_text("\n".join(rows) + "\n")
    text = results_readme.seed_studies(tmp_path)
    assert "| fig18-seeds | 6 of 7 | first time the herd radius passes 0.3 | 5 | 6 [4.5, 7.5] | ≈ 5 |" in text
    assert results_readme.seed_studies(tmp_path / "nothing") == ""


def test_results_readme_sections_of_the_fixed_time_and_bound_sweeps(tmp_path):
    from problems import sweeps
    from problems.app import results_readme

    fixed = tmp_path / "sweeps" / "fig10b-tf"
    fixed.mkdir(parents=True)
    (fixed / "table.csv").write_text("horizon.final_time,key,status,J,miss,verified\n8.0,a,done,0.9809,0.1,true\n5.5,b,done,4.2,2.0,true\n"
                                     "4.5,c,not converged,,,\n")
    text = results_readme.fixed_time_sweep(tmp_path)
    rows = [line for line in text.splitlines() if line.startswith("| 4") or line.startswith("| 5") or line.startswith("| 8")]
    assert rows == ["| 4.5 | not converged | – | – | – |", "| 5.5 | done | 4.2 | 2 | true |", "| 8 | done | 0.9809 | 0.1 | true |"]
    assert "The least J on the grid: 0.9809 at t_f = 8." in text
    for alias in sweeps.TF_BOUND_EXPERIMENTS[:2]:
        part = tmp_path / "sweeps" / "tf-bound" / alias
        part.mkdir(parents=True)
        (part / "table.csv").write_text("horizon.bounds.1,key,status,final_time,running_unweighted\n15.0,a,done,15.0,4.0\n12.0,b,done,11.5,5.0\n")
    rows = [line for line in results_readme.bound_sweep(tmp_path).splitlines() if line.startswith("| fig")]
    first, second = sweeps.TF_BOUND_EXPERIMENTS[:2]
    assert rows == [f"| {first} | 12 | 11.5 | no | 5 | done |", f"| {first} | 15 | 15 | yes | 4 | done |",
                    f"| {second} | 12 | 11.5 | no | 5 | done |", f"| {second} | 15 | 15 | yes | 4 | done |"]
    assert results_readme.fixed_time_sweep(tmp_path / "none") == "" and results_readme.bound_sweep(tmp_path / "none") == ""
    # both sweeps are named, run by `gbr reproduce --sweeps`, and cover the experiments the notes cite
    assert {"fig10b-tf", "tf-bound"} <= set(sweeps.REPRODUCE) and set(sweeps.get("tf-bound")["parts"]) == set(sweeps.TF_BOUND_EXPERIMENTS)


# --------------------------------------------------------------------------- the tour, as a newcomer follows it

# The README's sections whose bash blocks a newcomer runs line by line.
TOUR_SECTIONS = ("## A five-minute tour", "## Closed loop")
# The tour's commands that take seconds: run for real. The others (solves, MPC, animations) are only parsed.
FAST = ("list", "show", "analyze", "simulate")


def tour() -> list[tuple[str, str]]:
    """``(command line, its comment)`` for each command of the tour's bash blocks (``a; b`` is two commands)."""
    text = (ROOT / "README.md").read_text()
    found = []
    for heading in TOUR_SECTIONS:
        block = text.index("```bash", text.index("\n" + heading)) + len("```bash")
        for line in text[block:text.index("```", block)].splitlines():
            command, _, comment = line.partition("#")
            found += [(part.strip(), comment.strip()) for part in command.split(";") if part.strip()]
    return found


def _writes_and_reads(line: str):
    """What a tour command writes and reads, by the CLI's own rules (its parser, its default folders), without running it:
    ``(argv, written path or None, read paths)``."""
    import shlex

    from problems.app.cli import build_parser, default_out
    from problems.app.runner import load_spec, method_overrides

    words = shlex.split(line)
    assert words[0] == "gbr", line
    redirect = words.index(">") if ">" in words else None
    argv = words[1:redirect]
    if redirect is not None:
        return argv, Path(words[redirect + 1]), []
    args = build_parser().parse_args(argv)
    if args.command == "animate":
        return argv, None, [Path(args.result)]
    if args.command in ("solve", "simulate", "mpc", "compare"):
        reads = [Path(args.problem)] if args.problem.endswith(".toml") else []
        spec = None if args.command == "compare" else load_spec(args.problem, method_overrides(args))
        return argv, Path(args.out) if args.out else default_out(args, spec), reads
    return argv, None, []


def test_the_readme_tour_reads_what_it_wrote_and_its_quick_commands_run(tmp_path, monkeypatch, capfd):
    """Every file or folder a tour line reads is what an earlier line writes (gbr animate out/fig7-K40-mpc after
    gbr mpc fig7 --intervals 40), every "-> folder" comment is the folder its command writes, and the commands that take
    seconds run, in a fresh folder, writing where the rule says."""
    from problems.app.cli import main

    monkeypatch.chdir(tmp_path)
    lines = tour()
    assert [line for line, _ in lines if line.startswith("gbr mpc ") or line.startswith("gbr animate ")]  # the tour's closed loop is in
    written = set()
    for line, comment in lines:
        argv, writes, reads = _writes_and_reads(line)
        unread = [str(p) for p in reads if p not in written]
        assert not unread, f"README tour: `{line}` reads {unread}, which no earlier line writes (they write {sorted(map(str, written))})"
        if "-> " in comment and writes is not None:
            said = comment.split("-> ")[1].split()[0].rstrip(":,")
            assert Path(said) == writes, f"README tour: `{line}` says it writes {said}; it writes {writes}"
        if argv[0] in FAST:
            code = main(argv)
            out = capfd.readouterr().out
            assert code == 0, (line, capfd.readouterr().err)
            if writes is not None and ">" in line:
                writes.write_text(out)
            elif writes is not None:
                assert (writes / "trajectory.csv").is_file() and (writes / "summary.json").is_file(), line
        if writes is not None:
            written.add(writes)
    assert (tmp_path / "my.toml").is_file() and (tmp_path / "out" / "fig18" / "herd.png").is_file()


def test_the_world_sections_python_example_runs():
    """README's "Herding in a world": its Python example solves, keeps the driver's speed and the pond, prices the effort."""
    text = (ROOT / "README.md").read_text()
    section = text.index("## Herding in a world")
    start = text.index("```python", section) + len("```python")
    code = text[start:text.index("```", start)]
    scope = {}
    exec(compile(code, "README.md", "exec"), scope)
    sol = scope["sol"]
    assert sol.verified and sol.cost["effort"] > 0 and sol.verification["constraints"]["pond"]["largest"] <= 1e-3
    speeds = sol.layout.driver_velocities(sol.states)[:, 0]
    assert np.max(np.linalg.norm(speeds, axis=1)) <= 2.0 + 1e-6
    assert sol.final_time > scope["ocp"].solve(scope["fig7"]).final_time


def test_the_world_sections_toml_example_is_a_valid_world():
    from problems import parse

    text = (ROOT / "README.md").read_text()
    section = text.index("## Herding in a world")
    start = text.index("```toml", section) + len("```toml")
    world = text[start:text.index("```", start)]
    spec = parse(catalog_fig7_text() + world)
    w = spec.world()
    assert [o.name for o in w.keep_outs] == ["obstacle-1", "fence-1"] and w.obstacles[0].shape.radius == 0.3


def catalog_fig7_text() -> str:
    from problems import catalog, dumps

    return dumps(catalog.get("fig7"))


def test_results_readme_has_a_section_for_the_scenarios_in_a_world(tmp_path):
    """The scenarios with a [world] are tabled apart from the paper's, each constraint's largest value and multiplier beside
    its solve, and their notes follow them there (not among the differences from the paper); an optimum against its
    feedback law gets its own table."""
    from problems import catalog
    from problems.app import results_readme

    pond = {"name": "obstacle", "size": "1x1", "kind": "guidance", "status": "Solve_Succeeded", "verified": True, "success": True,
            "cost": {"total": 0.082}, "final_time": 7.58, "iterations": 21, "seconds": {"solve": 1.0, "build": 0.5},
            "world": {"obstacles": [{"kind": "circle"}], "fences": []},
            "verification": {"resimulated": {"cost": {"total": 0.0821}, "miss": 0.001},
                             "constraints": {"obstacle-1": {"largest": -2e-6, "time": 3.1, "multiplier": 0.7}}}}
    text = results_readme.world({"obstacle": pond, "fig7": {"name": "fig7", "cost": {"total": 0.077}}})
    assert text.startswith("## Herding in a world") and "| obstacle | 1x1 | Solve_Succeeded | yes | 0.082 | 0.0821 | 7.58 |" in text
    assert "obstacle-1: -2e-06 (0.7)" in text and "fig7 |" not in text
    assert results_readme.world({"fig7": {"name": "fig7"}}) == ""
    row = {"variant": "optimal", "status": "Solve_Succeeded", "J": 1.5, "final_time": 9.0, "time_to_target": 8.9, "max_herd_radius": 0.3,
           "miss": 0.2, "iterations": 80, "seconds": 30.0}
    folder = tmp_path / next(iter(catalog.HELD))
    folder.mkdir()
    (folder / "comparison.json").write_text(json.dumps({"variants": [row]}))
    assert f"| {folder.name} | optimal | Solve_Succeeded | 1.5 | 9 | 8.9 | 0.3 |" in results_readme.held(tmp_path)
