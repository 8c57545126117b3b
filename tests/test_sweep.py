"""``gbr sweep``: the sweep file format (problems.sweepfile), its points and keys, the runs' bookkeeping, the table.

The bookkeeping (tables, records, resume, retries, failures, interrupts) runs its points through
the in-process executor (:class:`problems.app.sweep_dask.InProcessExecutor`) with a stub in place
of the ``gbr`` child: a few lines of Python that write the summary.json a run would and exit with
the status the problem asks for, so that those tests cost no solver and no cluster.  One smoke
test runs real points on a real LocalCluster of two worker processes, one test a real ``gbr``
child (a solve that does not converge); both are skipped without Dask (``pip install -e ".[sweep]"``).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path
from types import SimpleNamespace

import pytest

from problems import sweepfile as sf
from problems.app import sweep as sw
from problems.app import sweep_dask, sweep_table, sweep_worker
from problems.app.cli import run_here
from problems.schema import ProblemFileError

ROOT = Path(__file__).resolve().parents[1]

# The stub of a point's gbr run: reads the point's problem.toml and writes what gbr would.
#   solver.max_iter = 0     -> "did not converge" on stderr, success false, exit 3
#   description = "slow"    -> sleeps past any wall-time limit of these tests
#   description = "crash"   -> a traceback on stderr, exit 1, no summary
#   otherwise               -> summary.json (final_time 1 + the first schedule kappa_c or friction, the evaders' end), exit 0
STUB = r'''
import json, os, sys, time, tomllib
args = sys.argv[1:]
with open(LOG, "a") as log:
    log.write(" ".join(args) + "\n")
problem = args[args.index("--out") - 1]
out = args[args.index("--out") + 1]
doc = tomllib.loads(open(problem).read())
if doc.get("description") == "slow":
    time.sleep(30)
if doc.get("description") == "crash":
    sys.stderr.write("Traceback (most recent call last):\nRuntimeError: a bug\n")
    sys.exit(1)
os.makedirs(out)
converged = doc["solver"]["max_iter"] != 0
kappa_c = (doc.get("schedule") or {}).get("kappa_c", doc["model"]["friction"])
summary = {"name": doc["name"], "final_time": 1.0 + kappa_c, "miss": 0.5 * kappa_c, "final_error": 0.25, "running_unweighted": kappa_c ** 2,
           "evaders_final": [[kappa_c, -kappa_c], [kappa_c + 1.0, 1.0 - kappa_c]], "success": converged,
           "status": "Solve_Succeeded" if converged else "Maximum_Iterations_Exceeded", "cost": {"total": 2.0 * kappa_c, "terminal": kappa_c}}
json.dump(summary, open(os.path.join(out, "summary.json"), "w"))
if not converged:
    sys.stderr.write("gbr: the solver did not converge (Maximum_Iterations_Exceeded); the last iterate is in out\n")
    sys.exit(3)
'''


# --------------------------------------------------------------------------- fixtures


@pytest.fixture
def stub(tmp_path):
    """The stub gbr as the points' interpreter (``python=``): its command and its launch log (one line a run)."""
    log = tmp_path / "launches.log"
    script = tmp_path / "stub-gbr"
    script.write_text(f"#!{sys.executable}\nLOG = {str(log)!r}\n" + STUB)
    script.chmod(0o755)
    return SimpleNamespace(python=str(script), log=log, launches=lambda: len(log.read_text().splitlines()) if log.exists() else 0)


@pytest.fixture(scope="module")
def cluster():
    """A LocalCluster of two worker processes, one thread each."""
    pytest.importorskip("distributed")
    import logging

    import distributed

    lc = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0", silence_logs=logging.ERROR)
    yield lc
    lc.close()


class InterruptAfter(sweep_dask.InProcessExecutor):
    """The in-process executor, with a Ctrl-C (KeyboardInterrupt) right after the ``k``-th point is stored."""

    def __init__(self, k: int):
        super().__init__()
        self.k = k

    def run(self, tasks, on_result, progress=None):
        stored = 0

        def on_result_then_interrupt(i, record):
            nonlocal stored
            on_result(i, record)
            stored += 1
            if stored == self.k:
                raise KeyboardInterrupt

        return super().run(tasks, on_result_then_interrupt, progress)


def _here(**options):
    """run_sweep's options for the in-process executor (no cluster)."""
    return {"executor": sweep_dask.InProcessExecutor(), "quiet": True, "plots": False, **options}


