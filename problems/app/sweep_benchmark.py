"""``gbr sweep --benchmark N``: what the Dask executor gains over running the same points one after another."""

from __future__ import annotations

import datetime as _dt
import os
import time
from pathlib import Path

__all__ = ["benchmark_sweep"]


def benchmark_sweep(n: int = 100, out="results", workers=None, quiet=False, blocks: int = 10) -> dict:
    """``n`` cheap points (Figure 3's off-bang-off simulation over ``n`` values of t_off) on a LocalCluster against the same
    points one after another in this process, through the same runner (:func:`problems.app.sweep_worker.run_point`: a process
    per point, both ways).

    The points go in ``blocks`` blocks, each run both ways, in alternating order (parallel first in
    even blocks, sequential first in odd ones): on a shared machine, load from other work then weighs on
    both alike (``blocks = 1``: the whole sweep, then the whole sequence).  One LocalCluster (``workers``
    processes, one thread each) serves every block; its start-up is timed apart.  Writes
    ``out/sweep-bench.json``: the wall times, their ratio sequential / parallel (with and without the
    cluster's start-up), cores, workers, per-block times and load averages.
    """
    import logging

    import numpy as np

    from ..sweepfile import expand, parse_sweep, tidy
    from .output import write_json
    from .sweep_dask import DaskExecutor, default_workers, require_dask
    from .sweep_worker import run_point, task_for

    distributed = require_dask()
    out = Path(out)
    values = [tidy(2.5 + (13.0 - 2.5) * k / max(1, n - 1)) for k in range(n)]
    doc = {"name": "sweep-bench", "base": "fig3", "command": "simulate", "wall_limit": 120, "axes": {"schedule.t_off": values}}
    part = parse_sweep(doc, "<benchmark>").parts[0]
    expand(part)
    cores = default_workers()
    workers = workers or cores
    blocks = max(1, min(int(blocks), n))
    tasks = [task_for(part, p, None, None, None) for p in part.points]
    chunks = [list(c) for c in np.array_split(np.arange(n), blocks)]
    say = (lambda text: None) if quiet else (lambda text: print(text, flush=True))
    say(f"benchmark: {n} points (gbr simulate of fig3, each in its own process) on a LocalCluster of {workers} workers "
        f"against one after another, in {blocks} alternating block(s)")
    run_point(tasks[0])  # warm the file caches for both
    t0 = time.monotonic()
    cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                                       silence_logs=logging.ERROR)
    with distributed.Client(cluster) as client:
        client.wait_for_workers(workers)
        client.run(lambda: __import__("problems.app.sweep_worker"))  # what a worker imports for its first task, as a sweep's start-up
    startup = time.monotonic() - t0
    parallel = sequential = 0.0
    per_block, seconds, status = [], [], {"parallel": [], "sequential": []}
    try:
        for b, chunk in enumerate(chunks):
            block = {"points": len(chunk), "load_before": os.getloadavg()[0]}
            for way in (("parallel", "sequential") if b % 2 == 0 else ("sequential", "parallel")):
                t1 = time.monotonic()
                if way == "parallel":
                    got = []
                    DaskExecutor(scheduler=cluster.scheduler_address).run([tasks[i] for i in chunk], lambda i, rec: got.append(rec["status"]))
                    status["parallel"] += got
                else:
                    for i in chunk:
                        rec = run_point(tasks[i])
                        seconds.append(rec.get("seconds"))
                        status["sequential"].append(rec["status"])
                block[way + "_s"] = time.monotonic() - t1
            parallel += block["parallel_s"]
            sequential += block["sequential_s"]
            block["load_after"] = os.getloadavg()[0]
            per_block.append(block)
            say(f"  block {b + 1}/{len(chunks)}: parallel {block['parallel_s']:.1f} s, sequential {block['sequential_s']:.1f} s "
                f"(load {block['load_before']:.1f} -> {block['load_after']:.1f})")
    finally:
        cluster.close()
    data = {
        "points": n, "blocks": len(chunks),
        "point": "gbr simulate fig3 (1x1 off-bang-off, 1001 samples), schedule.t_off over [2.5, 13]; each point in its own process",
        "cores": cores, "workers": workers, "threads_per_worker": 1,
        "cluster_startup_s": startup, "parallel_s": parallel, "sequential_s": sequential,
        "ratio": sequential / (parallel + startup), "ratio_without_startup": sequential / parallel,
        "point_median_s": float(np.median([s for s in seconds if s is not None])),
        "done": {way: v.count("done") for way, v in status.items()},
        "per_block": per_block,
        "measured": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "sweep-bench.json", data)
    say(f"  parallel {parallel:.1f} s (+ {startup:.1f} s cluster start-up), sequential {sequential:.1f} s: ratio {data['ratio']:.2f} "
        f"({data['ratio_without_startup']:.2f} without the start-up) on {cores} cores -> {out / 'sweep-bench.json'}")
    return data
