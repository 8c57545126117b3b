"""``gbr sweep``: grids of independent runs of one problem, on Dask (``pip install -e ".[sweep]"``).

A sweep is a base problem (a named problem or a problem file), a set of *axes* over problem-file
keys, and what to keep.  Every point of the grid is the base problem's document with the axes'
keys set, validated as a problem file is (:func:`problems.tomlfile.from_dict`) before anything
runs, and run as ``gbr solve`` or ``gbr simulate`` in a process of its own, with a wall-time
limit, on a Dask cluster: a LocalCluster by default (one worker process per core, one thread
each, a memory limit per worker), or an existing cluster (``--scheduler ADDRESS``).

Sweep files, their axes and ``--vary`` / ``--set`` are :mod:`problems.sweepfile`; the named sweeps
:mod:`problems.sweeps`.  This module runs a sweep into its folder: the points that have
not finished go to an executor (:mod:`problems.app.sweep_dask`), each in a process of its own
(:mod:`problems.app.sweep_worker`), and each point's folder is stored as its record comes back;
then the table (:mod:`problems.app.sweep_table`), ``sweep.json`` and the plots
(:mod:`problems.app.sweep_plots`).

Outputs (``--out DIR``, default ``out/sweeps/<name>``)
-----------------------------------------------------

* ``points/<key>/``: ``problem.toml`` (the point's complete problem file), ``point.json`` (its
  status, exit code, message, seconds, worker), ``summary.json`` (when the run wrote one),
  ``stderr.txt`` (when not empty), ``trajectory.csv`` with ``keep = "folders"``.  ``<key>`` is the
  point's key (:func:`problems.sweepfile.point_key`).  Each folder is written in a
  staging folder and renamed into place: it is complete or absent.
* ``table.csv`` (and ``table.parquet`` when pyarrow imports): one row per point, see :data:`problems.app.sweep_table.COLUMNS`.
* ``sweep.json``: the effective definition, each point's axis values, key, status and message,
  the counts, and statistics (n, median, quartiles, min, max, mean) of the numeric columns.
* plots: ``lines.png`` (one axis) or ``lines-<axis>.png`` (several), ``heatmap.png`` (two axes of a
  product), ``map.png`` (with ``[map]``; for a sweep with parts, all the parts' maps side by side).

A point's status: ``done`` (exit 0), ``not converged`` (3), ``not verified`` (4), ``bad input``
(2; problems the checks cannot see before the run, e.g. agents that meet), all *final*; and
``timeout``, ``memory`` (killed above the memory limit), ``killed`` (by a signal), ``worker died``
(the task killed its Dask worker, again on a retry), ``error`` (exit 1 or another, a bug),
``interrupted``, ``cancelled``, which a re-run retries.  ``invalid``: refused by the checks
(``invalid = "skip"``), never run.  A re-run into the same folder skips the points with a final
status (``--retry-failed`` re-runs all but ``done``), so an interrupted sweep loses nothing that
finished.  Exit status: 0 when every point is ``done`` (or ``invalid`` and skipped), 3 otherwise,
2 for bad input (before anything runs), 130 interrupted (what finished is kept).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from models.trajectory import current_umask

from ..sweepfile import COMBINES, COMMANDS, KEEPS, Part, Point, Sweep, describe, dumps_sweep, expand, load_sweep
from . import interrupts, scratch
from .errors import EXIT_INTERRUPTED, EXIT_NOT_CONVERGED, EXIT_OK, BadInput, first_line
from .flags import number
from .progress import PointProgress
from .sweep_dask import DaskExecutor, default_workers, parse_bytes, require_dask, total_memory
from .sweep_plots import plot_map, plot_part
from .sweep_table import point_row, statistics, table_columns, write_table
from .sweep_worker import task_for

__all__ = ["run_sweep", "run_named", "reproduce_sweeps", "report_lines", "configure_parser", "cmd_sweep", "FINAL"]

# Statuses whose result a re-run would reproduce: not re-run.
FINAL = ("done", "not converged", "not verified", "bad input")


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _part_dir(out: Path, part: Part) -> Path:
    return out / part.name if part.name else out


def _read_record(folder: Path) -> dict | None:
    try:
        return json.loads((folder / "point.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _clean_staging(points_dir: Path):
    """The staging folders of runs that died while storing a point (their pid gone; before the pids, every one)."""
    if points_dir.is_dir():
        scratch.remove_stale(points_dir)
        for p in points_dir.iterdir():
            if p.name.startswith((".stage-", ".old-")):  # the names of gbr before its scratch carried pids
                shutil.rmtree(p, ignore_errors=True)


def _store(points_dir: Path, point: Point, record: dict):
    """Write a point's folder through a staging folder and a rename: it is whole or absent."""
    points_dir.mkdir(parents=True, exist_ok=True)
    stage = scratch.scratch_folder(points_dir / point.key, "staging")
    os.chmod(stage, 0o777 & ~current_umask())  # mkdtemp's 0700 is for the scratch name; the point's folder follows the umask
    files = record.pop("files", {}) or {}
    stderr = record.pop("stderr", "")
    (stage / "problem.toml").write_text(point.toml)
    for name, data in files.items():
        (stage / name).write_bytes(data)
    if stderr.strip():
        (stage / "stderr.txt").write_text(stderr + "\n")
    record = {"key": point.digest, **record, "finished": _now()}
    (stage / "point.json").write_text(json.dumps(record, indent=2, sort_keys=True, default=str) + "\n")
    final = points_dir / point.key
    if final.exists():
        old = scratch.scratch_folder(final, "old")
        os.rmdir(old)
        os.rename(final, old)
        os.rename(stage, final)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.rename(stage, final)
    return record


