"""The one runner of ``gbr``: a problem loaded, solved (or fitted, simulated, led through waypoints), its outputs written.

Every command that runs a problem (``solve``, ``simulate``, ``compare``, ``reproduce``) goes through
:func:`run_solve` or :func:`run_simulate`; :mod:`problems.app.cli` parses the arguments and prints.
``args`` is the command line's namespace (``no_plot``, ``samples``, ``max_iter``, ``verbose``, ``quiet``
and the method options); what is missing from it takes its default.
"""

from __future__ import annotations

import time
from pathlib import Path

from .. import catalog
from .errors import BadInput
from .progress import Progress
from ..schema import ProblemFileError
from ..tomlfile import from_dict, load

__all__ = ["BadInput", "say", "method_overrides", "load_spec", "paper_numbers", "run_solve", "run_fit", "run_simulate", "run_waypoints",
           "plot_run", "check_samples", "samples_of", "check_run_resources", "preflight", "check_linear_solver", "METHOD_OPTIONS", "DEFAULT_SAMPLES"]

# The command line's method options: [method] keys that override the problem's.
METHOD_OPTIONS = ("transcription", "intervals", "degree", "substeps", "scheme", "form")


def say(args, text: str) -> None:
    """Print ``text`` unless ``--quiet``."""
    if not getattr(args, "quiet", False):
        print(text, flush=True)


def method_overrides(args) -> dict:
    """The ``[method]`` keys given on the command line (``--method``, ``--intervals``, ...)."""
    out = {}
    for key in METHOD_OPTIONS:
        value = getattr(args, key, None)
        if value is not None:
            out[key] = value
    return out


# --------------------------------------------------------------------------- loading


def load_spec(ref: str, overrides: dict | None = None):
    """A problem spec from a named problem or a TOML file path, its ``[method]`` keys replaced by ``overrides``.

    The overrides are validated with the rest of the problem (a named problem's and a file's alike).
    """
    path = Path(ref)
    if path.is_dir():
        raise ProblemFileError(f"{ref} is a folder, not a problem file; give the path of a .toml file or a name from `gbr list`")
    if ref.endswith(".toml") or path.is_file():
        if not path.is_file():
            raise ProblemFileError(f"no such problem file {ref!r}; give a path to a .toml file or a name from `gbr list`")
        spec = load(path)
        if overrides:
            doc = spec.to_dict()
            doc["method"] = doc["method"] | dict(overrides)
            spec = from_dict(doc, source=spec.source, base_dir=spec.base_dir)
        return spec
    return catalog.get(ref, overrides)


def paper_numbers(spec) -> dict | None:
    """The paper's reported numbers for the spec's figure (:data:`problems.catalog.PAPER_NUMBERS`), or None."""
    return catalog.PAPER_NUMBERS.get(spec.figure or "")


# --------------------------------------------------------------------------- runs


def run_solve(spec, args, out: Path, progress=None) -> tuple[dict, object]:
    """Solve (or fit, or simulate, or lead through waypoints) ``spec`` and write its outputs into ``out``;
    return ``(summary, trajectory-like)``.  ``progress`` (:class:`problems.app.progress.Progress`) hears of each phase."""
    from ocp import solve

    from .output import write_solution

    progress = progress or Progress(quiet=True)
    kind = spec.kind
    if kind in ("simulation", "feedback"):
        if spec.tables["objective"] is not None and spec.tables["schedule"]["kind"] in ("off-bang-off", "constant") and kind == "simulation":
            return run_fit(spec, args, out, progress)
        return run_simulate(spec, args, out, progress)
    if kind == "waypoints":
        return run_waypoints(spec, args, out, progress)
    problem = spec.problem()
    method = spec.method(**method_overrides(args))
    warm = spec.warm_start()
    solver = spec.solver(max_iter=getattr(args, "max_iter", None), verbose=getattr(args, "verbose", False),
                         memory_limit_gb=getattr(args, "memory_limit", None))
    sol = solve(problem, method, warm, solver, progress=progress)
    progress.start("writing")
    world = spec.world()
    summary = write_solution(out, sol, spec.name, paper_numbers(spec), extra={"world": world.describe()} if world is not None else None)
    _plots(spec, sol.trajectory(), out, args, progress)
    return summary, sol


