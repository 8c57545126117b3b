"""One point of ``gbr sweep`` on a worker: its ``gbr`` run in a process of its own, under a wall-time and a memory limit.

:func:`run_point` is the task a sweep's executor runs (:mod:`problems.app.sweep_dask`); it returns
the point's record (status, exit code, message, what the run wrote), so that workers need no
shared file system.  :func:`task_for` builds the task of a point.
"""

from __future__ import annotations

import datetime as _dt
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .errors import EXIT_STATUS
from .staging import MARKER

__all__ = ["run_point", "task_for", "point_environment", "radius_first_exceeds"]


def task_for(part, point, memory_limit, python, blas, scratch=None) -> dict:
    """The task of one point (:func:`run_point`'s argument): ``gbr COMMAND`` of the point's problem file in its own process.

    ``scratch``: a folder for the points' temporary folders (the sweep's, which it removes; where it does not exist, on
    another machine, the worker's temporary directory)."""
    argv = ["-m", "problems.app.sweep_point", f"{part.wall_limit:g}", "--"]
    if blas:
        argv += ["--blas", blas]
    argv += [part.command, "{problem}", "--out", "{out}", "--no-plot", "--quiet"]
    if getattr(point, "simulates", True):  # a solve's rows are its nodes: --samples is refused there
        argv += ["--samples", str(part.samples)]
    return {"problem": point.toml, "argv": argv, "wall_limit": part.wall_limit, "memory_limit": memory_limit, "keep": part.keep,
            "python": python, "radius_threshold": part.radius_threshold, "key": point.key, "scratch": scratch}


def point_environment() -> dict:
    """The environment of a point's process: gbr on its path, one BLAS thread, no display, and none of the test hooks
    (:mod:`problems.app.interrupts`: an interrupt meant for the sweep is the sweep's, not its points')."""
    env = {k: v for k, v in os.environ.items() if k != "GBR_TEST_INTERRUPT"}
    env["PYTHONPATH"] = _package_root() + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")
    env.setdefault("MPLBACKEND", "Agg")
    return env


def _package_root() -> str:
    return str(Path(__file__).resolve().parents[2])


def _tree_rss(pid: int) -> int:
    try:
        import psutil
    except ImportError:  # pragma: no cover - psutil comes with distributed
        return 0
    try:
        proc = psutil.Process(pid)
        procs = [proc] + proc.children(recursive=True)
    except psutil.Error:
        return 0
    total = 0
    for p in procs:
        try:
            total += p.memory_info().rss
        except psutil.Error:
            pass
    return total


def _kill_group(proc):
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError, OSError):
        try:
            proc.kill()
        except OSError:
            pass


def _last_line(text: str) -> str:
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return lines[-1] if lines else ""


def radius_first_exceeds(path, threshold: float):
    """From a trajectory.csv: ``(max herd radius, first time it exceeds threshold or None)``; ``(None, None)`` for one evader.

    The herd radius and its first crossing are :meth:`models.Trajectory.herd_radius` and
    :meth:`models.Trajectory.first_radius_exceeds` of the file's rows.
    """
    import numpy as np

    from models import HerdingModel, Trajectory, read_trajectory_csv

    cols = read_trajectory_csv(path)
    n_evaders = sum(1 for h in cols if re.fullmatch(r"evader\d+_x", h))
    n_drivers = sum(1 for h in cols if re.fullmatch(r"driver\d+_x", h))
    if n_evaders < 2:
        return None, None
    model = HerdingModel(n_drivers, n_evaders)
    states = np.column_stack([cols[name] for name in model.layout.state_names()])
    kp = np.column_stack([cols[f"kappa_p{j}"] for j in range(1, n_drivers + 1)])
    kc = np.column_stack([cols[f"kappa_c{j}"] for j in range(1, n_drivers + 1)])
    traj = Trajectory(cols["t"], states, kp, kc, model)
    return float(traj.herd_radius().max()), traj.first_radius_exceeds(threshold)