def _collect(part: Part, folder: Path):
    """Rows of a part from its points' folders (records and summaries)."""
    rows, records = [], {}
    for p in part.points:
        rec = summ = None
        if p.key:
            if p.key not in records:
                pf = folder / "points" / p.key
                rec = _read_record(pf)
                if rec is not None and rec.get("key") != p.digest:
                    rec = None  # a 64-bit prefix collision (or a foreign folder): not this point's
                summ = None
                if rec is not None and (pf / "summary.json").is_file():
                    try:
                        summ = json.loads((pf / "summary.json").read_text())
                    except (OSError, json.JSONDecodeError):
                        summ = None
                records[p.key] = (rec, summ)
            rec, summ = records[p.key]
        rows.append(point_row(p, rec, summ))
    return rows


def _finish_part(folder: Path, sweep: Sweep, part: Part, plots=True, started=None) -> dict:
    """Table, sweep.json and plots of a part from what is on disk; returns its counts and statistics."""
    from .output import write_json
    rows = _collect(part, folder)
    columns = table_columns(part.axes, rows)
    folder.mkdir(parents=True, exist_ok=True)
    files = write_table(folder, columns, rows)
    counts = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    stats = statistics(rows, columns)
    title = f"{sweep.name}/{part.name}" if part.name else sweep.name
    data = {
        "name": sweep.name, "part": part.name or None, "description": sweep.description, "source": sweep.source,
        "definition": part.definition(), "base_problem": part.base_doc, "columns": columns, "counts": counts, "stats": stats,
        "updated": _now(), "started": started,
        "points": [{"index": p.index + 1, "values": p.values, "key": p.key, "status": r["status"], "message": r.get("message")}
                   for p, r in zip(part.points, rows)],
    }
    write_json(folder / "sweep.json", data)
    if plots:
        try:
            files += plot_part(folder, part, rows, title)
            if part.map and not sweep.composite:
                plot_map(folder / "map.png", [(part, rows)], title)
                files.append(folder / "map.png")
        except Exception as exc:  # noqa: BLE001 - a plot must not lose a table
            print(f"gbr: warning: plots of {title} not drawn ({type(exc).__name__}: {exc})", file=sys.stderr)
    return {"rows": rows, "columns": columns, "counts": counts, "stats": stats, "files": files}


class SweepInterrupted(KeyboardInterrupt):
    """An interrupted sweep, once what finished is written: ``kept`` (the points with a record, this run's and before),
    ``ran`` (this run's), ``total`` (the points to have), ``out`` (the sweep's folder)."""

    def __init__(self, kept: list, ran: list, total: int, out: Path):
        super().__init__()
        self.kept, self.ran, self.total, self.out = kept, ran, total, out

    def line(self) -> str:
        where = self.out / "table.csv"
        if not self.kept:
            return f"no point had finished; {where} lists the {self.total} points, pending (a re-run runs them)"
        names = "; ".join(describe(p.values) for p in self.ran[:3]) + (f"; and {len(self.ran) - 3} more" if len(self.ran) > 3 else "")
        this_run = f" ({len(self.ran)} of them in this run: {names})" if self.ran else " (none in this run)"
        return (f"kept the {len(self.kept)} of {self.total} points that had finished{this_run}, in {where}; "
                f"the other {self.total - len(self.kept)} are pending (a re-run resumes them)")


