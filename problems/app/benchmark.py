"""``gbr bench``: build and solve times of the named problems (medians of several runs), and the herd scale study.

``gbr bench`` times every guidance problem with both transcriptions and every
stabilisation problem with its own settings, and writes ``results/bench.json``.
Where rockit is installed (the ``peer`` extra), Figure 7 is also timed in rockit
with both transcriptions, the same way (:mod:`problems.app.peer`); bench.json's
``peer`` section has those rows and each one's ``rockit_over_gbr`` (the ratio of
the totals).  bench.json's ``world`` rows time the scenarios of issue 27 (``obstacle``, ``gate``,
``gate-16``) against :data:`WORLD_TARGETS`; the pond's target is twice Figure 7's collocation total of the same run.
``gbr bench --scale`` solves the Figure 14 set-up (4 drivers, a seeded uniform
herd in [-0.2, 0.2]^2, stabilisation at (1, 1), t_f = 40) for N = 4 ... 128
evaders, each by single shooting (the reduced space, :mod:`ocp.reduced`) and by
collocation (``--methods`` picks), and writes ``scaling.csv``, ``scaling.json``
(rows, and per method the fitted exponents of the converged rows) and
``scaling.png`` (log-log time and peak memory against N; ``scaling-collocation.png``
for collocation).

Each solve runs in a child process, so that its peak memory (the child's
maximum resident set size) is its own, and so that one solve's caches do not
speed up the next.  A solve slower than ``SLOW_SECONDS`` is not repeated (the
row says how many runs its median is of).

BLAS: a gbr child calls :func:`ocp.blas.activate` before it solves (numpy's OpenBLAS
under MUMPS, as the ``gbr`` command does), unless ``gbr --blas casadi bench`` (or
``GBR_BLAS=casadi``); a rockit child does not, so rockit runs as a rockit user would,
on casadi's own BLAS, unless ``gbr bench --peer-blas numpy``.  Every row's ``blas``
says whether the shim was on in its process (``ocp.blas.status()["active"]``).

The MPC rows (bench.json's ``mpc``): the closed loop of :mod:`ocp.mpc` on fig7 (K = 40, Δt = 0.1) and fig13
(its receding 10-s window, Δt = 0.4), no mismatch; each step's IPOPT time, median and maximum (issue 20's
targets: 50 ms and 0.5 s).

Targets (2 cores): issue 3 -- Figure 7 build + solve <= 1 s with either
transcription, Figures 8-9 <= 2 s, Figure 10 <= 5 s; issue 5 -- Figure 13 <= 5 s,
Figures 14 and 15 <= 60 s, 4 x 64 <= 10 minutes and 8 GB; issue 27 -- obstacle <= 2 x Figure 7,
gate <= 60 s, gate-16 <= 120 s.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import statistics
import time
from datetime import datetime, timezone
from pathlib import Path

from ocp import outcome

from .. import catalog
from ..tomlfile import from_dict
from .errors import BadInput
from .output import write_json
from .progress import Items

__all__ = ["main", "bench_guidance", "bench_stabilization", "bench_peer", "run_scale", "GUIDANCE_TARGETS", "STABILIZATION_TARGETS", "WORLD_TARGETS", "SCALE_SIZES"]

GUIDANCE_TARGETS = {"fig7": 1.0, "fig8a": 2.0, "fig8b": 2.0, "fig9a": 2.0, "fig9b": 2.0, "fig10a": 5.0, "fig10b": 5.0}
STABILIZATION_TARGETS = {"fig11": None, "fig12": None, "fig13": 5.0, "fig14": 60.0, "fig15": 60.0}
# Herding in a world (issue 27): the pond within twice Figure 7's time measured in the same run (its collocation
# row), the gates in seconds on 2 cores.
WORLD_TARGETS = {"obstacle": {"times": 2.0, "of": "fig7"}, "gate": {"seconds": 60.0}, "gate-16": {"seconds": 120.0}}
# The herds and the gates take a minute or more each: `gbr bench` leaves them out, and runs the other problems with one transcription
# (collocation; fig7 with both, for the peer): the quick look, whose duration bench.json's quick_look records (what
# gbr bench --help and the README quote); --all runs everything.
HERDS = ("fig14", "fig15", "gate", "gate-16")
TRANSCRIPTIONS = ("collocation", "multiple-shooting")
SCALE_SIZES = (4, 8, 16, 32, 64, 128)
# The methods of the scale study (issue 18): the reduced space beside collocation.
SCALE_METHODS = ("single-shooting", "collocation")
SCALE_TARGET = {"N": 64, "seconds": 600.0, "peak_gb": 8.0}
SLOW_SECONDS = 120.0
# Where a bench writes unless told (--out results updates the tracked results/).
DEFAULT_OUT = Path("out") / "bench"
# The problem also timed in a peer tool (rockit, when installed): issue 3's comparison.
PEER_PROBLEM = "fig7"
# The closed loop's real-time targets: median step solve of fig7 at a step of 0.1, of fig13 at 0.4 (ocp.mpc), and of the
# herd of fig18-mpc (its comparison's set-up in the reduced space, without the plant's mismatch) at 1.0 (issue 28).
MPC_BENCH = {"fig7": {"step": 0.1, "intervals": 40, "median_s": 0.05}, "fig13": {"step": 0.4, "intervals": None, "median_s": 0.5},
             "fig18-mpc": {"step": 1.0, "intervals": None, "median_s": 0.2}}
# A solve of the benchmark stops here (IPOPT's max_wall_time), so one bad case cannot hold up the rest.
WALL_LIMIT = 900.0


# --------------------------------------------------------------------------- one solve, in a child process


def _peak_gb() -> float:
    """This process's peak resident memory so far (Linux reports kilobytes)."""
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6


