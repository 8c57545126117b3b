"""``gbr bench``: build and solve times of the named problems (median of several runs), results/bench.json.

Targets (issue 3, 2 cores): Figure 7 build + solve <= 1 s with either
transcription, Figures 8-9 <= 2 s, Figure 10 <= 5 s.  (A side-by-side rockit
timing, the optional ``peer`` extra, is not implemented yet.)
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

from .output import write_json

__all__ = ["main", "bench_guidance", "GUIDANCE_TARGETS"]

GUIDANCE_TARGETS = {"fig7": 1.0, "fig8a": 2.0, "fig8b": 2.0, "fig9a": 2.0, "fig9b": 2.0, "fig10a": 5.0, "fig10b": 5.0}
TRANSCRIPTIONS = ("collocation", "multiple-shooting")


def bench_guidance(aliases, repeats: int = 5, quiet: bool = False) -> list[dict]:
    from ocp import solve

    from . import catalog

    rows = []
    for alias in aliases:
        for transcription in TRANSCRIPTIONS:
            spec = catalog.get(alias, {"transcription": transcription})
            runs = []
            for _ in range(repeats):
                sol = solve(spec.problem(), spec.method(), spec.warm_start(), spec.solver())
                runs.append(sol)
            build = statistics.median(s.seconds["build"] for s in runs)
            warm = statistics.median(s.seconds["warm_start"] for s in runs)
            solve_s = statistics.median(s.seconds["solve"] for s in runs)
            total = statistics.median(s.seconds["build"] + s.seconds["warm_start"] + s.seconds["solve"] for s in runs)
            last = runs[-1]
            row = {
                "problem": alias,
                "transcription": transcription,
                "build_s": build,
                "warm_start_s": warm,
                "solve_s": solve_s,
                "total_s": total,
                "target_s": GUIDANCE_TARGETS.get(alias),
                "met": total <= GUIDANCE_TARGETS.get(alias, float("inf")),
                "iterations": last.iterations,
                "status": last.status,
                "J": last.cost["total"],
                "final_time": last.final_time,
                "repeats": repeats,
            }
            rows.append(row)
            if not quiet:
                print(f"{alias:<8}{transcription:<19} build {build:6.3f} s  warm {warm:6.3f} s  solve {solve_s:6.3f} s  "
                      f"total {total:6.3f} s (target {row['target_s']} s)  {last.iterations:4d} it  {last.status}", flush=True)
    return rows


def main(args) -> int:
    out = Path(getattr(args, "out", "results"))
    repeats = int(getattr(args, "repeats", 5))
    if getattr(args, "scale", False):
        from .bench import run_scale

        run_scale(out_dir=out)
        return 0
    only = [s.strip() for s in args.only.split(",")] if getattr(args, "only", None) else list(GUIDANCE_TARGETS)
    t0 = time.perf_counter()
    rows = bench_guidance(only, repeats)
    result = {"guidance": rows, "repeats": repeats, "wall_s": time.perf_counter() - t0}
    try:
        from .bench import bench_stabilization

        result["stabilization"] = bench_stabilization(["fig11", "fig12", "fig13", "fig14", "fig15"], repeats=1)
    except ImportError:
        pass
    write_json(out / "bench.json", result)
    print(f"wrote {out / 'bench.json'}")
    return 0
