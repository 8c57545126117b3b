"""``gbr``: the command line (argument parsing and printing; the runs are :mod:`problems.app.runner`'s, each command run
and its failures turned into exit statuses by :mod:`problems.app.execute`).

The commands that solve (``solve``, ``mpc``, ``compare``, ``reproduce``, ``bench``) first call
:func:`ocp.blas.activate` (IPOPT's MUMPS on numpy's OpenBLAS) unless ``--blas casadi``
or ``GBR_BLAS=casadi``; ``list``, ``show``, ``simulate`` and ``analyze`` leave it alone.

Exit status: 0 success; 2 bad input (one line naming the key and the fix, no
traceback unless ``--debug``); 3 the solver did not converge (results are
still written, with ``success`` false); 4 converged but not verified (the re-simulation of the
controls drifts from the solution: ``verified`` false); 130 interrupted (Ctrl-C); 1 an internal error
(a bug: one line, the traceback with ``--debug``).  docs/outputs.md, Exit status.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

# Light modules only (the standard library's and these): the signal handlers are installed, by main's first statement,
# before anything heavy (numpy, casadi, the catalogue) loads, and the commands' modules load when they run.
from . import interrupts
from .flags import Parser, number
from .errors import EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_NOT_CONVERGED, EXIT_NOT_VERIFIED, EXIT_OK, BadInput, first_line
from .execute import activate_blas, check_environment, close_stdout, run_command
from .progress import Progress
from .staging import prepare, staged


def _runner():
    from . import runner

    return runner


def say(args, text: str) -> None:
    _runner().say(args, text)


def load_spec(ref, overrides=None):
    return _runner().load_spec(ref, overrides)


def method_overrides(args) -> dict:
    return _runner().method_overrides(args)


BLAS_CHOICES = ("numpy", "casadi")

EXAMPLES = {
    "list": "gbr list",
    "show": "gbr show fig7 > my.toml     # edit it, then: gbr solve my.toml",
    "solve": "gbr solve fig7 --method multiple-shooting --intervals 200      # -> out/fig7-multiple-shooting-K200",
    "simulate": "gbr simulate fig3 --out out/fig3 --samples 2001",
    "compare": "gbr compare fig8 --out out/fig8      # running cost vs minimum time; gbr compare fig12-mpc: open loop vs MPC",
    "mpc": "gbr mpc fig12 --out out/fig12-mpc        # closed loop on the problem's [plant]; then: gbr animate out/fig12-mpc",
    "analyze": "gbr analyze --kappa-c 1 --nu 2        # r_p, bound, r_c, r_d, r_e",
    "reproduce": "gbr reproduce --only fig3,fig7 --out results",
    "sweep": "gbr sweep fig18-seeds          # or: gbr sweep fig7 --vary objective.delta_time=0.001,0.01,0.1",
    "animate": "gbr animate out/fig14 --fps 20 --duration 8      # writes out/fig14/animation.gif",
    "bench": "gbr bench                             # one run each; --repeats 5 for medians, --out results to update results/",
}


def _print_summary(args, summary: dict, label: str | None = None) -> None:
    """The closing line, in the README's words: what was reached, the cost, the checks, where the time went."""
    for w in summary.get("warnings", []):
        print(f"gbr: warning: {w}", file=sys.stderr)
    if getattr(args, "quiet", False):
        return
    fmt = lambda v: f"{v:.6g}" if isinstance(v, float) else str(v)  # noqa: E731
    parts = [f"{label or summary.get('name')}: {summary.get('status')}"]
    if summary.get("iterations") is not None and "iterations" in summary:
        parts[0] += f" in {summary['iterations']} iterations"
    # "running cost" is the paper's (1/M) sum_j int kappa_c_j^2, unweighted: the symbol says so beside J, which weighs it by delta_1
    words = (("cost", "J"), ("final_time", "t_f"), ("running_unweighted", "running cost ∫κc²"), ("miss", "miss"), ("final_error", "final error"))
    values = [f"J {fmt(summary['cost']['total'])}" if key == "cost" else f"{label} {fmt(summary[key])}"
              for key, label in words if key in summary]
    if "reached" in summary:
        tol = summary.get("reach_tolerance")
        rule = "" if tol is None else f" (miss {'<=' if summary['reached'] else '>'} the reach tolerance {tol:g})"
        values.append(("reached" if summary["reached"] else "not reached") + rule)
    parts.append(", ".join(values))
    arrival = _arrival(summary)
    if arrival:  # before the numbers: they are those of the run's end, which the arrival decides
        parts.insert(1, arrival)
    v = summary.get("verification")
    if isinstance(v, dict) and "max_position_error" in v:
        checks = f"re-simulation gap {v['max_position_error']:.2g}"
        if "max_interval_error" in v:
            checks += f", local gap {v['max_interval_error']:.2g}"
        if "verified" in summary:
            checks += ", verified" if summary["verified"] else f", NOT verified (tolerance {summary['verify_tolerance']:g})"
        parts.append(checks)
    names = {"build": "build", "warm_start": "warm start", "solve": "solve", "verify": "verification", "continuation": "continuation", "fit": "fit"}
    if summary.get("kind") in ("simulation", "feedback"):
        names["solve"] = "simulation"  # summary.json keeps the key "solve" for the time of the run
    seconds = summary.get("seconds") or {}
    if seconds:
        parts.append(", ".join(f"{names.get(k, k)} {t:.2f} s" for k, t in seconds.items()))
    print("; ".join(parts), flush=True)