def _stamp(row: dict, wall_limit: float) -> None:
    """When a row was measured (UTC) and under which wall-clock limit: rows of older runs are kept beside new ones."""
    row["measured"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
    row["wall_limit_s"] = float(wall_limit)


def _solve_once(spec_dict: dict, wall_limit: float) -> dict:
    """Build, warm-start, solve and verify one problem; the child's own peak memory with it."""
    from dataclasses import replace

    from ocp import blas, solve

    spec = from_dict(spec_dict)
    solver = replace(spec.solver(), time_limit=float(wall_limit))
    sol = solve(spec.problem(), spec.method(), spec.warm_start(), solver)
    v = sol.verification
    return {
        "status": sol.status,
        "success": bool(sol.accepted),
        "accepted": bool(sol.accepted),
        "converged": bool(sol.converged),
        "verified": bool(sol.verified),
        "iterations": int(sol.iterations),
        "seconds": dict(sol.seconds),
        "timing": dict(sol.raw.get("timing", {})),
        "n_variables": int(sol.raw.get("n_variables", 0)),
        "n_constraints": int(sol.raw.get("n_constraints", 0)),
        "cost": dict(sol.cost),
        "running_unweighted": float(sol.running_unweighted),
        "final_time": float(sol.final_time),
        "miss": float(sol.miss),
        "max_position_error": float(v.get("max_position_error", math.inf)),
        "max_interval_error": float(v.get("max_interval_error", math.inf)),
        "peak_gb": _peak_gb(),
        "method": sol.method.describe(),
        "blas": bool(blas.status()["active"]),
    }


def _solve_peer_once(spec_dict: dict, transcription: str, wall_limit: float) -> dict:
    """The same problem in rockit (:func:`problems.app.peer.solve_fig7_rockit`), in :func:`_solve_once`'s shape."""
    from ocp import blas

    from .peer import solve_fig7_rockit

    r = solve_fig7_rockit(transcription, spec=from_dict(spec_dict), ipopt_options={"ipopt.max_wall_time": float(wall_limit)})
    out = {k: v for k, v in r.items() if not k.endswith("_s")}
    out["seconds"] = {"build": r["build_s"], "warm_start": r["warm_start_s"], "solve": r["solve_s"]}
    out["peak_gb"] = _peak_gb()
    out["blas"] = bool(blas.status()["active"])
    return out


def _child(queue, spec_dict, wall_limit, peer=None, blas="numpy"):
    try:
        if blas == "numpy":  # before anything loads IPOPT in this process
            from ocp import blas as shim

            shim.activate()
        if peer == "mpc":  # not a peer: the closed loop of ocp.mpc on gbr's own BLAS
            from ocp import blas as shim
            from ocp.mpc import bench_mpc

            spec = from_dict(spec_dict)
            row = bench_mpc(spec.problem(), spec.plant(), spec.mpc_options(), spec.method(), spec.warm_start(), spec.solver())
            queue.put(row | {"peak_gb": _peak_gb(), "blas": bool(shim.status()["active"])})
            return
        queue.put(_solve_once(spec_dict, wall_limit) if peer is None else _solve_peer_once(spec_dict, peer, wall_limit))
    except BaseException as exc:  # report, do not hang the parent
        queue.put({"error": f"{type(exc).__name__}: {exc}"})


def run_isolated(spec_dict: dict, wall_limit: float = WALL_LIMIT, peer: str | None = None, blas: str = "numpy") -> dict:
    """:func:`_solve_once` in a fresh process (spawned: nothing inherited but the problem).

    ``peer`` (a transcription name): solve the problem in rockit instead, with that transcription.
    ``blas``: "numpy" activates :mod:`ocp.blas` in the child before the solve, "casadi" leaves casadi's BLAS.
    """
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=_child, args=(queue, spec_dict, wall_limit, peer, blas))
    proc.start()
    try:
        result = queue.get(timeout=wall_limit + 600.0)
    except Exception:
        proc.kill()
        result = {"error": "no result from the child process (killed after the wall limit)"}
    proc.join()
    return result