def _plots(spec, traj, out: Path, args, progress) -> None:
    if not getattr(args, "no_plot", False):
        progress.start("plots")
        plot_run(spec, traj, out)
    progress.end()


def run_fit(spec, args, out: Path, progress=None):
    """The paper's fmincon fits: off-bang-off (t_off, t_f) or constant (kappa_c, t_f) to hit the target."""
    from models import ConstantSchedule, OffBangOffSchedule, simulate
    from ocp import ConstantWarmStart, fit_off_bang_off

    from .output import simulation_summary, write_simulation

    progress = progress or Progress(quiet=True)
    s = spec.tables["schedule"]
    model, x0, target = spec.model(), spec.initial_state(), spec.target
    progress.start("fit")
    t0 = time.perf_counter()
    if s["kind"] == "off-bang-off":
        bounds = spec.bounds
        t_off, tf = fit_off_bang_off(model, x0, target, s["t_on"], s["kappa_c"], s["kappa_p"], bounds)
        schedule, fit = OffBangOffSchedule(s["t_on"], t_off, s["kappa_c"], s["kappa_p"]), {"t_on": s["t_on"], "t_off": t_off, "final_time": tf}
    else:
        kc, tf = ConstantWarmStart().fit(spec.problem())
        schedule, fit = ConstantSchedule(spec.tables["controls"]["pursuit"][1], kc), {"kappa_c": kc, "final_time": tf}
    seconds = time.perf_counter() - t0
    progress.start("simulation")
    traj = simulate(model, x0, schedule, tf, samples=_samples(args))
    summary = simulation_summary(traj, spec.name, "fit", target, spec.reach_tolerance, {"fit": fit, "seconds": {"solve": seconds}})
    summary["status"] = "fitted"
    if paper_numbers(spec):
        summary["paper"] = paper_numbers(spec)
    progress.start("writing")
    write_simulation(out, traj, summary)
    _plots(spec, traj, out, args, progress)
    return summary, traj


def run_simulate(spec, args, out: Path, progress=None):
    """Simulate the spec's ``[schedule]`` and write its outputs."""
    from models import run_to_arrival, simulate

    from .output import simulation_summary, write_simulation

    progress = progress or Progress(quiet=True)
    schedule, tf = spec.schedule()
    samples = _samples(args)
    progress.start("simulation")
    t0 = time.perf_counter()
    extra = {}
    stop = (spec.tables["schedule"] or {}).get("stop")
    if stop == "arrival":  # a feedback run ends at its control time, when it has one within the cap
        traj, approach = run_to_arrival(spec.model(), spec.initial_state(), schedule, tf, spec.target, spec.reach_tolerance, samples)
        extra["horizon"] = {"stop": stop, "cap": tf, "arrived": approach["first_pass"]}
    else:
        traj = simulate(spec.model(), spec.initial_state(), schedule, tf, samples=samples)
    extra["seconds"] = {"solve": time.perf_counter() - t0}
    if paper_numbers(spec):
        extra["paper"] = paper_numbers(spec)
    summary = simulation_summary(traj, spec.name, spec.kind, spec.target, spec.reach_tolerance, extra)
    progress.start("writing")
    write_simulation(out, traj, summary)
    _plots(spec, traj, out, args, progress)
    return summary, traj