def run_sweep(sweep: Sweep, out, *, scheduler=None, workers=None, memory_limit=None, python=None, blas=None, retry_failed=False,
              quiet=False, plots=True, allowed_failures=1, stream=None, executor=None, force=False) -> dict:
    """Run the sweep's points that have not finished into ``out`` and write its tables, sweep.json and plots.

    Returns ``{"exit": 0 | 3, "parts": {name: {counts, stats, rows, ...}}, "ran": n, "skipped": n, "seconds": s}``.
    ``executor``: where the points run (default a :class:`problems.app.sweep_dask.DaskExecutor` of ``scheduler``,
    ``workers``, the memory limit and ``allowed_failures``; :class:`problems.app.sweep_dask.InProcessExecutor` runs
    them here).  ``out`` must be new, empty or a sweep folder of gbr's (its marker, :mod:`problems.app.staging`), unless
    ``force``.  A KeyboardInterrupt cancels the rest, writes what finished, and propagates as :class:`SweepInterrupted`,
    which names it.  From a script, call it under ``if __name__ == "__main__":``: the LocalCluster spawns its workers,
    which import the main module (the ``gbr`` command and ``python -m`` have the guard).
    """
    from .staging import claim

    out = claim(out, "sweep", "sweep", force)
    for part in sweep.parts:
        if not part.points:
            expand(part)
    started = _now()
    todo, finished_before = [], 0
    seen = set()
    for part in sweep.parts:
        folder = _part_dir(out, part)
        _clean_staging(folder / "points")
        for p in part.points:
            if not p.key or (part.name, p.key) in seen:
                continue
            seen.add((part.name, p.key))
            if _finished(folder, p, retry_failed):
                finished_before += 1
            else:
                todo.append((part, p))
    # sweep.json before anything runs: the definition and every point's key (pending or finished).
    for part in sweep.parts:
        _finish_part(_part_dir(out, part), sweep, part, plots=False, started=started)
    mem_point = parse_bytes(memory_limit)
    if mem_point is None and not scheduler:
        total = total_memory()
        n = min(workers or default_workers(), max(1, len(todo)))
        mem_point = total // n if total else None
    say = (lambda text: None) if quiet else (lambda text: print(text, flush=True, file=stream or sys.stdout))
    say(f"sweep {sweep.name}: {finished_before + len(todo)} points to have"
        + (f" ({finished_before} finished before, {len(todo)} to run)" if finished_before else f", {len(todo)} to run")
        + f" -> {out}" + (f" on {scheduler}" if scheduler else ""))
    elapsed = 0.0
    t0 = time.monotonic()
    if todo:
        # The points' scratch folders, in one folder of this process's: removed at the end, or by whoever ends it; those of
        # sweeps killed outright go now.
        scratch.remove_stale(tempfile.gettempdir(), temp=True)
        root = scratch.temp_root("sweep")
        tasks = [task_for(part, p, mem_point, python, blas, scratch=str(root)) for part, p in todo]
        progress = PointProgress(f"sweep {sweep.name}", len(todo), finished_before, quiet, stream)
        last_write = [time.monotonic()]
        stored = []

        def on_result(i, record):
            part, p = todo[i]
            _store(_part_dir(out, part) / "points", p, record)
            stored.append(p)
            interrupts.note(f"{len(stored)} point(s) of this run are stored in {out}/points (a re-run resumes the others)")
            interrupts.phase("point stored")
            if time.monotonic() - last_write[0] > 30:  # keep sweep.json and the table current during long sweeps
                for q in sweep.parts:
                    _finish_part(_part_dir(out, q), sweep, q, plots=False, started=started)
                last_write[0] = time.monotonic()

        try:
            interrupts.phase("points")
            executor = executor or DaskExecutor(scheduler, workers, mem_point, allowed_failures)
            elapsed = executor.run(tasks, on_result, progress)
        except KeyboardInterrupt:
            progress.close()
            for part in sweep.parts:
                _finish_part(_part_dir(out, part), sweep, part, plots=False, started=started)
            kept = [p for part in sweep.parts for p in part.points if p.key and _read_record(_part_dir(out, part) / "points" / p.key)]
            raise SweepInterrupted(kept, stored, finished_before + len(todo), out) from None
        except BaseException:
            progress.close()
            for part in sweep.parts:
                _finish_part(_part_dir(out, part), sweep, part, plots=False, started=started)
            raise
        finally:
            shutil.rmtree(root, ignore_errors=True)
        progress.update(progress.done, progress.failed, 0, force=True)
        progress.close()
    interrupts.phase("tables and plots")
    result = {"parts": {}, "ran": len(todo), "skipped": finished_before, "seconds": elapsed, "wall": time.monotonic() - t0}
    parts_rows = []
    bad = 0
    for part in sweep.parts:
        info = _finish_part(_part_dir(out, part), sweep, part, plots=plots, started=started)
        result["parts"][part.name] = info
        parts_rows.append((part, info["rows"]))
        bad += sum(1 for r in info["rows"] if r["status"] not in ("done", "invalid"))
    if sweep.composite:
        from .output import write_json

        top = {"name": sweep.name, "description": sweep.description, "definition": sweep.definition(), "updated": _now(),
               "parts": {part.name: {"folder": part.name, "counts": result["parts"][part.name]["counts"]} for part in sweep.parts}}
        write_json(out / "sweep.json", top)
        if plots and any(p.map for p in sweep.parts):
            try:
                plot_map(out / "map.png", parts_rows, sweep.name)
            except Exception as exc:  # noqa: BLE001
                print(f"gbr: warning: map.png not drawn ({type(exc).__name__}: {exc})", file=sys.stderr)
    result["exit"] = EXIT_NOT_CONVERGED if bad else EXIT_OK  # gbr's status for "not every point is done"
    if not quiet:
        for line in report_lines(sweep, result, out):
            say(line)
    return result