def _arrival(summary: dict) -> str | None:
    """What a feedback run's stop at arrival means and whether it came (summary.json's ``horizon``), or None."""
    h = summary.get("horizon")
    if not isinstance(h, dict) or h.get("stop") != "arrival":
        return None
    what = f"the barycenter's first pass within {summary.get('reach_tolerance', 0.05):g} of the target"
    if h.get("arrived"):
        return f"stopped at arrival ({what}) at t = {summary['final_time']:.4g}, before the cap t = {h['cap']:g}"
    return f"no arrival ({what}) before the cap t = {h['cap']:g}: ran to it"


# `gbr list` keeps each line within this width, a title shortened at a word.
LIST_WIDTH = 100


def cmd_list(args) -> int:
    """One line of at most :data:`LIST_WIDTH` characters per problem, then the named closed-loop comparisons (which
    ``gbr compare`` runs); ``-v`` adds each one's names and long description."""
    import textwrap

    from .. import catalog

    rows, comparisons = catalog.entries(), catalog.comparisons()
    if not args.verbose:
        width = max(len(r["alias"]) for r in rows + comparisons) + 2
        print(f"{'alias':<{width}}{'size':<6}{'kind':<15}title")
        for r in rows + comparisons:
            head = f"{r['alias']:<{width}}{r['size']:<6}{r['kind']:<15}"
            print(head + textwrap.shorten(r["title"], LIST_WIDTH - len(head), placeholder=" …"))
    else:
        for r in rows:
            print(f"{r['alias']}  (also: {r['name']}, the paper's {r['label']})  {r['size']} {r['kind']}")
            print(f"    {r['title']}; {r['description']}")
        for r in comparisons:
            print(f"{r['alias']}  (a closed-loop comparison: gbr compare {r['alias']})  {r['size']} on {r['base']}'s set-up")
            print(f"    {r['title']}; {r['description']}")
    pairs = ", ".join(f"{fig} ({a}, {b})" for fig, (a, b) in catalog.scenarios().items())
    print(f"two variants side by side (gbr compare): {pairs}" if args.verbose else
          f"\n{len(rows)} problems and {len(comparisons)} closed-loop comparisons (kind comparison), which gbr compare NAME runs;\n"
          "gbr list -v: their other names and descriptions; gbr compare FIG: a figure's two variants")
    return EXIT_OK


def cmd_show(args) -> int:
    from ..tomlfile import dumps

    sys.stdout.write(dumps(load_spec(args.problem)))
    return EXIT_OK