def _work_seconds(seconds: dict) -> float:
    """What a user waits for: build + warm start + solve (verification not included)."""
    return sum(seconds.get(k, 0.0) for k in ("build", "warm_start", "solve"))


def _timed(spec_dict: dict, repeats: int, wall_limit: float, peer: str | None = None, blas: str = "numpy") -> dict:
    """Median of up to ``repeats`` isolated runs (one only when the first is slower than SLOW_SECONDS)."""
    runs = []
    for _ in range(max(1, int(repeats))):
        r = run_isolated(spec_dict, wall_limit, peer, blas)
        runs.append(r)
        if "error" in r or _work_seconds(r["seconds"]) > SLOW_SECONDS:
            break
    ok = [r for r in runs if "error" not in r]
    if not ok:
        return {"error": runs[-1]["error"], "runs": len(runs)}
    last = ok[-1]

    def med(key):
        return statistics.median(r["seconds"].get(key, 0.0) for r in ok)

    return {
        **{k: v for k, v in last.items() if k not in ("seconds",)},
        "build_s": med("build"),
        "warm_start_s": med("warm_start"),
        "solve_s": med("solve"),
        "total_s": statistics.median(_work_seconds(r["seconds"]) for r in ok),
        "peak_gb": max(r["peak_gb"] for r in ok),
        "runs": len(ok),
    }


def _line(row: dict) -> str:
    if "error" in row:
        return f"{row['problem']:<7} {row.get('transcription', ''):<19} ERROR {row['error']}"
    target = row.get("target_s")
    goal = "target –" if target is None else f"target {target:g} s{' met' if row['met'] else ' NOT met'}"
    runs = "one run" if row["runs"] == 1 else f"median of {row['runs']}"
    return (f"{row['problem']:<7} {row.get('transcription', ''):<19} build {row['build_s']:6.2f} s  warm {row['warm_start_s']:6.2f} s  "
            f"solve {row['solve_s']:7.2f} s  total {row['total_s']:7.2f} s ({goal}, {runs})  "
            f"{row['iterations']:4d} it  {row['peak_gb']:.2f} GB  {row['status']}")


# --------------------------------------------------------------------------- the named problems


def bench_guidance(aliases, repeats: int = 5, quiet: bool = False, wall_limit: float = WALL_LIMIT, blas: str = "numpy",
                   both: bool = True) -> list[dict]:
    """Each guidance problem with both transcriptions, or (``both`` false) with collocation only, fig7 always with both (the peer's)."""
    pairs = [(a, t) for a in aliases for t in TRANSCRIPTIONS if both or a == PEER_PROBLEM or t == TRANSCRIPTIONS[0]]
    rows, items = [], Items(len(pairs))
    for alias in aliases:
        for transcription in [t for a, t in pairs if a == alias]:
            spec = catalog.get(alias, {"transcription": transcription})
            row = {"problem": alias, "transcription": transcription, **_timed(spec.to_dict(), repeats, wall_limit, blas=blas)}
            target = GUIDANCE_TARGETS.get(alias)
            row["target_s"] = target
            row["met"] = "error" not in row and outcome.met(row["status"], row["verified"], row["total_s"], target)
            _stamp(row, wall_limit)
            rows.append(row)
            if not quiet:
                print(f"{_line(row)} {items.finished()}", flush=True)
    return rows


def bench_world(aliases, guidance_rows, repeats: int = 5, quiet: bool = False, wall_limit: float = WALL_LIMIT, blas: str = "numpy") -> list[dict]:
    """The world scenarios with collocation, each against :data:`WORLD_TARGETS`; a relative target reads its
    reference's collocation row of this run (timed here when the run has none)."""
    rows, items = [], Items(len(aliases))
    references = {r["problem"]: r for r in guidance_rows if r.get("transcription") == TRANSCRIPTIONS[0] and "error" not in r}
    for alias in aliases:
        goal = WORLD_TARGETS[alias]
        spec = catalog.get(alias)
        row = {"problem": alias, "transcription": spec.method().name, **_timed(spec.to_dict(), repeats, wall_limit, blas=blas)}
        if "of" in goal:
            if goal["of"] not in references:
                references[goal["of"]] = _timed(catalog.get(goal["of"]).to_dict(), repeats, wall_limit, blas=blas)
            reference = references[goal["of"]]
            row["target_s"] = goal["times"] * reference["total_s"] if "total_s" in reference else None
            row["target_rule"] = f"{goal['times']:g} x {goal['of']}'s total in this run"
            if "total_s" in row and "total_s" in reference:
                row["ratio"] = row["total_s"] / reference["total_s"]
        else:
            row["target_s"] = goal["seconds"]
        row["met"] = "error" not in row and row["target_s"] is not None and outcome.met(row["status"], row["verified"], row["total_s"], row["target_s"])
        _stamp(row, wall_limit)
        rows.append(row)
        if not quiet:
            print(f"{_line(row)} {items.finished()}", flush=True)
    return rows