def run_point(task: dict) -> dict:
    """Run one point in a process of its own (the executor's task; also callable directly) and return its record.

    ``task``: ``problem`` (TOML text), ``argv`` (the gbr arguments after the interpreter, with
    ``{problem}`` and ``{out}`` to fill in), ``wall_limit`` (s), ``memory_limit`` (bytes or None),
    ``keep`` ("summary" or "folders"), ``python`` (the interpreter command, default this one's),
    ``radius_threshold``.  The child runs in a temporary folder of the worker, which is removed;
    what it wrote comes back in the record (``files``: name -> bytes), so workers need no shared
    file system.
    """
    t0 = time.monotonic()
    started = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    root = task.get("scratch")
    root = root if root and os.path.isdir(root) else None
    if root is None:  # on a worker of another machine: its own temporary directory, and the dead runs' leftovers there go
        from .scratch import remove_stale

        remove_stale(tempfile.gettempdir(), temp=True)
    tmp = Path(tempfile.mkdtemp(prefix=f"gbr-point-{os.getpid()}-", dir=root))
    record = {"status": "error", "exit_code": None, "message": "", "worker": f"{os.uname().nodename}:{os.getpid()}", "started": started}
    try:
        (tmp / "problem.toml").write_text(task["problem"])
        python = task.get("python") or sys.executable
        argv = [python] + [a.format(problem=str(tmp / "problem.toml"), out=str(tmp / "out")) for a in task["argv"]]
        env = point_environment()
        wall, mem = float(task["wall_limit"]), task.get("memory_limit")
        with open(tmp / "stdout.txt", "wb") as out, open(tmp / "stderr.txt", "wb") as err:
            proc = subprocess.Popen(argv, cwd=tmp, stdout=out, stderr=err, stdin=subprocess.DEVNULL, env=env, start_new_session=True)
            killed_for, peak = None, 0
            while True:
                try:
                    rc = proc.wait(timeout=0.25)
                    break
                except subprocess.TimeoutExpired:
                    pass
                if time.monotonic() - t0 > wall:
                    killed_for = "timeout"
                elif mem:
                    rss = _tree_rss(proc.pid)
                    peak = max(peak, rss)
                    if rss > mem:
                        killed_for = "memory"
                if killed_for:
                    _kill_group(proc)
                    rc = proc.wait()
                    break
        record["seconds"] = time.monotonic() - t0
        record["exit_code"] = rc
        stderr = (tmp / "stderr.txt").read_text(errors="replace")
        record["stderr"] = "\n".join(stderr.splitlines()[-40:])
        last = _last_line(stderr)
        if killed_for == "timeout":
            record["status"], record["message"] = "timeout", f"killed after the wall-time limit of {wall:g} s"
        elif killed_for == "memory":
            record["status"], record["message"] = "memory", f"killed above the memory limit of {mem / 2**30:.2f} GiB"
        elif rc < 0:
            record["status"] = "killed"
            record["message"] = f"killed by signal {signal.Signals(-rc).name if -rc in signal.valid_signals() else -rc}" + (f"; {last}" if last else "")
        else:
            record["status"] = EXIT_STATUS.get(rc, "error")
            record["message"] = "" if rc == 0 else (last or f"exit status {rc}")
        outdir = tmp / "out"
        files = {}
        summary_path = outdir / "summary.json"
        if summary_path.is_file():
            files["summary.json"] = summary_path.read_bytes()
        elif record["status"] == "done":
            record["status"], record["message"] = "error", "the run exited 0 but wrote no summary.json"
        traj = outdir / "trajectory.csv"
        extras = {}
        if traj.is_file():
            try:
                extras["max_herd_radius"], extras["t_radius_exceeds"] = radius_first_exceeds(traj, float(task.get("radius_threshold", 0.3)))
            except (OSError, ValueError) as exc:
                extras["radius_error"] = str(exc)
            if task.get("keep") == "folders":
                for f in sorted(outdir.iterdir()):
                    if f.is_file() and f.name not in ("summary.json", MARKER):  # the point's folder is the sweep's, not a run's
                        files[f.name] = f.read_bytes()
        record["extras"] = extras
        record["files"] = files
        return record
    except Exception as exc:  # noqa: BLE001 - a point's own failure is a row, never a lost task
        record.update({"status": "error", "message": f"{type(exc).__name__}: {exc}", "seconds": time.monotonic() - t0, "files": {}, "extras": {}})
        return record
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