def _label(args, spec) -> str:
    """What a run is called in its messages: the user's file as given, or the named problem's alias."""
    return args.problem if not spec.source.startswith("<") else (spec.figure or spec.name)


def default_out(args, spec=None) -> Path:
    """The folder a command writes without ``--out``: ``out/<alias or file stem>``, with the command line's method options
    appended (``out/fig7-multiple-shooting-K200``) so that runs with other settings do not overwrite each other; gbr mpc's
    ends in ``-mpc`` (``out/fig7-K40-mpc``); gbr compare's is ``out/compare-<scenario or file stem>`` (no spec needed)."""
    if args.command == "compare":
        from .compare import default_folder

        return default_folder(args.problem)
    stem = Path(args.problem).stem if not spec.source.startswith("<") else (spec.figure or spec.name)
    marks = {"intervals": "K", "degree": "d", "substeps": "m"}
    suffix = [f"{marks.get(k, '')}{v}" for k, v in method_overrides(args).items()]
    return Path("out") / "-".join([stem, *suffix, *(["mpc"] if args.command == "mpc" else [])])


def cmd_solve(args) -> int:
    spec = load_spec(args.problem, method_overrides(args))
    check_run_flags(args, spec)
    for w in spec.warnings:
        print(f"gbr: warning: {w}", file=sys.stderr)
    out = prepare(args.out or default_out(args, spec), "run", "solve", args.force)
    _runner().preflight(spec, args)  # before the BLAS shim, the build and the warm start: a size too large stops here
    activate_blas(args)  # once the problem and the folder are known good: bad input never builds the shim
    progress = Progress(args.quiet, args.verbose)
    say(args, f"solving {_label(args, spec)} ({spec.size}, {spec.kind}) -> {_shown(out)}")
    with staged(out, "run", "solve", args.force) as stage:
        summary, _ = _runner().run_solve(spec, args, stage, progress)
    progress.end()
    _print_summary(args, summary, _label(args, spec))
    if not summary["success"]:
        print(f"gbr: the solver did not converge ({summary['status']}); the last iterate is in {_shown(out)} (success = false). {_failure_hint(summary)}", file=sys.stderr)
        return EXIT_NOT_CONVERGED
    if summary.get("verified") is False:
        print(f"gbr: converged but not verified: {_unverified_reason(summary)}; results in {_shown(out)}, exit {EXIT_NOT_VERIFIED}", file=sys.stderr)
        return EXIT_NOT_VERIFIED
    return EXIT_OK


def _unverified_reason(summary: dict) -> str:
    """Why ``ocp.outcome.verified`` said no, in the order it asks."""
    check = summary.get("verification", {})
    tolerance = summary.get("verify_tolerance", check.get("tolerance"))
    gap = check.get("max_position_error")
    if gap is None:
        return f"the re-simulation of the controls failed ({check.get('error', 'no error recorded')})"
    if not gap <= tolerance:
        return f"the re-simulation of the controls drifts {gap:.3g} from the solution (tolerance {tolerance:g})"
    broken = {name: c for name, c in check.get("constraints", {}).items() if not c["largest"] <= tolerance}
    if broken:
        name, c = max(broken.items(), key=lambda item: item[1]["largest"])
        return f"the re-simulated controls violate {name} by {c['largest']:.3g} at t = {c['time']:.3g} (tolerance {tolerance:g})"
    rule = check.get("convergence", {}).get("rule", "")
    return f"verification not converged: the re-simulated numbers move with CVODES's tolerance ({rule})"


# The flags of a run's transcription, and the transcriptions each applies to.
_METHOD_FLAGS = {"degree": ("--degree", ("collocation",)), "scheme": ("--scheme", ("collocation",)), "form": ("--form", ("collocation",)),
                 "substeps": ("--substeps", ("multiple-shooting", "single-shooting"))}
# The flags of a solve, which a problem that is simulated (a schedule, a fit, a feedback law) does not use.
_SOLVE_FLAGS = {"transcription": "--method", "intervals": "--intervals", "max_iter": "--max-iter", "memory_limit": "--memory-limit"}