def _table(folder):
    with open(folder / "table.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def _sweep_parser():
    """The parser as the gbr CLI registers the command: ``sub.add_parser("sweep", ...)`` then :func:`configure_parser`."""
    parser = argparse.ArgumentParser(prog="gbr")
    parser.add_argument("--blas", default="numpy")
    sub = parser.add_subparsers(dest="command")  # as problems.app.cli: the subcommand's name in args.command
    sw.configure_parser(sub.add_parser("sweep"))
    return parser


# --------------------------------------------------------------------------- the format, before anything runs


def test_without_dask_one_line_naming_the_extra(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "dask", None)         # import dask -> ImportError
    monkeypatch.setitem(sys.modules, "distributed", None)
    status = run_here(["sweep", "fig5", "--vary", "schedule.kappa_c=0.8,0.9", "--out", str(tmp_path / "s")])
    assert status == 2
    assert capsys.readouterr().err == 'gbr: error: gbr sweep needs Dask: pip install -e ".[sweep]"\n'
    # what needs no cluster still works: the list, the points
    assert run_here(["sweep", "--list"]) == 0
    assert run_here(["sweep", "fig5", "--vary", "schedule.kappa_c=0.8,0.9", "--dry-run", "--out", str(tmp_path / "s")]) == 0
    assert "2 points, 2 valid, 0 finished" in capsys.readouterr().out


def test_no_second_command_line():
    # gbr sweep is the one entry: the sweep module has no main of its own
    import ast

    assert not hasattr(sw, "main")
    tree = ast.parse((ROOT / "problems" / "app" / "sweep.py").read_text())
    assert not [node for node in tree.body if isinstance(node, ast.If) and "__main__" in ast.unparse(node.test)]


def test_axis_specifications_and_vary():
    assert sf.axis_values("a", {"range": [0, 4]}) == [0, 1, 2, 3]
    assert sf.axis_values("a", {"range": [0.0, 1.0, 0.25]}) == [0.0, 0.25, 0.5, 0.75]
    assert sf.axis_values("a", {"seeds": 3, "first": 10}) == [10, 11, 12]
    assert sf.axis_values("a", {"linspace": [-1, 1, 5]}) == [-1.0, -0.5, 0.0, 0.5, 1.0]
    assert sf.axis_values("a", {"geomspace": [1e-3, 1e-1, 3]}) == pytest.approx([1e-3, 1e-2, 1e-1], rel=1e-12)
    with pytest.raises(ProblemFileError, match="range"):
        sf.axis_values("a", {"range": [3, 0]})
    # the shared checkers name the axis's key as the file writes it
    with pytest.raises(sf.SweepError, match=r'^axes\."agents\.evaders\.seed"\.seeds = 0 must be an integer >= 1$') as exc:
        sf.axis_values("agents.evaders.seed", {"seeds": 0}, source="")
    assert exc.value.key == 'axes."agents.evaders.seed".seeds'
    assert sf.parse_vary("model.friction=1,2.5") == ("model.friction", [1, 2.5])
    assert sf.parse_vary("schedule.t_on=0:1:0.5") == ("schedule.t_on", [0.0, 0.5])
    assert sf.parse_vary("agents.evaders.seed=0:3") == ("agents.evaders.seed", [0, 1, 2])
    assert sf.parse_vary("objective.target=[-1, 1],[1, 1]") == ("objective.target", [[-1, 1], [1, 1]])
    assert sf.parse_vary("method.transcription=collocation,multiple-shooting")[1] == ["collocation", "multiple-shooting"]
    with pytest.raises(sf.SweepError, match="expected KEY=V1"):
        sf.parse_vary("model.friction")


def test_product_and_zip():
    prod = sf.load_sweep("fig5", ["schedule.kappa_c=0.8,0.9,1.0", "model.friction=2,3"])
    points = sf.expand(prod.parts[0])
    assert len(points) == 6 and len({p.key for p in points}) == 6
    assert [p.values for p in points[:2]] == [{"schedule.kappa_c": 0.8, "model.friction": 2}, {"schedule.kappa_c": 0.8, "model.friction": 3}]
    zipped = sf.load_sweep("fig5", ["schedule.kappa_c=0.8,0.9", "model.friction=2,3"], overrides={"combine": "zip"})
    assert [p.values for p in sf.expand(zipped.parts[0])] == [{"schedule.kappa_c": 0.8, "model.friction": 2},
                                                                {"schedule.kappa_c": 0.9, "model.friction": 3}]
    with pytest.raises(sf.SweepError, match="equal lengths"):
        sf.expand(sf.load_sweep("fig5", ["schedule.kappa_c=0.8,0.9", "model.friction=2,3,4"], overrides={"combine": "zip"}).parts[0])
    # list indices: a grid of targets
    grid = sf.load_sweep("fig7", ["objective.target.0=-1,1", "objective.target.1=2"])
    docs = [tomllib.loads(p.toml) for p in sf.expand(grid.parts[0])]
    assert [d["objective"]["target"] for d in docs] == [[-1.0, 2.0], [1.0, 2.0]]


def test_bad_values_named_before_anything_runs(tmp_path, capsys):
    with pytest.raises(sf.SweepError, match=r"point 2 of 2 \(solver\.max_iter = -1\).*solver\.max_iter"):
        sf.expand(sf.load_sweep("fig7", ["solver.max_iter=10,-1"]).parts[0])
    with pytest.raises(sf.SweepError, match=r"axis agents\.evaders\.seed.*is a list"):
        sf.expand(sf.load_sweep("fig7", ["agents.evaders.seed=0,1"]).parts[0])
    # the sweep's keys are checked by the problem files' checkers: the key, the value as TOML, the fix
    with pytest.raises(ProblemFileError, match=r'combine = "zipp" is unknown; did you mean "zip"\? use one of "product", "zip"'):
        sf.load_sweep("fig7", ["model.friction=1"], overrides={"combine": "zipp"})
    with pytest.raises(ProblemFileError, match=r"wall_limit = -5 must be > 0 \(seconds per point\)"):
        sf.load_sweep("fig7", ["model.friction=1"], overrides={"wall_limit": -5})
    typo = tmp_path / "typo.toml"
    typo.write_text('base = "fig7"\nwall_limt = 5\n[axes]\n"model.friction" = [1.0]\n')
    with pytest.raises(ProblemFileError, match="unknown key wall_limt; did you mean wall_limit?") as exc:
        sf.load_sweep(str(typo))
    assert exc.value.key == "wall_limt" and str(exc.value).startswith(str(typo))
    parts = tmp_path / "parts.toml"
    parts.write_text('[parts.a]\nbase = "fig7"\nsampels = 3\n[parts.a.axes]\n"model.friction" = [1.0]\n')
    with pytest.raises(ProblemFileError, match=r"unknown key parts\.a\.sampels; did you mean parts\.a\.samples\?"):
        sf.load_sweep(str(parts))
    # invalid = "skip": recorded, not run
    path = tmp_path / "tri.toml"
    path.write_text('base = "fig3"\ncommand = "simulate"\ninvalid = "skip"\n[axes]\n"schedule.t_on" = [1.0, 5.0]\n"schedule.t_off" = [2.0, 6.0]\n')
    points = sf.expand(sf.load_sweep(str(path)).parts[0])
    assert [p.error is None for p in points] == [True, True, False, True]
    assert "t_off" in points[2].error
    # through the command: exit 2, one line naming the point and the key
    assert run_here(["sweep", "fig7", "--vary", "solver.max_iter=10,-1", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "point 2 of 2" in err and "solver.max_iter" in err
    assert not (tmp_path / "x").exists()


def test_a_sweep_file_round_trips_through_show(tmp_path, capsys):
    path = tmp_path / "mine.toml"
    path.write_text('base = "fig5"\ncommand = "simulate"\n[set]\n"model.flocking" = false\n[axes]\n"schedule.kappa_c" = { linspace = [0.8, 1.0, 3] }\n')
    assert run_here(["sweep", str(path), "--show"]) == 0
    again = tmp_path / "again.toml"
    again.write_text(capsys.readouterr().out)
    first, second = sf.load_sweep(str(path)), sf.load_sweep(str(again))
    assert [p.digest for p in sf.expand(first.parts[0])] == [p.digest for p in sf.expand(second.parts[0])]
    assert first.parts[0].axes == {"schedule.kappa_c": [0.8, 0.9, 1.0]} and first.parts[0].set == {"model.flocking": False}


def test_point_key_is_the_validated_document():
    s = sf.load_sweep("fig5", ["model.friction=2,2.0,3"])
    p = sf.expand(s.parts[0])
    assert p[0].key == p[1].key != p[2].key  # 2 and 2.0 are the same problem
    base = s.parts[0].base_doc
    key = sf.point_key(base, "simulate", 1001)
    assert key == sf.point_key({**base, "name": "other", "description": "words"}, "simulate", 1001)  # labels are not the problem
    assert key != sf.point_key(base, "solve", 1001) and key != sf.point_key(base, "simulate", 2001)
    assert len(key) == 64 and p[0].digest.startswith(p[0].key)
    # the same in another process (no hash seed, no dict order)
    code = ("from problems import sweepfile as sf; s = sf.load_sweep('fig5', ['model.friction=2']); "
            "print(sf.expand(s.parts[0])[0].digest)")
    other = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True,
                           env={**os.environ, "PYTHONHASHSEED": "123"}).stdout.strip()
    assert other == p[0].digest


def test_radius_first_exceeds(tmp_path):
    path = tmp_path / "trajectory.csv"
    # a trajectory.csv as gbr writes it: one driver, two evaders, the controls
    header = "t,driver1_x,driver1_y,driver1_vx,driver1_vy," + ",".join(f"evader{i}_x,evader{i}_y,evader{i}_vx,evader{i}_vy" for i in (1, 2))
    rows = [f"{t},-3,0,0,0,{-r},0,0,0,{r},0,0,0,1,0" for t, r in ((0, 0.1), (1, 0.2), (2, 0.4), (3, 0.5))]
    header += ",kappa_p1,kappa_c1"
    path.write_text(header + "\n" + "\n".join(rows) + "\n")
    rmax, first = sweep_worker.radius_first_exceeds(path, 0.3)
    assert rmax == pytest.approx(0.5) and first == pytest.approx(1.5)
    assert sweep_worker.radius_first_exceeds(path, 0.6) == (pytest.approx(0.5), None)


def test_table_csv_and_parquet_only_with_pyarrow(tmp_path, monkeypatch):
    rows = [{"a": [1.0, 2.0], "key": "k1", "status": "done", "J": 1.5, "reached": True, "iterations": 3},
            {"a": [3.0, 4.0], "key": "k2", "status": "timeout", "message": "killed, after 1 s", "J": None}]
    cols = sweep_table.table_columns({"a": None}, rows)
    assert cols[:4] == ["a", "key", "status", "exit_code"] and "J_terminal" not in cols and "J" in cols
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    assert [p.name for p in sweep_table.write_table(tmp_path, cols, rows)] == ["table.csv"]
    table = _table(tmp_path)
    assert (table[0]["a"], table[0]["reached"], table[1]["J"], table[1]["message"]) == ("[1.0, 2.0]", "true", "", "killed, after 1 s")
    monkeypatch.delitem(sys.modules, "pyarrow")
    pq = pytest.importorskip("pyarrow.parquet")
    assert [p.name for p in sweep_table.write_table(tmp_path, cols, rows)] == ["table.csv", "table.parquet"]
    back = pq.read_table(tmp_path / "table.parquet").to_pylist()
    assert (back[0]["a"], back[0]["J"], back[1]["J"], back[0]["reached"]) == ("[1.0, 2.0]", 1.5, None, True)


# --------------------------------------------------------------------------- the bookkeeping, points in this process


def test_the_table_matches_the_points(stub, tmp_path):
    out = tmp_path / "fig5"
    sweep = sf.load_sweep("fig5", ["schedule.kappa_c=0.8,0.9094", "model.friction=2,2.5"], overrides={"command": "simulate"})
    res = sw.run_sweep(sweep, out, python=stub.python, **_here(plots=True))
    assert (res["exit"], res["ran"], res["skipped"], stub.launches()) == (0, 4, 0, 4)
    rows = _table(out)
    assert len(rows) == 4 and {r["status"] for r in rows} == {"done"}
    assert list(rows[0])[:3] == ["schedule.kappa_c", "model.friction", "key"]
    for r in rows:
        folder = out / "points" / r["key"]
        summary = json.loads((folder / "summary.json").read_text())
        problem = tomllib.loads((folder / "problem.toml").read_text())
        assert problem["schedule"]["kappa_c"] == float(r["schedule.kappa_c"]) and problem["model"]["friction"] == float(r["model.friction"])
        for col in ("final_time", "miss", "final_error", "running_unweighted"):
            assert float(r[col]) == summary[col]
        assert float(r["J"]) == summary["cost"]["total"] and float(r["J_terminal"]) == summary["cost"]["terminal"]
        assert float(r["evader_x"]) == (summary["evaders_final"][0][0] + summary["evaders_final"][1][0]) / 2  # the barycenter
        assert r["exit_code"] == "0" and r["verified"] == "" and float(r["seconds"]) > 0
        record = json.loads((folder / "point.json").read_text())
        assert record["status"] == "done" and record["key"] == problem_digest(sweep, r["key"])
    data = json.loads((out / "sweep.json").read_text())
    assert data["counts"] == {"done": 4} and [p["key"] for p in data["points"]] == [r["key"] for r in rows]
    assert data["stats"]["final_time"]["n"] == 4 and data["stats"]["final_time"]["min"] == 1.8
    assert (out / "heatmap.png").stat().st_size > 5000
    try:
        import pyarrow.parquet as pq
    except ImportError:
        assert not (out / "table.parquet").exists()
    else:
        table = pq.read_table(out / "table.parquet").to_pylist()
        assert [t["key"] for t in table] == [r["key"] for r in rows] and table[0]["final_time"] == float(rows[0]["final_time"])


def problem_digest(sweep, key):
    return next(p.digest for p in sweep.parts[0].points if p.key == key)


def test_failing_points_are_recorded_and_retried(stub, tmp_path):
    path = tmp_path / "fail.toml"
    path.write_text(
        'name = "fail"\nwall_limit = 60\n'
        '[parts.solve]\nbase = "fig7"\n[parts.solve.set]\n"method.intervals" = 20\n[parts.solve.axes]\n"solver.max_iter" = [0, 3000]\n'
        '[parts.slow]\nbase = "fig18"\nwall_limit = 0.5\n[parts.slow.set]\ndescription = "slow"\n[parts.slow.axes]\n"agents.evaders.seed" = [0]\n'
        '[parts.crash]\nbase = "fig3"\n[parts.crash.set]\ndescription = "crash"\n[parts.crash.axes]\n"schedule.t_on" = [1.0]\n')
    out = tmp_path / "out"
    res = sw.run_sweep(sf.load_sweep(str(path)), out, python=stub.python, **_here())
    assert res["exit"] == 3 and res["ran"] == 4
    solve = {r["solver.max_iter"]: r for r in _table(out / "solve")}
    assert solve["3000"]["status"] == "done" and solve["3000"]["success"] == "true" and float(solve["3000"]["J"]) > 0
    failed = solve["0"]
    assert (failed["status"], failed["exit_code"], failed["success"]) == ("not converged", "3", "false")
    assert failed["message"].startswith("gbr: the solver did not converge")
    assert "did not converge" in (out / "solve" / "points" / failed["key"] / "stderr.txt").read_text()
    slow = _table(out / "slow")[0]
    assert slow["status"] == "timeout" and slow["message"] == "killed after the wall-time limit of 0.5 s"
    crash = _table(out / "crash")[0]
    assert (crash["status"], crash["exit_code"], crash["message"]) == ("error", "1", "RuntimeError: a bug")
    top = json.loads((out / "sweep.json").read_text())
    assert top["parts"]["solve"]["counts"] == {"done": 1, "not converged": 1} and top["parts"]["slow"]["counts"] == {"timeout": 1}
    # a re-run keeps the final statuses (done, not converged) and retries the others (timeout, error)
    again = sw.run_sweep(sf.load_sweep(str(path)), out, python=stub.python, **_here())
    assert (again["ran"], again["skipped"], stub.launches()) == (2, 2, 6)
    # --retry-failed re-runs all but done
    sw.run_sweep(sf.load_sweep(str(path)), out, python=stub.python, retry_failed=True, **_here())
    assert stub.launches() == 9


def test_a_point_whose_worker_died_is_retried(stub, tmp_path):
    class KilledWorker(Exception):
        pass

    died = SimpleNamespace(status="error", exception=lambda: KilledWorker("attempted to run task on 2 workers, each died"))
    record = sweep_dask.record_of(died)
    assert record == {"status": "worker died",
                      "message": "the Dask worker running it died, and Dask gave up on it (attempted to run task on 2 workers, each died)"}
    assert sweep_dask.record_of(SimpleNamespace(status="cancelled"))["status"] == "cancelled"
    assert sweep_dask.record_of(SimpleNamespace(status="error", exception=lambda: OSError("gone\nmore")))["message"] == "OSError: gone"
    out = tmp_path / "out"
    s = sf.load_sweep("fig5", ["schedule.kappa_c=0.8"], overrides={"command": "simulate"})
    res = sw.run_sweep(s, out, **_here(executor=sweep_dask.InProcessExecutor(point=lambda task: dict(record))))
    row = _table(out)[0]
    assert res["exit"] == 3 and row["status"] == "worker died" and "worker running it died" in row["message"]
    assert json.loads((out / "points" / row["key"] / "point.json").read_text())["status"] == "worker died"
    # not final: a re-run retries it
    res = sw.run_sweep(s, out, python=stub.python, **_here())
    assert res["exit"] == 0 and res["ran"] == 1 and _table(out)[0]["status"] == "done"


def test_interrupt_then_resume_runs_only_the_missing_points(stub, tmp_path, capsys, monkeypatch):
    out, values = tmp_path / "out", "schedule.kappa_c=0.6:1.4:0.1"  # 8 points; the Ctrl-C lands after the third is stored
    monkeypatch.setattr(sw, "DaskExecutor", lambda *args, **kwargs: InterruptAfter(3))
    status = run_here(["sweep", "fig5", "--vary", values, "--command", "simulate", "--out", str(out), "--quiet", "--no-plot",
                       "--python", stub.python])
    assert status == 130
    err = capsys.readouterr().err
    assert err.startswith("gbr: interrupted while the points ran; kept the 3 of 8 points that had finished (3 of them in this run: "
                          "schedule.kappa_c = 0.6; schedule.kappa_c = 0.7; schedule.kappa_c = 0.8), in ") and len(err.splitlines()) == 1
    assert err.endswith("table.csv; the other 5 are pending (a re-run resumes them)\n")
    kept = sorted(p for p in (out / "points").iterdir() if not p.name.startswith("."))
    assert len(kept) == 3 and stub.launches() == 3
    for p in kept:  # every folder that is there is whole
        assert json.loads((p / "point.json").read_text())["status"] == "done" and (p / "summary.json").is_file()
    assert json.loads((out / "sweep.json").read_text())["counts"] == {"done": 3, "pending": 5}
    assert [r["status"] for r in _table(out)] == ["done"] * 3 + ["pending"] * 5
    # and a run killed while writing a point: its staging folder is there, the point is not
    victim = kept.pop()
    os.rename(victim, out / "points" / f".{victim.name}.staging-999999999-deadbeef")  # a pid no process has
    mtimes = {p.name: (p / "point.json").stat().st_mtime_ns for p in kept}
    sweep = sf.load_sweep("fig5", [values], overrides={"command": "simulate"})
    res = sw.run_sweep(sweep, out, python=stub.python, **_here())
    assert (res["exit"], res["skipped"], res["ran"], stub.launches()) == (0, 2, 6, 9)
    assert all((out / "points" / k / "point.json").stat().st_mtime_ns == t for k, t in mtimes.items())  # not re-run
    rows = _table(out)
    assert sorted(p.name for p in (out / "points").iterdir()) == sorted(r["key"] for r in rows)  # no staging folder left
    assert [r["status"] for r in rows] == ["done"] * 8


# --------------------------------------------------------------------------- real runs


def test_a_real_gbr_child_that_does_not_converge(tmp_path):
    sweep = sf.load_sweep("fig7", ["solver.max_iter=0"], ["method.intervals=20"])
    # casadi's BLAS: the numpy shim is built once per machine, and that build would be this test's time (ocp.blas)
    res = sw.run_sweep(sweep, tmp_path, blas="casadi", **_here())
    row = _table(tmp_path)[0]
    assert res["exit"] == 3 and (row["status"], row["exit_code"], row["success"]) == ("not converged", "3", "false")
    assert "did not converge" in row["message"] and (tmp_path / "points" / row["key"] / "stderr.txt").is_file()


def test_smoke_on_a_local_cluster(cluster, tmp_path):
    out = tmp_path / "fig5"
    args = _sweep_parser().parse_args(["sweep", "fig5", "--vary", "schedule.kappa_c=0.8,0.9094", "--vary", "model.friction=2,2.5",
                                       "--command", "simulate", "--scheduler", cluster.scheduler_address, "--out", str(out), "--quiet"])
    assert args.command == "sweep" and args.func(args) == 0
    rows = _table(out)
    assert len(rows) == 4 and {r["status"] for r in rows} == {"done"}
    for r in rows:
        folder = out / "points" / r["key"]
        summary = json.loads((folder / "summary.json").read_text())
        assert float(r["final_time"]) == summary["final_time"] and float(r["evader_x"]) == summary["evaders_final"][0][0]
        assert json.loads((folder / "point.json").read_text())["worker"] != f"{os.uname().nodename}:{os.getpid()}"  # ran on a worker
    assert json.loads((out / "sweep.json").read_text())["counts"] == {"done": 4} and (out / "heatmap.png").is_file()