_HEADLINE = ("J", "final_time", "miss", "final_error", "running_unweighted", "t_radius_exceeds", "max_herd_radius", "closest_time", "seconds")


def report_lines(sweep: Sweep, result: dict, out: Path) -> list:
    lines = []
    for part in sweep.parts:
        info = result["parts"][part.name]
        label = f"{sweep.name}/{part.name}" if part.name else sweep.name
        counts = ", ".join(f"{n} {s}" for s, n in sorted(info["counts"].items(), key=lambda kv: -kv[1]))
        lines.append(f"{label}: {len(info['rows'])} points: {counts}; {_part_dir(out, part) / 'table.csv'}")
        for c in _HEADLINE:
            s = info["stats"].get(c)
            if s and s["n"] > 1 and s["max"] > s["min"]:
                lines.append(f"  {c:>18}: median {s['median']:.4g}  [q1 {s['q1']:.4g}, q3 {s['q3']:.4g}]  min {s['min']:.4g}  max {s['max']:.4g}"
                             f"  (n = {s['n']}{', ' + str(s['missing']) + ' without' if s['missing'] else ''})")
        if "reached" in info["stats"]:
            s = info["stats"]["reached"]
            lines.append(f"  {'reached':>18}: {s['true']} of {s['n']} done points")
        failed = [r for r in info["rows"] if r["status"] not in ("done", "invalid")]
        for r in failed[:5]:
            lines.append(f"  failed: {describe({k: r[k] for k in part.axes})}: {r['status']}: {r.get('message') or ''}")
        if len(failed) > 5:
            lines.append(f"  ... and {len(failed) - 5} more failed (table.csv, status column)")
    return lines


def run_named(name: str, out=None, **options) -> dict:
    """Run the named sweep ``name`` (:mod:`problems.sweeps`) into ``out`` (default ``results/sweeps/<name>``); see :func:`run_sweep`."""
    sweep = load_sweep(name)
    return run_sweep(sweep, Path(out) if out else Path("results") / "sweeps" / sweep.name, **options)


def reproduce_sweeps(out, names=None, args=None) -> int:
    """For ``gbr reproduce``: run the named sweeps (default :data:`problems.sweeps.REPRODUCE`) into ``out/sweeps/<name>``.

    Returns 0 when every point of every sweep is done, else 3.  Without Dask, says so on stderr
    and returns 0 (the sweeps are skipped, the rest of ``gbr reproduce`` is not affected).
    """
    from .. import sweeps as named

    try:
        require_dask()
    except BadInput as exc:
        print(f"gbr: sweeps skipped: {exc}", file=sys.stderr)
        return 0
    status = 0
    for name in names or named.REPRODUCE:
        res = run_named(name, Path(out) / "sweeps" / name, quiet=getattr(args, "quiet", False), blas=getattr(args, "blas", None))
        status = max(status, res["exit"])
    return status