def check_run_flags(args, spec) -> None:
    """Refuse a flag given for a run it cannot apply to (exit 2, naming why): a transcription's option for another
    transcription, a solve's for a problem that is simulated, ``--samples`` for a solve whose rows are its nodes."""
    solves = spec.kind in ("guidance", "stabilization", "waypoints")
    label = _label(args, spec)
    if not solves:
        given = [flag for key, flag in {**_SOLVE_FLAGS, **{k: f for k, (f, _) in _METHOD_FLAGS.items()}}.items() if getattr(args, key, None) is not None]
        if given:
            raise BadInput(f"{given[0]} does not apply: {label} is a {spec.kind}, simulated, not solved (its [schedule] gives the controls); "
                           "drop it, or give a problem with an [objective] and no [schedule]")
        return
    transcription = spec.method().name
    for key, (flag, methods) in _METHOD_FLAGS.items():
        if getattr(args, key, None) is not None and transcription not in methods:
            raise BadInput(f"{flag} does not apply to {transcription} (it is an option of {' and '.join(methods)}); "
                           f"drop it, or add --method {methods[0]}")
    simulated = spec.kind == "waypoints" and spec.tables["objective"].get("primary") == "off-bang-off"
    if getattr(args, "samples", None) is not None and args.command in ("solve", "compare") and not simulated:
        raise BadInput(f"--samples does not apply: {label} is solved, and its trajectory.csv has the K + 1 nodes of the transcription "
                       "(--intervals sets them); --samples sets the rows of a simulation")