def bench_peer(gbr_rows, repeats: int = 5, quiet: bool = False, wall_limit: float = WALL_LIMIT, blas: str = "casadi") -> dict:
    """Figure 7 in rockit with both transcriptions, timed as gbr's rows are; the ratio of the totals to gbr's.

    ``blas``: "casadi" (default) leaves rockit on casadi's own BLAS, as a rockit user runs it; "numpy"
    activates :mod:`ocp.blas` in its processes too.  Each row's ``blas`` says which it ran with.

    Returns bench.json's ``peer`` section: ``{"tool": "rockit", "rows": [...]}``, or ``{"tool": "rockit",
    "skipped": why}`` when rockit is not installed (the ``peer`` extra).
    """
    from .peer import INSTALL_HINT, PEER_TRANSCRIPTIONS, rockit_available

    if not rockit_available():
        why = f"rockit is not installed ({INSTALL_HINT} to time Figure 7 in rockit too)"
        if not quiet:
            print(f"peer comparison skipped: {why}", flush=True)
        return {"tool": "rockit", "skipped": why}
    ours = {r.get("transcription"): r for r in gbr_rows if r["problem"] == PEER_PROBLEM}
    rows = []
    for transcription in PEER_TRANSCRIPTIONS:
        spec = catalog.get(PEER_PROBLEM, {"transcription": transcription})
        row = {"problem": PEER_PROBLEM, "transcription": transcription, "tool": "rockit",
               **_timed(spec.to_dict(), repeats, wall_limit, peer=transcription, blas=blas)}
        gbr = ours.get(transcription, {})
        if "error" not in row and "total_s" in gbr:
            row["gbr_total_s"] = gbr["total_s"]
            row["gbr_J"] = gbr["cost"]["total"]
            row["rockit_over_gbr"] = row["total_s"] / gbr["total_s"]
        _stamp(row, wall_limit)
        rows.append(row)
        if not quiet:
            print(_peer_line(row), flush=True)
    return {"tool": "rockit", "rows": rows}


def _peer_line(row: dict) -> str:
    head = f"{row['problem']:<7} {row['transcription']:<19} rockit"
    if "error" in row:
        return f"{head} ERROR {row['error']}"
    ratio = f"  {row['rockit_over_gbr']:.1f} x gbr's {row['gbr_total_s']:.2f} s (gbr J {row['gbr_J']:.7g})" if "rockit_over_gbr" in row else ""
    return (f"{head} build {row['build_s']:6.2f} s  warm {row['warm_start_s']:6.2f} s  solve {row['solve_s']:7.2f} s  "
            f"total {row['total_s']:7.2f} s (median of {row['runs']})  {row['iterations']:4d} it  {row['status']}  J {row['J']:.7g}{ratio}{_blas_note(row)}")


def _blas_note(row: dict) -> str:
    return "" if "blas" not in row else f"  BLAS {'numpy (ocp.blas)' if row['blas'] else 'casadi'}"


def bench_stabilization(aliases, repeats: int = 3, quiet: bool = False, wall_limit: float = WALL_LIMIT, blas: str = "numpy") -> list[dict]:
    rows, items = [], Items(len(aliases))
    for alias in aliases:
        spec = catalog.get(alias)
        row = {"problem": alias, "transcription": spec.method().name, **_timed(spec.to_dict(), repeats, wall_limit, blas=blas)}
        target = STABILIZATION_TARGETS.get(alias)
        row["target_s"] = target
        row["met"] = "error" not in row and outcome.met(row["status"], row["verified"], row["total_s"], target)
        _stamp(row, wall_limit)
        rows.append(row)
        if not quiet:
            print(f"{_line(row)} {items.finished()}", flush=True)
    return rows