def configure_parser(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The arguments of ``gbr sweep`` (on a parser made by ``sub.add_parser("sweep", ...)``); sets ``func`` to :func:`cmd_sweep`."""
    p.add_argument("sweep", nargs="?", metavar="SWEEP|NAME|FILE",
                   help="a sweep file, a named sweep (--list), or a problem (named or a file) with --vary")
    p.add_argument("--vary", action="append", default=[], metavar="KEY=VALUES",
                   help="an axis: KEY=V1,V2,... or KEY=START:STOP[:STEP] (STOP excluded); repeat for more axes")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a problem-file key set in every point")
    # dest run_command: the gbr parser keeps the subcommand's name in args.command
    p.add_argument("--command", dest="run_command", choices=COMMANDS, help="gbr solve or gbr simulate each point (default: the sweep's)")
    p.add_argument("--combine", choices=COMBINES, help="product of the axes (default) or zip")
    p.add_argument("--keep", choices=KEEPS, help="summary (default) or folders (each point's trajectory.csv too)")
    p.add_argument("--wall-limit", type=number("a number of seconds per point", 0, above=True), metavar="S",
                   help="seconds per point (default: the sweep's, else 600)")
    p.add_argument("--samples", type=int, metavar="N", help="simulation output nodes (default 1001)")
    p.add_argument("--out", metavar="DIR", help="the sweep's folder (default out/sweeps/<name>); a re-run into it resumes")
    p.add_argument("--force", action="store_true", help="write into --out even when gbr did not write that folder")
    p.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask cluster (tcp://host:8786); default: a LocalCluster")
    p.add_argument("--workers", type=number("a number of worker processes", 1, integer=True), metavar="N",
                   help="LocalCluster worker processes (default: the cores), one thread each")
    p.add_argument("--memory-limit", metavar="SIZE", help="per worker and per point, e.g. 4GB (default: the memory / workers)")
    p.add_argument("--python", metavar="PATH", help="the interpreter that runs each point on the workers (default: the worker's own)")
    p.add_argument("--retry-failed", action="store_true", help="also re-run points that did not converge, were not verified or were bad input")
    p.add_argument("--dry-run", action="store_true", help="list the points (and which are finished) without running")
    p.add_argument("--show", action="store_true", help="print the sweep as a TOML sweep file")
    p.add_argument("--list", action="store_true", help="the named sweeps")
    p.add_argument("--no-plot", action="store_true", help="write no PNG")
    p.add_argument("--benchmark", type=number("a number of points", 1, integer=True), nargs="?", const=100, metavar="N",
                   help="N cheap points on the LocalCluster against one after another; writes OUT/sweep-bench.json (OUT default results)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=cmd_sweep)
    return p


def cmd_sweep(args) -> int:
    """``gbr sweep``: exit 0 every point done, 3 some point failed, 2 bad input (raised as BadInput / ProblemFileError),
    130 interrupted (what finished is kept, and named)."""
    from .. import sweeps as named
    from .staging import claim, prepare

    if getattr(args, "list", False):
        rows = named.entries()
        width = max(len(r["name"]) for r in rows)
        for r in rows:
            parts = f" [parts: {', '.join(r['parts'])}]" if r["parts"] else ""
            print(f"{r['name']:<{width + 2}}{r['description']}{parts}")
        return 0
    _check_cluster_flags(args)
    if getattr(args, "benchmark", None) is not None:
        from .sweep_benchmark import benchmark_sweep

        require_dask()
        out = claim(args.out or "results", "bench", "sweep --benchmark", args.force)
        benchmark_sweep(args.benchmark, out, args.workers, args.quiet)
        return 0
    if not args.sweep:
        raise BadInput("give a sweep file, a named sweep (`gbr sweep --list`), or a problem with --vary KEY=V1,V2,...")
    if args.samples is not None:
        from .runner import check_samples

        check_samples(args.samples)
    overrides = {"command": args.run_command, "combine": args.combine, "keep": args.keep, "wall_limit": args.wall_limit, "samples": args.samples}
    sweep = load_sweep(args.sweep, args.vary, args.set, overrides)
    if args.show:
        sys.stdout.write(dumps_sweep(sweep))
        return 0
    for part in sweep.parts:
        expand(part)
    out = Path(args.out) if args.out else Path("out") / "sweeps" / sweep.name
    if args.dry_run:
        for part in sweep.parts:
            folder = _part_dir(out, part)
            n_final = 0
            for p in part.points:
                rec = _read_record(folder / "points" / p.key) if p.key else None
                status = "invalid" if p.error else (rec or {}).get("status", "to run")
                n_final += status in FINAL
                print(f"{(part.name + ' ') if part.name else ''}{p.index + 1:>5}  {p.key or '-':<16}  {status:<14} {describe(p.values)}")
            valid = sum(1 for p in part.points if p.key)
            print(f"{sweep.name}{'/' + part.name if part.name else ''}: {len(part.points)} points, {valid} valid, {n_final} finished -> {folder}")
        return 0
    out = prepare(out, "sweep", "sweep", args.force)  # a folder of the user's is refused before anything is written
    if any(not _finished(_part_dir(out, part), p) for part in sweep.parts for p in part.points if p.key):
        require_dask()
        _check_python(args)
        _check_scheduler(args)
    try:
        result = run_sweep(sweep, out, scheduler=args.scheduler, workers=args.workers, memory_limit=args.memory_limit, python=args.python,
                           blas=getattr(args, "blas", None) if getattr(args, "blas", None) == "casadi" else None,
                           retry_failed=args.retry_failed, quiet=args.quiet, plots=not args.no_plot, force=args.force)
    except SweepInterrupted as exc:
        # run_sweep has written what finished: unlike the other commands', this run leaves something behind, and says what.
        print(f"gbr: interrupted while the points ran; {exc.line()}", file=sys.stderr)
        return EXIT_INTERRUPTED
    failed = [r for info in result["parts"].values() for r in info["rows"] if r["status"] not in ("done", "invalid")]
    if failed and len(failed) == sum(len(info["rows"]) for info in result["parts"].values()):
        # Every point failed: say so where errors go, with the first reason (the table has them all).
        print(f"gbr: every point failed; the first: {failed[0]['status']}: {failed[0].get('message') or 'no message'} "
              f"({out / 'table.csv'} has each one's)", file=sys.stderr)
    return result["exit"]


# The smallest memory a point may be given: less than a process of gbr takes before it solves anything.
MIN_POINT_MEMORY = 200 * 2**20


def _check_cluster_flags(args) -> None:
    """The cluster's flags, checked before the sweep's folder is written: each one a value that can apply."""
    if args.scheduler is not None and args.workers is not None:
        raise BadInput("--workers does not apply with --scheduler: the cluster at that address has its own workers; drop one of them")
    if args.memory_limit is not None:
        size = parse_bytes(args.memory_limit)
        if size < MIN_POINT_MEMORY:
            raise BadInput(f"--memory-limit {args.memory_limit}: {size:,} bytes per worker is less than the {MIN_POINT_MEMORY // 2**20} MiB "
                           "a point's process needs before it solves anything; give e.g. 2GB")
        if args.scheduler is not None:
            raise BadInput("--memory-limit does not apply with --scheduler: the cluster's workers have their own limits; drop one of them")


def _check_python(args) -> None:
    """``--python``: a program that exists here and may be run (checked for a LocalCluster, whose workers run here; one that
    runs but cannot run gbr shows in every point's message, and the closing line on stderr says so)."""
    if args.python is None or args.scheduler is not None:
        return
    import shutil as _shutil

    if _shutil.which(args.python) is None:
        raise BadInput(f"--python {args.python}: no such program (or it is not executable); give the path of a Python interpreter "
                       "with gbr's dependencies, or drop --python for the workers' own")


def _check_scheduler(args) -> None:
    """``--scheduler``: a Dask scheduler this process can reach, connected to once before the sweep's folder is written."""
    if args.scheduler is None:
        return
    distributed = require_dask()
    fix = "give the address a running `dask scheduler` prints (tcp://HOST:8786), or drop --scheduler for a LocalCluster"
    try:
        client = distributed.Client(args.scheduler, timeout="10s")
    except Exception as exc:  # noqa: BLE001 - any failure to connect is the address's: say which and why
        raise BadInput(f"--scheduler {args.scheduler}: cannot connect ({type(exc).__name__}: {first_line(exc)}); {fix}") from None
    client.close()


def _finished(folder: Path, point: Point, retry_failed: bool = False) -> bool:
    """Whether the point's folder holds its record with a status a re-run keeps (with ``retry_failed``: only "done")."""
    rec = _read_record(folder / "points" / point.key)
    return rec is not None and rec.get("key") == point.digest and (rec.get("status") == "done" if retry_failed else rec.get("status") in FINAL)