def _shown(path: Path) -> str:
    """A path as the user would write it: relative to the working directory when it lies below it."""
    try:
        return str(Path(path).relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def _failure_hint(summary: dict) -> str:
    status = summary.get("status", "")
    if status == "Maximum_Iterations_Exceeded":
        return "Raise --max-iter, or start from a better warm start."
    if status in ("Restoration_Failed", "Infeasible_Problem_Detected", "Error_In_Step_Computation"):
        return "Try --method multiple-shooting or more --intervals, a warm start closer to a solution, or wider t_f bounds."
    if status == "Invalid_Number_Detected":
        return "The model hit a singularity (agents met, where f_e is infinite): give a simulated warm start or t_f bounds."
    return "See `--verbose` for IPOPT's log."


def cmd_simulate(args) -> int:
    spec = load_spec(args.problem)
    _runner().check_samples(_runner().samples_of(args))
    out = prepare(args.out or default_out(args, spec), "run", "simulate", args.force)
    _runner().preflight(spec, args, simulate=True)
    progress = Progress(args.quiet, False)
    say(args, f"simulating {_label(args, spec)} ({spec.size}, {spec.kind}) -> {_shown(out)}")
    with staged(out, "run", "simulate", args.force) as stage:
        summary, _ = _runner().run_simulate(spec, args, stage, progress)
    progress.end()
    _print_summary(args, summary, _label(args, spec))
    return EXIT_OK


def cmd_compare(args) -> int:
    from .. import catalog
    from .compare import compare, default_folder, variants

    if args.problem in catalog.COMPARISONS:
        given = [flag for key, flag in (("feedback", "--feedback"), ("delta_time", "--delta-time")) if getattr(args, key, None) not in (None, False)]
        if given:
            raise BadInput(f"{given[0]} does not apply to {args.problem}, a named closed-loop comparison (its runs are fixed: "
                           f"{catalog.COMPARISONS[args.problem].against} against MPC on a mismatched plant); drop it")
    else:
        for _, spec in variants(args.problem, getattr(args, "delta_time", None), method_overrides(args)):
            check_run_flags(args, spec)
    out = prepare(args.out or default_folder(args.problem), "run", "compare", args.force)
    with staged(out, "run", "compare", args.force) as stage:
        summary = compare(args.problem, args, stage)
    say(args, f"wrote {_shown(out)}")
    return EXIT_OK if all(r.get("success", True) for r in summary["variants"]) else EXIT_NOT_CONVERGED


def cmd_mpc(args) -> int:
    """``gbr mpc``: the closed loop (:mod:`problems.app.mpc`); exit 3 when its first solve does not converge (nothing written)."""
    from ocp.mpc import MPCError

    from .mpc import run_mpc_spec, with_overrides

    spec = with_overrides(load_spec(args.problem, method_overrides(args)), args)
    check_run_flags(args, spec)
    for w in spec.warnings:
        print(f"gbr: warning: {w}", file=sys.stderr)
    out = prepare(args.out or default_out(args, spec), "run", "mpc", args.force)
    _runner().preflight(spec, args)
    activate_blas(args)  # as gbr solve: after its input is checked
    progress = Progress(args.quiet, False)
    say(args, f"closing the loop on {_label(args, spec)} ({spec.size}, {spec.kind}) -> {_shown(out)}")
    try:
        with staged(out, "run", "mpc", args.force) as stage:
            summary, _ = run_mpc_spec(spec, args, stage, progress)
    except MPCError as exc:
        progress.end()
        print(f"gbr: {exc}; nothing was written", file=sys.stderr)
        return EXIT_NOT_CONVERGED
    progress.end()
    for w in summary["warnings"]:
        print(f"gbr: warning: {w}", file=sys.stderr)
    if not args.quiet:
        print(_mpc_line(_label(args, spec), summary), flush=True)
    return EXIT_OK


def _mpc_line(label: str, summary: dict) -> str:
    """gbr mpc's closing line; the herd radius only where there is a herd (one evader has none)."""
    fmt = lambda v: "–" if v is None else f"{v:.6g}"  # noqa: E731
    steps = summary["step_solve_seconds"]
    herd = int(summary["size"].split("x")[1]) > 1
    line = (f"{label}: {summary['status']}; J {fmt(summary['cost']['total'])}, t_end {fmt(summary['final_time'])}, "
            f"miss {fmt(summary['miss'])}, at the target from t = {fmt(summary['time_to_target'])}"
            + (f", herd radius <= {fmt(summary['max_herd_radius'])}" if herd else "")
            + f"; step solves: median {fmt(steps['median'])} s, max {fmt(steps['max'])} s")
    if summary.get("open_loop"):
        line += f"; open loop on the plant: J {fmt(summary['open_loop']['cost']['total'])}, miss {fmt(summary['open_loop']['miss'])}"
    return line


def cmd_analyze(args) -> int:
    from models import analyze, kernel_set
    from models.analysis import QUANTITIES

    kernels, nu = args.kernels or "ko-zuazua-2020", 2.0 if args.nu is None else args.nu
    if args.problem:
        given = [flag for key, flag in (("kernels", "--kernels"), ("nu", "--nu")) if getattr(args, key) is not None]
        if given:
            raise BadInput(f"{given[0]} does not apply with a problem file: its [model] gives the kernels and the friction; "
                           "drop one of them")
        spec = load_spec(args.problem)
        kernels = spec.tables["model"]["kernels"]
        model = spec.model()
        nu = min(model.driver_friction + model.evader_friction)
    try:
        ks = kernel_set(kernels)
        result = analyze(ks, nu=nu, kappa_p=args.kappa_p, kappa_c=args.kappa_c)
    except (ValueError, ZeroDivisionError, ArithmeticError) as exc:
        raise BadInput(f"{first_line(exc)}; check --nu, --kappa-p and --kappa-c") from None
    for k, v in result.items():
        value = f"{v:.6g}" if isinstance(v, float) else "–" if v is None else str(v)
        print(f"{k:>16}: {value:<16} {QUANTITIES.get(k, '')}".rstrip() if k != "note" else f"{k:>16}: {value}")
    return EXIT_OK


def cmd_reproduce(args) -> int:
    from .reproduce import check_only, check_tree, reproduce

    only = [s.strip() for s in args.only.split(",")] if args.only is not None else None
    check_only(only)  # before the sweeps, which take minutes
    out = check_tree(args.out, args.force)  # a folder of the user's is refused before anything runs
    code = 0
    if getattr(args, "sweeps", False):  # first, so that the README the experiments write has their sections
        from .sweep import reproduce_sweeps

        code = reproduce_sweeps(out, None, args)
    return max(code, reproduce(out, only, args))


def cmd_bench(args) -> int:
    from .benchmark import main as bench_main

    return bench_main(args)


# --------------------------------------------------------------------------- parser

# How long gbr bench's quick look takes, as results/bench.json's quick_look measured it (seconds to the nearest 10, the
# load average of the machine then): tests/test_readme.py holds this and the README's sentence to that measurement.
QUICK_LOOK = {"seconds": 190, "cores": 2, "load_average": 4}
QUICK_LOOK_TEXT = (f"{QUICK_LOOK['seconds']} s on {QUICK_LOOK['cores']} cores at a load average of {QUICK_LOOK['load_average']} "
                   "(results/bench.json), less on a quiet machine")


SOLVE_OUT_HELP = ("output folder, replaced whole when the run ends (default: out/<alias or file name>, with the method options given "
                  "here appended, e.g. out/fig7-multiple-shooting-K200)")
# Each command's default folder as default_out() makes it.
SIMULATE_OUT_HELP = "output folder, replaced whole when the run ends (default: out/<alias or file name>, e.g. out/fig18)"
MPC_OUT_HELP = ("output folder, replaced whole when the run ends (default: out/<alias or file name>, with the method options given "
                "here appended, then -mpc: e.g. out/fig7-K40-mpc for gbr mpc fig7 --intervals 40)")
COMPARE_OUT_HELP = "output folder, replaced whole when the run ends (default: out/compare-<name or file name>, e.g. out/compare-fig8)"


def _common(p, solver=True, out_help=SOLVE_OUT_HELP):
    p.add_argument("--out", metavar="DIR", help=out_help)
    p.add_argument("--no-plot", action="store_true", help="write no PNG")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.add_argument("--samples", type=int, help="simulation output nodes (default 1001)")
    p.add_argument("--force", action="store_true", help="write into --out even when gbr did not write that folder (it is replaced: "
                                                        "what it holds is deleted); without it such a folder is refused")
    if solver:
        p.add_argument("--method", dest="transcription", choices=["collocation", "multiple-shooting", "single-shooting"], help="transcription (default: the problem's)")
        p.add_argument("--intervals", type=int, metavar="K", help="control intervals")
        p.add_argument("--degree", type=int, metavar="d", help="collocation degree")
        p.add_argument("--substeps", type=int, metavar="m", help="RK4 steps per interval (multiple shooting)")
        p.add_argument("--scheme", choices=["radau", "legendre"], help="collocation points")
        p.add_argument("--form", choices=["second-order", "first-order"], help="collocation variables: velocities only (default) or the whole state")
        p.add_argument("--max-iter", type=int, metavar="N", help="IPOPT iteration limit")
        p.add_argument("--memory-limit", type=number("a memory limit in GB", 0, above=True), metavar="GB", help="refuse a solve estimated to need more memory "
                                                                        "(default: 90 %% of the free memory; [solver] memory_limit_gb)")
        p.add_argument("--verbose", action="store_true", help="IPOPT's iteration log")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="gbr",
        description="Optimal control of herding (Ko & Zuazua's guidance-by-repulsion model): solve, simulate, compare, reproduce.",
        epilog="examples:\n  " + "\n  ".join(EXAMPLES.values()),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _debug_flag(parser, False)
    parser.add_argument("--blas", choices=BLAS_CHOICES, default="numpy",
                        help="the BLAS of IPOPT's MUMPS in the commands that solve: numpy (default) routes it to numpy's optimised "
                             "OpenBLAS (ocp.blas, built once into ~/.cache/gbr); casadi leaves casadi's own, as does GBR_BLAS=casadi")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    def add(name, help_text, func):
        p = sub.add_parser(name, help=help_text, description=help_text, epilog=f"example:\n  {EXAMPLES[name]}", formatter_class=argparse.RawDescriptionHelpFormatter)
        p.set_defaults(func=func)
        _debug_flag(p, argparse.SUPPRESS)  # after the command too (gbr solve fig7 --debug); absent, it leaves gbr --debug's value
        return p

    p = add("list", "every named problem: alias, size, kind and a title (-v: names, the paper's label, description)", cmd_list)
    p.add_argument("-v", "--verbose", action="store_true", help="each problem's other names and long description")
    p = add("show", "print a problem as a TOML problem file", cmd_show)
    p.add_argument("problem", metavar="NAME|FILE")
    p = add("solve", "solve a named problem or a problem file; write trajectory.csv, summary.json, plots", cmd_solve)
    p.add_argument("problem", metavar="NAME|FILE")
    _common(p)
    p = add("simulate", "simulate the [schedule] of a problem; write trajectory.csv, summary.json, plots", cmd_simulate)
    p.add_argument("problem", metavar="NAME|FILE")
    _common(p, solver=False, out_help=SIMULATE_OUT_HELP)
    p = add("sweep", "a grid of solves or simulations over problem-file keys, on Dask (pip install -e \".[sweep]\")", None)  # its func: configure_sweep's
    from .sweep import configure_parser as configure_sweep  # the commands' modules load when their parser is built, not before

    configure_sweep(p)
    p = add("animate", "write an animation (GIF; MP4 when ffmpeg is installed) of a solve, simulate or mpc output folder", None)  # likewise
    from .animate import configure_parser as configure_animate

    configure_animate(p)
    p = add("mpc", "receding-horizon control of a problem on its [plant]; write trajectory.csv, summary.json, steps.csv, plots", cmd_mpc)
    p.add_argument("problem", metavar="NAME|FILE")
    _common(p, out_help=MPC_OUT_HELP)
    from .mpc import configure_parser as configure_mpc

    configure_mpc(p)
    p = add("compare", "solve the running-cost and the minimum-time variants of one scenario side by side "
                       "(fig12-mpc, fig16a-mpc, fig18-mpc: open loop or a feedback law against MPC on one mismatched plant)", cmd_compare)
    p.add_argument("problem", metavar="NAME|FILE")
    p.add_argument("--delta-time", type=number("delta_2, a weight", 0), help="delta_2 of the minimum-time variant (default: the paper's 0.01)")
    p.add_argument("--feedback", action="store_true", help="also run the feedback law of Section 5 on the scenario")
    _common(p, out_help=COMPARE_OUT_HELP)
    p = add("analyze", "the one-driver quantities of Section 2 (r_p, bound, r_c, r_d, r_e, phases)", cmd_analyze)
    p.add_argument("problem", nargs="?", metavar="FILE", help="take kernels and friction from a problem")
    p.add_argument("--kernels", help="kernel set: ko-zuazua-2020 (the paper's, default) or escobedo-2016")
    p.add_argument("--nu", type=number("a friction", 0, above=True), help="friction of both agents (default 2)")
    p.add_argument("--kappa-p", type=number("a pursuit control"), default=1.0, help="constant pursuit control (default 1)")
    p.add_argument("--kappa-c", type=number("a circumvention control"), default=1.0, help="constant circumvention control (default 1)")
    p = add("reproduce", "run every experiment of the paper into results/ with a comparison table", cmd_reproduce)
    p.add_argument("--only", metavar="figN,...", help="a comma-separated subset")
    p.add_argument("--sweeps", action="store_true", help="also the named sweeps fig18-seeds, fig19-seeds, reachable-set, fig10b-tf, tf-bound into "
                                                         "<out>/sweeps (the sweep extra; several minutes)")
    _common(p, out_help="the results folder (default: results); each experiment's folder is replaced whole when it has finished, "
                        "then README.md and index.json are rewritten")
    p.set_defaults(out="results")
    p = add("bench", "time the named problems' build and solve (one run each, or medians with --repeats) and write bench.json "
                     f"(default out/bench); the quick look took {QUICK_LOOK_TEXT}", cmd_bench)
    p.add_argument("--repeats", type=number("a number of runs", 1, integer=True), default=1, metavar="N",
                   help="runs of each solve, each in a fresh process; the rows give their medians (default 1: a quick look)")
    p.add_argument("--all", action="store_true", help="both transcriptions of every guidance problem, the herds fig14, fig15 and the gates gate, gate-16 (the quick default: collocation, no herds, no gates)")
    p.add_argument("--scale", action="store_true", help="the 4-driver scale study N = 4 ... 128 (results/scaling.csv)")
    p.add_argument("--methods", metavar="NAME,...", help="transcriptions of the scale study (default single-shooting,collocation)")
    p.add_argument("--tuning", action="store_true", help="the measurements behind gbr's IPOPT defaults (results/tuning.md; --only names studies)")
    p.add_argument("--sizes", metavar="N,...", help="evader counts of the scale study (default 4,8,16,32,64,128)")
    p.add_argument("--wall-limit", type=number("a number of seconds", 0, above=True), default=900.0, metavar="S", help="stop any one solve after S seconds (IPOPT max_wall_time; default 900)")
    p.add_argument("--only", metavar="figN,...", help="a comma-separated subset of the benchmarked problems (with --tuning: of the studies)")
    p.add_argument("--out", metavar="DIR", help="where bench.json (scaling.*, tuning.*) go (default out/bench; results/ only when asked)")
    p.add_argument("--force", action="store_true", help="write into --out even when gbr did not write that folder")
    p.add_argument("--peer-blas", choices=BLAS_CHOICES, default="casadi",
                   help="the BLAS of the rockit peer's solves: casadi (default, as a rockit user runs it) or numpy (gbr's, as --blas numpy)")
    return parser


def _debug_flag(p, default) -> None:
    """``--debug``, declared once: on ``gbr`` (default False) and on each command (default SUPPRESS, so that a command's
    parser, whose values overwrite the parent's, sets it only when it is given there)."""
    p.add_argument("--debug", action="store_true", default=default, help="show tracebacks")


# Commands that run in a child process, so that an interrupt ends them at once in any phase.
INTERRUPTIBLE = ("solve", "simulate", "compare", "reproduce", "bench", "mpc")


def main(argv=None) -> int:
    """``gbr``: the commands that work run in a child process that an interrupt ends at once (:mod:`problems.app.interrupts`)."""
    previous = interrupts.install()  # first: from here a signal ends gbr with one line and exit 130, whatever loads next
    try:
        interrupts.phase("imports")
        code = _main(argv)
    except SystemExit as exc:  # argparse: --help (0) or a bad flag (2, one line)
        code = exc.code if isinstance(exc.code, int) else EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"gbr: interrupted during {interrupts.current_phase()}; nothing was written", file=sys.stderr)
        code = EXIT_INTERRUPTED
    finally:
        if argv is not None:  # called as a function (a script, a test): its caller's handlers again; the command exits now
            interrupts.restore(previous)
    close_stdout()
    return code


def _main(argv) -> int:
    parser = build_parser()
    interrupts.phase("parsing")
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return EXIT_OK
    if args.command in INTERRUPTIBLE:
        from .interrupts import run_interruptible

        checked = check_environment(args)
        if checked is not None:
            return checked
        where = Path(args.out) if getattr(args, "out", None) else Path("out") / "-"
        return run_interruptible(lambda: run_command(args), destinations=[where])
    previous = interrupts.in_process()
    try:
        return run_command(args)
    finally:
        interrupts.restore(previous)


def run_here(argv) -> int:
    """As :func:`main`, but in this process (no child, so no instant interrupts): for embedding and for tests that patch gbr.
    A signal raises KeyboardInterrupt meanwhile (SIGTERM and SIGHUP too), which ends the command with exit 130."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else EXIT_BAD_INPUT
    if not getattr(args, "command", None):
        return EXIT_OK
    previous = interrupts.in_process()
    try:
        return run_command(args)
    finally:
        interrupts.restore(previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
