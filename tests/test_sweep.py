"""``gbr sweep`` (problems.app.sweep): points, keys, the Dask engine on a LocalCluster of two worker processes, resume, the table.

The tests that need Dask are skipped without it (``pip install -e ".[sweep]"``); the message
gbr gives without it is tested here too.  Points are cheap: ``gbr simulate fig5`` (about a
second and a half, most of it the interpreter's start) and fig7 solves at K = 20.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from problems.app import sweep as sw
from problems.app.runner import BadInput
from problems.schema import ProblemFileError

ROOT = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def cluster():
    """A LocalCluster of two worker processes, one thread each; a task whose worker dies once is failed (allowed-failures 0)."""
    pytest.importorskip("distributed")
    import logging

    import dask
    import distributed

    with dask.config.set({"distributed.scheduler.allowed-failures": 0, "distributed.scheduler.worker-saturation": 1.0}):
        lc = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0", silence_logs=logging.ERROR)
    yield lc
    lc.close()


def _wait_for_workers(cluster, n=2):
    import distributed

    with distributed.Client(cluster.scheduler_address) as client:
        client.wait_for_workers(n, timeout=60)


def _launcher(tmp_path, log, body='exec "{python}" "$@"'):
    """An interpreter command for the points that logs each launch (one line) before it runs ``body``."""
    script = tmp_path / f"python-{log.stem}.sh"
    script.write_text(f'#!/bin/sh\necho launch >> "{log}"\n' + body.format(python=sys.executable) + "\n")
    script.chmod(0o755)
    return str(script)


def _launches(log) -> int:
    return len(log.read_text().splitlines()) if log.exists() else 0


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


# --------------------------------------------------------------------------- without Dask, and before anything runs


def test_without_dask_one_line_naming_the_extra(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "dask", None)         # import dask -> ImportError
    monkeypatch.setitem(sys.modules, "distributed", None)
    status = sw.main(["fig5", "--vary", "schedule.kappa_c=0.8,0.9", "--out", str(tmp_path / "s")])
    assert status == 2
    assert capsys.readouterr().err == 'gbr: error: gbr sweep needs Dask: pip install -e ".[sweep]"\n'
    # what needs no cluster still works: the list, the points
    assert sw.main(["--list"]) == 0
    assert sw.main(["fig5", "--vary", "schedule.kappa_c=0.8,0.9", "--dry-run", "--out", str(tmp_path / "s")]) == 0
    assert "2 points, 2 valid, 0 finished" in capsys.readouterr().out


def test_axis_specifications_and_vary():
    assert sw.axis_values("a", {"range": [0, 4]}) == [0, 1, 2, 3]
    assert sw.axis_values("a", {"range": [0.0, 1.0, 0.25]}) == [0.0, 0.25, 0.5, 0.75]
    assert sw.axis_values("a", {"seeds": 3, "first": 10}) == [10, 11, 12]
    assert sw.axis_values("a", {"linspace": [-1, 1, 5]}) == [-1.0, -0.5, 0.0, 0.5, 1.0]
    assert sw.axis_values("a", {"geomspace": [1e-3, 1e-1, 3]}) == pytest.approx([1e-3, 1e-2, 1e-1], rel=1e-12)
    with pytest.raises(ProblemFileError, match="range"):
        sw.axis_values("a", {"range": [3, 0]})
    assert sw.parse_vary("model.friction=1,2.5") == ("model.friction", [1, 2.5])
    assert sw.parse_vary("schedule.t_on=0:1:0.5") == ("schedule.t_on", [0.0, 0.5])
    assert sw.parse_vary("agents.evaders.seed=0:3") == ("agents.evaders.seed", [0, 1, 2])
    assert sw.parse_vary("objective.target=[-1, 1],[1, 1]") == ("objective.target", [[-1, 1], [1, 1]])
    assert sw.parse_vary("method.transcription=collocation,multiple-shooting")[1] == ["collocation", "multiple-shooting"]
    with pytest.raises(BadInput):
        sw.parse_vary("model.friction")


def test_product_and_zip():
    prod = sw.load_sweep("fig5", ["schedule.kappa_c=0.8,0.9,1.0", "model.friction=2,3"])
    points = sw.expand(prod.parts[0])
    assert len(points) == 6 and len({p.key for p in points}) == 6
    assert [p.values for p in points[:2]] == [{"schedule.kappa_c": 0.8, "model.friction": 2}, {"schedule.kappa_c": 0.8, "model.friction": 3}]
    zipped = sw.load_sweep("fig5", ["schedule.kappa_c=0.8,0.9", "model.friction=2,3"], overrides={"combine": "zip"})
    assert [p.values for p in sw.expand(zipped.parts[0])] == [{"schedule.kappa_c": 0.8, "model.friction": 2},
                                                                {"schedule.kappa_c": 0.9, "model.friction": 3}]
    with pytest.raises(BadInput, match="equal lengths"):
        sw.expand(sw.load_sweep("fig5", ["schedule.kappa_c=0.8,0.9", "model.friction=2,3,4"], overrides={"combine": "zip"}).parts[0])
    # list indices: a grid of targets
    grid = sw.load_sweep("fig7", ["objective.target.0=-1,1", "objective.target.1=2"])
    docs = [sw.tomllib.loads(p.toml) for p in sw.expand(grid.parts[0])]
    assert [d["objective"]["target"] for d in docs] == [[-1.0, 2.0], [1.0, 2.0]]


def test_bad_values_named_before_anything_runs(tmp_path, capsys):
    with pytest.raises(BadInput, match=r"point 2 of 2 \(solver\.max_iter = -1\).*solver\.max_iter"):
        sw.expand(sw.load_sweep("fig7", ["solver.max_iter=10,-1"]).parts[0])
    with pytest.raises(BadInput, match=r"axis agents\.evaders\.seed.*is a list"):
        sw.expand(sw.load_sweep("fig7", ["agents.evaders.seed=0,1"]).parts[0])
    with pytest.raises(ProblemFileError, match="combine = 'zipp' is not one of"):
        sw.load_sweep("fig7", ["model.friction=1"], overrides={"combine": "zipp"})
    typo = tmp_path / "typo.toml"
    typo.write_text('base = "fig7"\nwall_limt = 5\n[axes]\n"model.friction" = [1.0]\n')
    with pytest.raises(ProblemFileError, match="did you mean 'wall_limit'"):
        sw.load_sweep(str(typo))
    # invalid = "skip": recorded, not run
    path = tmp_path / "tri.toml"
    path.write_text('base = "fig3"\ncommand = "simulate"\ninvalid = "skip"\n[axes]\n"schedule.t_on" = [1.0, 5.0]\n"schedule.t_off" = [2.0, 6.0]\n')
    points = sw.expand(sw.load_sweep(str(path)).parts[0])
    assert [p.error is None for p in points] == [True, True, False, True]
    assert "t_off" in points[2].error
    # through the command: exit 2, one line naming the point and the key
    assert sw.main(["fig7", "--vary", "solver.max_iter=10,-1", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "point 2 of 2" in err and "solver.max_iter" in err
    assert not (tmp_path / "x").exists()


def test_point_key_is_the_validated_document():
    s = sw.load_sweep("fig5", ["model.friction=2,2.0,3"])
    p = sw.expand(s.parts[0])
    assert p[0].key == p[1].key != p[2].key  # 2 and 2.0 are the same problem
    base = s.parts[0].base_doc
    key = sw.point_key(base, "simulate", 1001)
    assert key == sw.point_key({**base, "name": "other", "description": "words"}, "simulate", 1001)  # labels are not the problem
    assert key != sw.point_key(base, "solve", 1001) and key != sw.point_key(base, "simulate", 2001)
    assert len(key) == 64 and p[0].digest.startswith(p[0].key)
    # the same in another process (no hash seed, no dict order)
    code = ("from problems.app import sweep as sw; s = sw.load_sweep('fig5', ['model.friction=2']); "
            "print(sw.expand(s.parts[0])[0].digest)")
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
    rmax, first = sw.radius_first_exceeds(path, 0.3)
    assert rmax == pytest.approx(0.5) and first == pytest.approx(1.5)
    assert sw.radius_first_exceeds(path, 0.6) == (pytest.approx(0.5), None)


def test_table_csv_and_parquet_only_with_pyarrow(tmp_path, monkeypatch):
    rows = [{"a": [1.0, 2.0], "key": "k1", "status": "done", "J": 1.5, "reached": True, "iterations": 3},
            {"a": [3.0, 4.0], "key": "k2", "status": "timeout", "message": "killed, after 1 s", "J": None}]
    cols = sw.table_columns({"a": None}, rows)
    assert cols[:4] == ["a", "key", "status", "exit_code"] and "J_terminal" not in cols and "J" in cols
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    assert [p.name for p in sw.write_table(tmp_path, cols, rows)] == ["table.csv"]
    table = _table(tmp_path)
    assert (table[0]["a"], table[0]["reached"], table[1]["J"], table[1]["message"]) == ("[1.0, 2.0]", "true", "", "killed, after 1 s")
    monkeypatch.delitem(sys.modules, "pyarrow")
    pq = pytest.importorskip("pyarrow.parquet")
    assert [p.name for p in sw.write_table(tmp_path, cols, rows)] == ["table.csv", "table.parquet"]
    back = pq.read_table(tmp_path / "table.parquet").to_pylist()
    assert (back[0]["a"], back[0]["J"], back[1]["J"], back[0]["reached"]) == ("[1.0, 2.0]", 1.5, None, True)


# --------------------------------------------------------------------------- on the cluster


def test_small_sweep_table_matches_the_points(cluster, tmp_path):
    out = tmp_path / "fig5"
    args = _sweep_parser().parse_args(["sweep", "fig5", "--vary", "schedule.kappa_c=0.8,0.9094", "--vary", "model.friction=2,2.5",
                                       "--command", "simulate", "--scheduler", cluster.scheduler_address, "--out", str(out), "--quiet"])
    assert args.command == "sweep" and args.func(args) == 0
    rows = _table(out)
    assert len(rows) == 4 and {r["status"] for r in rows} == {"done"}
    assert list(rows[0])[:3] == ["schedule.kappa_c", "model.friction", "key"]
    for r in rows:
        folder = out / "points" / r["key"]
        summary = json.loads((folder / "summary.json").read_text())
        problem = sw.tomllib.loads((folder / "problem.toml").read_text())
        assert problem["schedule"]["kappa_c"] == float(r["schedule.kappa_c"]) and problem["model"]["friction"] == float(r["model.friction"])
        for col in ("final_time", "miss", "final_error", "running_unweighted"):
            assert float(r[col]) == summary[col]
        assert float(r["evader_x"]) == summary["evaders_final"][0][0] and r["exit_code"] == "0" and r["verified"] == ""
        assert float(r["seconds"]) > 0 and json.loads((folder / "point.json").read_text())["status"] == "done"
    data = json.loads((out / "sweep.json").read_text())
    assert data["counts"] == {"done": 4} and [p["key"] for p in data["points"]] == [r["key"] for r in rows]
    assert data["stats"]["final_time"]["n"] == 4
    assert (out / "heatmap.png").stat().st_size > 5000
    try:
        import pyarrow.parquet as pq
    except ImportError:
        assert not (out / "table.parquet").exists()
    else:
        table = pq.read_table(out / "table.parquet").to_pylist()
        assert [t["key"] for t in table] == [r["key"] for r in rows] and table[0]["final_time"] == float(rows[0]["final_time"])


def test_failing_points_are_recorded(cluster, tmp_path):
    path = tmp_path / "fail.toml"
    path.write_text(
        'name = "fail"\nwall_limit = 60\n'
        '[parts.solve]\nbase = "fig7"\n[parts.solve.set]\n"method.intervals" = 20\n[parts.solve.axes]\n"solver.max_iter" = [0, 3000]\n'
        '[parts.slow]\nbase = "fig18"\nwall_limit = 1\n[parts.slow.axes]\n"agents.evaders.seed" = [0]\n')
    out = tmp_path / "out"
    res = sw.run_sweep(sw.load_sweep(str(path)), out, scheduler=cluster.scheduler_address, quiet=True, plots=False)
    assert res["exit"] == 3
    solve = {r["solver.max_iter"]: r for r in _table(out / "solve")}
    assert solve["3000"]["status"] == "done" and solve["3000"]["success"] == "true" and float(solve["3000"]["J"]) > 0
    failed = solve["0"]
    assert (failed["status"], failed["exit_code"], failed["success"]) == ("not converged", "3", "false")
    assert "did not converge" in failed["message"]
    assert (out / "solve" / "points" / failed["key"] / "stderr.txt").is_file()
    slow = _table(out / "slow")[0]
    assert slow["status"] == "timeout" and "wall-time limit of 1 s" in slow["message"]
    top = json.loads((out / "sweep.json").read_text())
    assert top["parts"]["solve"]["counts"] == {"done": 1, "not converged": 1} and top["parts"]["slow"]["counts"] == {"timeout": 1}
    # a re-run keeps the final statuses and retries the timeout only
    log = tmp_path / "launches.log"
    again = sw.run_sweep(sw.load_sweep(str(path)), out, scheduler=cluster.scheduler_address, quiet=True, plots=False,
                         python=_launcher(tmp_path, log))
    assert again["ran"] == 1 and _launches(log) == 1


def test_interrupt_then_resume_runs_only_the_missing_points(cluster, tmp_path, capsys):
    out, values = tmp_path / "out", "schedule.kappa_c=0.6:1.4:0.1"  # 8 points: on 2 workers some are left when Ctrl-C lands

    def ctrl_c_after_the_first_point():
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not ((out / "points").is_dir() and any((out / "points").glob("*/point.json"))):
            time.sleep(0.05)
        os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C: KeyboardInterrupt in the main thread, where the sweep waits

    watcher = threading.Thread(target=ctrl_c_after_the_first_point, daemon=True)
    watcher.start()
    status = sw.main(["fig5", "--vary", values, "--command", "simulate", "--scheduler", cluster.scheduler_address, "--out", str(out),
                      "--quiet", "--no-plot"])
    watcher.join()
    assert status == 130 and "interrupted" in capsys.readouterr().err
    kept = sorted(p for p in (out / "points").iterdir() if not p.name.startswith("."))
    assert 1 <= len(kept) < 8
    for p in kept:  # every folder that is there is whole
        assert json.loads((p / "point.json").read_text())["status"] == "done" and (p / "summary.json").is_file()
    assert json.loads((out / "sweep.json").read_text())["counts"]["done"] == len(kept)
    assert len([r for r in _table(out) if r["status"] == "done"]) == len(kept)
    # and a run killed while writing a point: its staging folder is there, the point is not
    victim = kept.pop()
    os.rename(victim, out / "points" / f".stage-{victim.name}-deadbeef")
    mtimes = {p.name: (p / "point.json").stat().st_mtime_ns for p in kept}
    log = tmp_path / "launches.log"
    sweep = sw.load_sweep("fig5", [values], overrides={"command": "simulate"})
    res = sw.run_sweep(sweep, out, scheduler=cluster.scheduler_address, quiet=True, plots=False, python=_launcher(tmp_path, log))
    assert (res["exit"], res["skipped"], res["ran"], _launches(log)) == (0, len(kept), 8 - len(kept), 8 - len(kept))
    assert all((out / "points" / k / "point.json").stat().st_mtime_ns == t for k, t in mtimes.items())  # not re-run
    rows = _table(out)
    assert sorted(p.name for p in (out / "points").iterdir()) == sorted(r["key"] for r in rows)  # no staging folder left
    assert [r["status"] for r in rows] == ["done"] * 8


def test_a_point_that_kills_its_worker(cluster, tmp_path):
    log = tmp_path / "launches.log"
    killer = _launcher(tmp_path, log, body="kill -9 $PPID")  # the point's process kills the Dask worker that started it
    out = tmp_path / "out"
    s = sw.load_sweep("fig5", ["schedule.kappa_c=0.8"], overrides={"command": "simulate"})
    res = sw.run_sweep(s, out, scheduler=cluster.scheduler_address, quiet=True, plots=False, python=killer, allowed_failures=0)
    row = _table(out)[0]
    assert res["exit"] == 3 and row["status"] == "worker died" and "worker running it died" in row["message"]
    assert json.loads((out / "points" / row["key"] / "point.json").read_text())["status"] == "worker died"
    _wait_for_workers(cluster)
    # not final: a re-run retries it
    res = sw.run_sweep(s, out, scheduler=cluster.scheduler_address, quiet=True, plots=False)
    assert res["exit"] == 0 and _table(out)[0]["status"] == "done"