def bench_closed_loop(aliases, wall_limit: float = WALL_LIMIT, blas: str = "numpy", repeats: int = 1) -> list[dict]:
    """The MPC loop's step solve times on the real-time targets (:data:`MPC_BENCH`), no mismatch: ``repeats`` loops
    each, every one in its own process; the row is the loop whose step median is the median of the loops' (a loop of
    13 steps alone scatters by a quarter around it), ``step_medians_s`` lists them all."""
    rows = []
    for alias in aliases:
        target = MPC_BENCH[alias]
        if alias in catalog.COMPARISONS:  # a named comparison's MPC run, on the model itself
            from .mpc import comparison

            doc = comparison(alias)[0].to_dict()
            doc.pop("plant", None)
        else:
            doc = catalog.get(alias, {"intervals": target["intervals"]} if target["intervals"] else None).to_dict()
        loops = [_timed(doc | {"mpc": {"step": target["step"]}}, 1, wall_limit, peer="mpc", blas=blas) for _ in range(max(1, int(repeats)))]
        timed = sorted((loop for loop in loops if loop.get("median_s") is not None), key=lambda loop: loop["median_s"])
        median_loop = timed[(len(timed) - 1) // 2] if timed else loops[-1]
        row = {"problem": alias, "step": target["step"], "target_s": target["median_s"], **median_loop, "loops": len(loops),
               "step_medians_s": [loop["median_s"] for loop in loops if loop.get("median_s") is not None]}
        if "median_s" in row:
            row["met"] = bool(row["median_s"] is not None and row["median_s"] <= target["median_s"])
        rows.append(row)
        if "error" in row:
            print(f"mpc {alias:<7} ERROR {row['error']}", flush=True)
        elif "median_s" in row:
            of = "" if row["loops"] == 1 else f" (the median loop of {row['loops']}: " + ", ".join(f"{m * 1e3:.1f}" for m in row["step_medians_s"]) + " ms)"
            print(f"mpc {alias:<7} step {row['step']:g}: {row['steps']} steps, step solve median {row['median_s'] * 1e3:.1f} ms{of}, max "
                  f"{row['max_s'] * 1e3:.1f} ms (target {row['target_s'] * 1e3:g} ms {'met' if row['met'] else 'NOT met'}), "
                  f"{row['failed_steps']} failed", flush=True)
    return rows


# --------------------------------------------------------------------------- the scale study


def scale_spec(n_evaders: int, transcription: str = "collocation") -> dict:
    """Figure 14's problem with ``n_evaders`` evaders (the same seeded uniform herd in [-0.2, 0.2]^2), solved by ``transcription``."""
    d = catalog.get("fig14").to_dict()
    d["name"] = f"stabilize-herd-{n_evaders}"
    d.pop("figure", None)
    d["description"] = f"the scale study: Figure 14's set-up with {n_evaders} evaders"
    d["agents"]["evaders"]["count"] = int(n_evaders)
    # The plain uniform draw (the study's herds since it began): 128 evaders cannot keep fig14's 0.04 apart in the square.
    d["agents"]["evaders"]["min_separation"] = 0.0
    d["method"] = {**d.get("method", {}), "transcription": transcription}
    return d


def fit_exponent(ns, values) -> float:
    """Least-squares slope of log(value) against log(N)."""
    xs = [math.log(n) for n in ns]
    ys = [math.log(v) for v in values]
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    sxx = sum((x - mx) ** 2 for x in xs)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx if sxx > 0 else math.nan


SCALE_COLUMNS = ("transcription", "N", "n_variables", "n_constraints", "status", "converged", "iterations", "build_s", "warm_start_s", "solve_s",
                 "total_s", "seconds_per_iteration", "peak_gb", "J", "J_vs_collocation", "miss", "max_position_error", "max_interval_error",
                 "verified", "measured", "evaluation_ms")


def _scale_row(n: int, transcription: str, r: dict) -> dict:
    if "error" in r:
        return {"transcription": transcription, "N": n, "status": "error", "accepted": False, "converged": False, "error": r["error"]}
    s = r["seconds"]
    return {"transcription": transcription, "N": n, "n_variables": r["n_variables"], "n_constraints": r["n_constraints"], "status": r["status"],
            "accepted": bool(r["accepted"]), "converged": bool(r["converged"]), "iterations": r["iterations"], "build_s": s.get("build", 0.0),
            "warm_start_s": s.get("warm_start", 0.0), "solve_s": s.get("solve", 0.0), "total_s": _work_seconds(s),
            "seconds_per_iteration": s.get("solve", 0.0) / max(1, r["iterations"]), "peak_gb": r["peak_gb"], "J": r["cost"]["total"],
            "miss": r["miss"], "max_position_error": r["max_position_error"], "max_interval_error": r["max_interval_error"],
            "verified": bool(r["verified"]), "success": r["success"], "timing": r["timing"], "blas": r.get("blas"), "method": r.get("method")}


# The reduced-space evaluator's own time, per objective + gradient (issue 28): medians of this many calls.
EVALUATION_REPEATS = 7


def _evaluation_time(n: int) -> dict:
    """The compiled evaluator's seconds per objective + gradient on the study's problem at N evaders, at the problem file's
    discretisation (K = 100, 4 substeps, its graded first interval), as ``evaluation_ms``: the number issue 28 compares."""
    from ocp.adjoint import timing

    spec = from_dict(scale_spec(n, "single-shooting"))
    problem, method = spec.problem(), spec.method()
    t = timing(problem, method.intervals, method.substeps, method.grading(problem), repeats=EVALUATION_REPEATS)
    return {"evaluation_ms": 1e3 * t["value_grad_s"], "evaluation": t}


def _scale_line(row: dict) -> str:
    head = f"{row['transcription']:<16} N = {row['N']:3d}:"
    if "error" in row:
        return f"{head} ERROR {row['error']}"
    mark = "" if row["converged"] else "  (accepted, not converged)" if row.get("accepted") else "  NOT CONVERGED"
    vs = f" ({row['J_vs_collocation']:+.1e} vs collocation)" if row.get("J_vs_collocation") is not None else ""
    ev = f", {row['evaluation_ms']:.2f} ms per objective + gradient" if row.get("evaluation_ms") is not None else ""
    return (f"{head} {row['status']}{mark}, {row['iterations']} it, total {row['total_s']:.1f} s ({row['seconds_per_iteration']:.3f} s/it), "
            f"peak {row['peak_gb']:.2f} GB, J {row['J']:.6f}{vs}, gaps {row['max_position_error']:.1e} / {row['max_interval_error']:.1e}{ev}")


def _exponents(rows) -> dict:
    good = [r for r in rows if r.get("accepted", r.get("converged"))]  # a solve that found a solution is timed, at either level
    if len(good) < 2:
        return {}
    ns = [r["N"] for r in good]
    return {"time_exponent": fit_exponent(ns, [r["total_s"] for r in good]), "memory_exponent": fit_exponent(ns, [r["peak_gb"] for r in good]),
            "iteration_time_exponent": fit_exponent(ns, [r["seconds_per_iteration"] for r in good]), "fitted_on": ns}


def run_scale(sizes=SCALE_SIZES, out_dir="results", quiet: bool = False, wall_limit: float = WALL_LIMIT, plot: bool = True,
              blas: str = "numpy", methods=("collocation",)) -> dict:
    """Solve :func:`scale_spec` for each N and method once (isolated), write scaling.csv/.json/.png; return the study.

    Rows of other (N, method) pairs already in ``out_dir/scaling.json`` are kept (each row says when it was
    ``measured``), so ``--sizes 64`` re-measures one size without re-running the others.  A row that did not
    reach the tolerance is ``converged = false`` and says so on its line; only converged rows enter the fits.
    ``J_vs_collocation``: a row's J relative to collocation's converged J at the same N.  ``methods``: the
    transcriptions (``gbr bench --scale`` runs :data:`SCALE_METHODS`); the study's top-level exponents and
    ``target_met`` are the first method's, ``study["methods"]`` has each one's.
    """
    from .output import atomic_write as atomic_write_text

    out = Path(out_dir)
    rows = []
    for n in sizes:
        for transcription in methods:
            t0 = time.perf_counter()
            row = _scale_row(n, transcription, run_isolated(scale_spec(n, transcription), wall_limit, blas=blas))
            if transcription == "single-shooting":
                row |= _evaluation_time(n)
            _stamp(row, wall_limit)
            row["wall_s"] = time.perf_counter() - t0
            rows.append(row)
            if not quiet:
                print(_scale_line(row), flush=True)
    previous = out / "scaling.json"
    if previous.exists():  # a partial run replaces the rows it ran and keeps the others (rows before issue 18 are collocation's)
        ran = {(r["N"], r["transcription"]) for r in rows}
        kept = [{"transcription": "collocation", **r} for r in _previous(previous).get("rows", [])]
        kept = [r for r in kept if (r.get("N"), r["transcription"]) not in ran]
        for r in kept:  # rows measured before the verdicts were written once: read them off the status
            r["accepted"], r["converged"] = outcome.accepted(r.get("status", "")), outcome.converged(r.get("status", ""))
        rows = kept + rows
    order = list(methods)
    rows.sort(key=lambda r: (order.index(r["transcription"]) if r["transcription"] in order else len(order), r["transcription"], r["N"]))
    reference = {r["N"]: r["J"] for r in rows if r["transcription"] == "collocation" and r.get("accepted")}
    for r in rows:
        r["J_vs_collocation"] = (r["J"] - reference[r["N"]]) / reference[r["N"]] if "J" in r and r["N"] in reference else None
    names = list(methods) + sorted({r["transcription"] for r in rows} - set(methods))
    study = {"rows": rows, "target": SCALE_TARGET, "set_up": "fig14 with N evaders (seeded uniform herd in [-0.2, 0.2]^2), 4 drivers",
             "methods": {t: _exponents([r for r in rows if r["transcription"] == t]) for t in names}}
    for t in names:
        big = next((r for r in rows if r["transcription"] == t and r["N"] == SCALE_TARGET["N"] and "error" not in r), None)
        if big is not None:
            study["methods"][t]["target_met"] = bool(outcome.met(big["status"], big.get("verified", False), big["total_s"], SCALE_TARGET["seconds"])
                                                     and big["peak_gb"] <= SCALE_TARGET["peak_gb"])
    study.update({k: v for k, v in study["methods"][names[0]].items() if k != "fitted_on"})
    lines = [",".join(SCALE_COLUMNS)]
    for r in rows:
        lines.append(",".join(_csv_cell(r.get(c, "")) for c in SCALE_COLUMNS))
    atomic_write_text(out / "scaling.csv", "\n".join(lines) + "\n")
    write_json(out / "scaling.json", study)
    if plot:
        from .plots import plot_scaling

        for t in names:  # one picture per method: scaling.png (the first), scaling-<method>.png
            part = [r for r in rows if r["transcription"] == t]
            if any(r.get("accepted") for r in part):
                sub = {"rows": [r | {"success": r.get("accepted")} for r in part], "target": SCALE_TARGET, **study["methods"][t]}
                plot_scaling(sub, out / ("scaling.png" if t == names[0] else f"scaling-{t}.png"))
    if not quiet:
        for t in names:
            e = study["methods"][t]
            exps = ", ".join(f"{k} {e[k]:.2f}" for k in ("time_exponent", "memory_exponent", "iteration_time_exponent") if k in e)
            print(f"{t}: {exps or 'fewer than two converged rows, no fit'}")
        print(f"wrote {out / 'scaling.csv'}")
    return study


def _csv_cell(v) -> str:
    if v is None:  # e.g. J_vs_collocation where collocation has no converged row at that N
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


# --------------------------------------------------------------------------- command


def _load_average() -> float | None:
    """The 1-minute load average (processes running or waiting), where the system reports one."""
    import os

    try:
        return os.getloadavg()[0]
    except (AttributeError, OSError):
        return None


def _previous(path: Path) -> dict:
    """An earlier bench.json or scaling.json, whose rows a partial run keeps; one that is not gbr's JSON is refused (exit 2)."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise BadInput(f"{path}: not the JSON gbr bench writes ({exc}); move it away, or give another --out") from None
    if not isinstance(data, dict):
        raise BadInput(f"{path}: not the JSON gbr bench writes (not an object); move it away, or give another --out")
    return data


# Which of gbr bench's modes each of its flags applies to.
_MODE_FLAGS = (("sizes", "--sizes", ("--scale",)), ("methods", "--methods", ("--scale",)), ("only", "--only", ("timings", "--tuning")),
               ("all", "--all", ("timings",)))


def _check_modes(args) -> None:
    """Each flag of gbr bench applies to some of its modes (the timings, --scale, --tuning): one given for another is refused."""
    scale, tuning = getattr(args, "scale", False), getattr(args, "tuning", False)
    if scale and tuning:
        raise BadInput("--scale and --tuning are two studies: run one at a time")
    mode = "--scale" if scale else "--tuning" if tuning else "timings"
    given = [flag for key, flag, modes in _MODE_FLAGS if getattr(args, key, None) not in (None, False) and mode not in modes]
    if int(getattr(args, "repeats", 1)) != 1 and mode != "timings":
        given.append("--repeats")
    if given:
        where = f"gbr bench {mode}" if mode != "timings" else "gbr bench's timings"
        raise BadInput(f"{given[0]} does not apply to {where}; drop it")


def main(args) -> int:
    from .staging import claim

    _check_modes(args)
    out = Path(getattr(args, "out", None) or DEFAULT_OUT)
    repeats = int(getattr(args, "repeats", 1))
    if repeats < 1:
        raise ValueError(f"--repeats {repeats}: give a number of runs >= 1")
    wall = float(getattr(args, "wall_limit", WALL_LIMIT))
    blas, peer_blas = getattr(args, "blas", "numpy"), getattr(args, "peer_blas", "casadi")
    if not wall > 0:
        raise ValueError(f"--wall-limit {wall}: give a positive number of seconds")
    # The folder is claimed after the flags are checked and before any solve: a file or a folder of the user's is refused
    # then, not after minutes of timing.
    force = getattr(args, "force", False)
    if getattr(args, "tuning", False):
        from .tuning_study import STUDIES, run_tuning

        only = [s.strip() for s in args.only.split(",")] if getattr(args, "only", None) else None
        unknown = [name for name in only or () if name not in {study[0] for study in STUDIES}]
        if unknown:
            raise ValueError(f"gbr bench --tuning --only {','.join(unknown)}: not a study; choose from {', '.join(study[0] for study in STUDIES)}")
        out = claim(out, "bench", "bench --tuning", force)
        run_tuning(out, only=only)
        print(f"wrote {out / 'tuning.md'}")
        return 0
    if getattr(args, "scale", False):
        try:
            sizes = [int(s) for s in args.sizes.split(",")] if getattr(args, "sizes", None) else SCALE_SIZES
        except ValueError:
            raise ValueError(f"--sizes {args.sizes}: give evader counts separated by commas, e.g. 4,8,16") from None
        if any(n < 1 for n in sizes):
            raise ValueError(f"--sizes {args.sizes}: every evader count must be >= 1")
        methods = [m.strip() for m in args.methods.split(",")] if getattr(args, "methods", None) else SCALE_METHODS
        unknown = [m for m in methods if m not in ("collocation", "multiple-shooting", "single-shooting")]
        if unknown:
            raise ValueError(f"--methods {args.methods}: {', '.join(unknown)} is not a transcription; use collocation, multiple-shooting, single-shooting")
        out = claim(out, "bench", "bench --scale", force)
        run_scale(sizes, out_dir=out, wall_limit=wall, blas=blas, methods=methods)
        return 0
    solved = list(GUIDANCE_TARGETS) + list(STABILIZATION_TARGETS) + list(WORLD_TARGETS)
    everything = solved + [a for a in MPC_BENCH if a not in solved]  # and the closed loops that are no problem's own
    if getattr(args, "only", None):
        only = [s.strip() for s in args.only.split(",")]
    else:
        only = everything if getattr(args, "all", False) else [a for a in everything if a not in HERDS]
    unknown = [a for a in only if a not in everything]
    if unknown:
        raise ValueError(f"gbr bench --only {','.join(unknown)}: not a benchmarked problem; choose from {', '.join(everything)}")
    out = claim(out, "bench", "bench", force)
    t0, load = time.perf_counter(), _load_average()
    result = {"repeats": repeats, "slow_seconds": SLOW_SECONDS, "wall_limit_s": WALL_LIMIT}
    result["wall_limit_s"] = wall
    # The quick look runs each problem once (collocation); --all and --only run both transcriptions.
    both = bool(getattr(args, "all", False) or getattr(args, "only", None))
    result["guidance"] = bench_guidance([a for a in only if a in GUIDANCE_TARGETS], repeats, wall_limit=wall, blas=blas, both=both)
    result["stabilization"] = bench_stabilization([a for a in only if a in STABILIZATION_TARGETS], repeats, wall_limit=wall, blas=blas)
    result["world"] = bench_world([a for a in only if a in WORLD_TARGETS], result["guidance"], repeats, wall_limit=wall, blas=blas)
    if PEER_PROBLEM in only:
        result["peer"] = bench_peer(result["guidance"], repeats, wall_limit=wall, blas=peer_blas)
    result["mpc"] = bench_closed_loop([a for a in only if a in MPC_BENCH], wall, blas, repeats)
    result["wall_s"] = time.perf_counter() - t0
    if not both and repeats == 1:  # the quick look: how long it took, and how busy the machine was
        result["quick_look"] = {"wall_s": result["wall_s"], "measured": datetime.now(timezone.utc).isoformat(timespec="seconds"),
                                "cpus": multiprocessing.cpu_count(), "load_average": [load, _load_average()]}
    path = out / "bench.json"
    if path.exists() and "quick_look" not in result:  # any other run keeps the quick look's last measurement
        old_quick = _previous(path).get("quick_look")
        if old_quick:
            result["quick_look"] = old_quick
    if path.exists() and set(only) != set(everything):  # a partial run updates the rows it ran
        old = _previous(path)
        for key in ("guidance", "stabilization", "world", "mpc"):
            # a guidance row per transcription; a stabilisation (or MPC) problem has one row, with its own method
            row_key = (lambda r: (r["problem"], r.get("transcription"))) if key == "guidance" else (lambda r: r["problem"])
            ran = {row_key(r) for r in result[key]}
            result[key] = [r for r in old.get(key, []) if row_key(r) not in ran] + result[key]
        # fig7 not run this time, or rockit not installed now: an earlier measured comparison stands.
        if "peer" in old and "rows" in old["peer"] and "rows" not in result.get("peer", {}):
            result["peer"] = old["peer"]
    write_json(path, result)
    print(f"wrote {path}")
    return 0
