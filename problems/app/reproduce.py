"""``gbr reproduce``: every experiment of the paper into ``results/<alias>/``, then ``results/README.md``.

This module runs the experiments (each multi-started where that counts), the named closed-loop comparisons and each
optimum against its counterpart's feedback law;
the README is assembled from what they left in the folder by :mod:`problems.app.results_readme`.
"""

from __future__ import annotations

import time
from pathlib import Path

from .. import catalog
from ..tomlfile import from_dict
from . import results_readme
from .errors import BadInput
from .output import atomic_write as atomic_write_text, write_json
from .progress import Items
from .runner import run_solve
from . import interrupts
from .staging import claim, staged

# The named closed-loop comparisons, run after the experiments.
CLOSED_LOOP = tuple(catalog.COMPARISONS)
# Each optimum against its counterpart's feedback law, by its folder.
HELD = catalog.HELD

__all__ = ["reproduce", "check_only", "check_tree", "CLOSED_LOOP", "HELD"]


def check_tree(out, force: bool = False) -> Path:
    """The results folder ``out``, checked before anything runs: new, empty, or a reproduce tree of gbr's (its marker,
    :mod:`problems.app.staging`; ``force`` adopts any other), then created and marked; returned absolute."""
    return claim(out, "reproduce", "reproduce", force)


def _run_one(alias: str, out: Path, args) -> dict:
    """One experiment into ``out/alias``, replaced whole when it has finished (:mod:`problems.app.staging`): a folder of
    the tree, whose marker is the tree's."""
    spec = catalog.get(alias)
    if _multi_starts(spec):
        spec = _multi_started(spec)
    with staged(out / alias, member=True) as stage:
        summary, _ = run_solve(spec, args, stage)
        if alias == "fig16a":  # every reading of the paper's feedback cost that was tried, beside the run
            from .feedback_readings import fig16a_readings, write_readings

            write_readings(stage, fig16a_readings(spec))
        if alias == "fig19":  # the readings of fig18's and fig19's feedback herding (start, gain, friction, 1/M, the release)
            from .feedback_herding import herding_readings, write_readings as write_herding_readings

            write_herding_readings(stage, herding_readings())
    return summary


def _multi_starts(spec) -> bool:
    """Which experiments `gbr reproduce` multi-starts: every guidance experiment of at most two evaders (the paper's) and
    every stabilisation of one (a herd's start is a minute-long solve; its one start is its catalogue one)."""
    return (spec.kind == "guidance" and spec.n_evaders <= 2) or (spec.kind == "stabilization" and spec.n_evaders == 1)


def _multi_started(spec):
    """An experiment solved from gbr's default starts and its own warm start, keeping the best optimum
    (:class:`ocp.multistart.MultiStartWarmStart`): `gbr solve` keeps the single catalogue start, fast; here the best counts."""
    d = spec.to_dict()
    own = d.get("warm_start")
    d["warm_start"] = {"kind": "multi-start", "starts": [own] if own else []}
    return from_dict(d)


def _kernels_figure(out: Path) -> None:
    from models import ESCOBEDO_2016, KO_ZUAZUA_2020

    from .plots import plot_kernels

    with staged(out / "fig2", member=True) as stage:  # whole or as it was, as every experiment's folder
        plot_kernels(KO_ZUAZUA_2020, path=stage / "kernels.png")
        plot_kernels([KO_ZUAZUA_2020, ESCOBEDO_2016], path=stage / "kernels-both.png")


def check_only(only) -> None:
    """``--only``'s names must be experiments (or fig2, or a closed-loop comparison): a one-line error otherwise."""
    unknown = [a for a in only or () if a not in catalog.aliases() and a != "fig2" and a not in CLOSED_LOOP and a not in HELD]
    if unknown:
        raise BadInput(f"--only: unknown experiment(s) {', '.join(repr(a) if not a else a for a in unknown)}; `gbr list` shows the aliases")


def reproduce(out: Path, only=None, args=None) -> int:
    """Run the experiments (all, or the aliases in ``only``); write results/README.md. Exit 0, or 3 if a solve failed."""
    check_only(only)
    out = check_tree(out, getattr(args, "force", False))
    aliases = catalog.aliases()
    if only:
        aliases = [a for a in aliases if a in only]
    quiet = getattr(args, "quiet", False)
    replaced = []

    def done(name: str) -> None:
        """An experiment's folder is replaced: what an interrupt from now on says was written."""
        replaced.append(name)
        interrupts.note(f"replaced {', '.join(f'{n}/' for n in replaced)} (finished before the interrupt); the other experiments' "
                        f"folders, README.md and index.json are as they were")

    if not only or "fig2" in only:
        interrupts.phase("fig2")
        _kernels_figure(out)
        done("fig2")
    summaries, failed = {}, []
    previous = results_readme.read_summaries(out)
    items = Items(len(aliases))
    for alias in aliases:
        t0 = time.perf_counter()
        interrupts.phase(alias)
        if not quiet:
            print(f"{alias} ...", end=" ", flush=True)
        try:
            summary = _run_one(alias, out, args)
            done(alias)
        except BadInput:
            raise  # the output cannot be written (a full disk): every experiment after this one would fail alike
        except Exception as exc:  # noqa: BLE001 - one broken experiment must not hide the others
            summary = {"name": alias, "success": False, "status": f"error: {exc}"}
        summaries[alias] = summary
        if not summary.get("success", False):
            failed.append(alias)
        if not quiet:
            print(f"{summary.get('status')} in {time.perf_counter() - t0:.1f} s {items.finished()}", flush=True)
    for name in [c for c in (*CLOSED_LOOP, *HELD) if not only or c in only]:
        t0 = time.perf_counter()
        if not quiet:
            print(f"{name} ...", flush=True)
        interrupts.phase(name)
        try:
            _run_closed_loop(name, out, args)
            done(name)
        except BadInput:
            raise
        except Exception as exc:  # noqa: BLE001 - as for the experiments: say so, go on
            failed.append(name)
            print(f"{name}: error: {exc}", flush=True)
        if not quiet:
            print(f"{name} in {time.perf_counter() - t0:.1f} s", flush=True)
    merged = previous | summaries
    interrupts.phase("README.md and index.json")
    write_json(out / "index.json", {a: _brief(s) for a, s in merged.items()})
    atomic_write_text(out / "README.md", results_readme.text(out, merged))
    return 3 if failed else 0


def _run_closed_loop(name: str, out: Path, args) -> None:
    """A named closed-loop comparison (:mod:`problems.app.mpc`), or an optimum against its feedback law
    (:data:`HELD`), into ``out/name``, replaced whole when it has finished."""
    from .compare import optimum_against_feedback
    from .mpc import compare_closed_loop

    with staged(out / name, member=True) as stage:
        if name in HELD:
            optimum_against_feedback(HELD[name], args, stage)
        else:
            compare_closed_loop(name, args, stage)


def _brief(s: dict) -> dict:
    """An experiment's entry in index.json: its summary's headline keys."""
    keys = ("name", "kind", "size", "success", "status", "verified", "verify_tolerance", "objective", "final_time", "running_unweighted", "miss", "final_error", "reached", "iterations", "cost", "seconds", "verification", "fit", "closest_approach", "max_herd_radius", "events")
    return {k: s[k] for k in keys if k in s}