def run_waypoints(spec, args, out: Path, progress=None):
    """Lead the herd through the spec's waypoints (:func:`ocp.waypoints.solve_waypoints`: the off-bang-off chain and
    the multi-phase OCP warm-started from it, every key of the file reaching them) and write the primary result.

    ``objective.primary = "multiphase"``: the multi-phase solution, written and judged like any solve (IPOPT's status,
    exit 3 when it failed, 4 when not verified: never replaced by the chain); ``"off-bang-off"`` (the paper's method):
    the chain's re-simulated trajectory, its status ``fitted`` (or ``missed``).  Both have the comparison under ``waypoints``."""
    from ocp.waypoints import solve_waypoints, waypoint_comparison

    from .output import simulation_summary, write_simulation, write_solution

    progress = progress or Progress(quiet=True)
    problem = spec.problem()
    method = spec.method(**method_overrides(args))
    solver = spec.solver(max_iter=getattr(args, "max_iter", None), verbose=getattr(args, "verbose", False),
                         memory_limit_gb=getattr(args, "memory_limit", None))
    t0 = time.perf_counter()
    sol = solve_waypoints(problem, method, solver, progress=progress)
    primary = spec.tables["objective"]["primary"]
    comparison = waypoint_comparison(sol) | {"chosen": primary}
    progress.start("writing")
    if primary == "multiphase":
        summary = write_solution(out, sol, spec.name, paper_numbers(spec), extra={"waypoints": comparison})
        traj = sol.related["multiphase"].trajectory
    else:
        chain = sol.related["off-bang-off"]
        traj = chain.trajectory
        extra = {"seconds": {"solve": time.perf_counter() - t0}, "waypoints": comparison}
        summary = simulation_summary(traj, spec.name, "waypoints", None, spec.reach_tolerance, extra)
        summary.update(status=chain.status, success=bool(chain.success))
        write_simulation(out, traj, summary)
    if not getattr(args, "no_plot", False):
        from .plots import plot_waypoints

        progress.start("plots")
        arrivals = comparison[primary]["arrival_times"]
        # Mark the arrivals at the waypoints, not every interval boundary of the piecewise control.
        plot_waypoints(traj, spec.waypoints, switch_times=arrivals, path=out / "waypoints.png", title=f"{spec.figure} {spec.name} ({primary})")
    progress.end()
    return summary, traj


def plot_run(spec, traj, out: Path) -> None:
    """``trajectory.png`` (and ``herd.png`` for a herd) of a run of ``spec``, its world (obstacles, fences, a pen) drawn."""
    from . import plots

    title = " ".join(dict.fromkeys(w for w in (spec.figure, spec.name) if w))  # a scenario of gbr's own is its figure and its name
    target = spec.target
    world = spec.world()
    world = None if world is None else world.describe()
    if spec.n_evaders > 2:
        rel = (spec.tables["schedule"] or {}).get("release")
        plots.plot_herd(traj, target=target, thresholds=rel, path=out / "herd.png", title=title, world=world)
    if spec.kind == "stabilization":  # the caption's two windows; the target is a set point, not a pass
        windows = plots.stabilization_windows(traj.final_time, catalog.caption_split(spec.figure, traj.final_time))
        plots.plot_trajectory(traj, target=target, title=title, path=out / "trajectory.png", time_windows=windows, world=world)
    else:
        plots.plot_trajectory(traj, target=target, title=title, path=out / "trajectory.png", reach_tolerance=spec.reach_tolerance, world=world)


# Rows of a simulation's output: at least its two ends; at most what a CSV of a herd can hold sensibly.
MIN_SAMPLES, MAX_SAMPLES = 2, 1_000_000


def check_samples(n: int) -> int:
    """``--samples``, within its stated caps, or :class:`BadInput`."""
    if not MIN_SAMPLES <= n <= MAX_SAMPLES:
        raise BadInput(f"--samples {n}: give between {MIN_SAMPLES} and {MAX_SAMPLES:,} output rows")
    return n


# Simulation rows unless --samples says otherwise.
DEFAULT_SAMPLES = 1001


def samples_of(args) -> int:
    """``--samples`` as given, else :data:`DEFAULT_SAMPLES`."""
    value = getattr(args, "samples", None)
    return DEFAULT_SAMPLES if value is None else value


def _samples(args) -> int:
    return check_samples(samples_of(args))


def preflight(spec, args, simulate: bool = False) -> None:
    """What a run of ``spec`` is checked for before anything is built: its IPOPT linear solver (:func:`check_linear_solver`)
    and its size (:func:`check_run_resources`)."""
    if not simulate and spec.kind in ("guidance", "stabilization", "waypoints"):
        check_linear_solver((spec.tables.get("solver") or {}).get("options") or {})
    check_run_resources(spec, args, simulate)


# IPOPT's options that choose the linear solver and the libraries it loads for it at its first solve.
_LINEAR_SOLVER_KEYS = ("linear_solver", "hsllib", "pardisolib")


def check_linear_solver(options: dict) -> None:
    """A ``linear_solver`` other than MUMPS (ma27, ma57, pardiso ...) loads its library at IPOPT's first solve, and fails
    there (Invalid_Option, after the build): try it now, on a problem of one variable in a child process (IPOPT prints on
    the C library's stdout), and refuse it in one line when IPOPT cannot use it here."""
    given = {k[len("ipopt."):] if k.startswith("ipopt.") else k: v for k, v in options.items()}
    chosen = {k: given[k] for k in _LINEAR_SOLVER_KEYS if k in given}
    if not chosen or chosen.get("linear_solver", "mumps") == "mumps" and len(chosen) == 1:
        return
    import subprocess
    import sys

    code = ("import casadi as ca\nx = ca.MX.sym('x')\n"
            f"opts = {{'ipopt.' + k: v for k, v in {chosen!r}.items()}}\n"
            "opts.update({'ipopt.print_level': 0, 'ipopt.sb': 'yes', 'print_time': False})\n"
            "s = ca.nlpsol('gbr_linear_solver_check', 'ipopt', {'x': x, 'f': (x - 1) ** 2}, opts)\ns(x0=0)\n"
            "print(s.stats()['return_status'])\n")
    try:
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
        status = (done.stdout.strip().splitlines() or ["no status"])[-1]
    except (OSError, subprocess.SubprocessError) as exc:
        status = f"the check did not run: {exc}"
    if status not in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
        what = ", ".join(f"{k} = {v!r}" for k, v in chosen.items())
        raise BadInput(f"solver.options: {what}: IPOPT cannot use it here ({status}: its library, e.g. HSL's libhsl.so for "
                       "ma27, ma57, ma77, ma86, ma97, cannot be loaded); install it, or leave linear_solver out (MUMPS, the default)")


def check_run_resources(spec, args, simulate: bool = False) -> None:
    """Refuse, before anything is built or rolled out, a run of ``spec`` whose size exceeds what this process may use
    (:mod:`ocp.resources`: the NLP, the warm start's rollouts, a simulation's rows) or a stated cap: one line, exit 2.

    ``simulate``: the run simulates the ``[schedule]`` (gbr simulate) whatever the problem's kind."""
    from types import SimpleNamespace

    from ocp import resources

    limit = getattr(args, "memory_limit", None)
    if limit is None:
        limit = (spec.tables.get("solver") or {}).get("memory_limit_gb")
    kind = spec.kind
    if simulate or kind in ("simulation", "feedback"):
        model = spec.model()
        resources.check_simulation(model, _samples(args), limit)
        schedule = spec.tables["schedule"] or {}
        if not simulate and kind == "simulation" and spec.tables["objective"] is not None and schedule.get("kind") in ("off-bang-off", "constant"):
            longest = spec.bounds[1] if schedule["kind"] == "off-bang-off" else resources.longest_time(spec.problem())
            resources.check_fit(model, longest, limit, f"the {schedule['kind']} fit")
        return
    problem = spec.problem()
    method = spec.method(**method_overrides(args))
    warm = SimpleNamespace(kind="off-bang-off-chain") if kind == "waypoints" else spec.warm_start()
    resources.check_resources(problem, method, limit, warm_start=warm)
