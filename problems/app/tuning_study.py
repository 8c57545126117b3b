"""``gbr bench --tuning``: the measurements behind gbr's default IPOPT settings, into results/tuning.{json,md}.

Each default of :mod:`ocp.options` and :mod:`ocp.tuning` is measured against the alternative it
replaced, on the named problems it was chosen for: IPOPT iterations, status, J and seconds of
every solve (in this process, one after another).  results/tuning.md is rendered from the JSON
by :func:`render`, so the note cannot drift from the numbers.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

__all__ = ["STUDIES", "run_tuning", "render"]

GUIDANCE = ("fig7", "fig8a", "fig8b", "fig9a", "fig9b", "fig10a", "fig10b")
RUNNING_COST = ("fig6", "fig8a", "fig9a", "fig10a")

# (study, question, problem aliases, transcriptions, {label: [method] overrides | [solver] options}, gbr's choice)
STUDIES = (
    ("theta_max_fact", "The filter's ceiling theta_max_fact: IPOPT's default 1e4 against gbr's guidance default 1.",
     GUIDANCE, ("collocation", "multiple-shooting"), {"IPOPT 1e4": {"options": {"theta_max_fact": 1e4}}, "gbr 1": {}}, "gbr 1"),
    ("objective_scaling", "Running-cost guidance (delta_2 = 0): the objective as it is against scaled by 100.",
     RUNNING_COST, ("collocation",), {"scale 1": {"options": {"obj_scaling_factor": 1.0}}, "gbr 100": {}}, "gbr 100"),
    ("mumps_scaling", "MUMPS's own scaling of the KKT matrix (IPOPT's default) against none (gbr's).",
     ("fig8a", "fig9a", "fig9b", "fig13"), ("collocation",),
     {"MUMPS scaling": {"options": {"mumps_scaling": 77, "mumps_permuting_scaling": 7}}, "gbr none": {}}, "gbr none"),
    ("mumps_ordering", "MUMPS's pivot order: METIS (gbr's above 6000 variables) against MUMPS's automatic choice.",
     ("fig7", "fig13", "fig15"), ("collocation",),
     {"automatic": {"options": {"mumps_pivot_order": 7}}, "METIS": {"options": {"mumps_pivot_order": 5}}}, "by size"),
    ("collocation_form", "Second-order collocation (velocities only at the collocation points) against the whole state.",
     ("fig9b", "fig13"), ("collocation",), {"first-order": {"method": {"form": "first-order"}}, "gbr second-order": {}}, "gbr second-order"),
)

WALL_LIMIT = 120.0  # seconds of IPOPT per solve: a setting that wanders is stopped, and reported as such


def _one(alias: str, transcription: str, change: dict) -> dict:
    from dataclasses import replace

    from ocp import solve

    from .. import catalog

    spec = catalog.get(alias, {"transcription": transcription, **change.get("method", {})})
    solver = spec.solver()
    solver = replace(solver, options={**solver.options, "max_wall_time": WALL_LIMIT, **change.get("options", {})})
    t0 = time.perf_counter()
    sol = solve(spec.problem(), spec.method(), spec.warm_start(), solver)
    return {"status": sol.status, "iterations": int(sol.iterations), "J": float(sol.cost["total"]),
            "seconds": time.perf_counter() - t0, "n_variables": int(sol.raw.get("n_variables", 0))}


def run_tuning(out_dir="results", quiet: bool = False, only=None) -> dict:
    """Run every study (or those named in ``only``), write ``tuning.json`` and ``tuning.md`` into ``out_dir``."""
    from .output import write_json
    from .output import atomic_write as atomic_write_text

    studies = []
    for name, question, aliases, transcriptions, variants, choice in STUDIES:
        if only and name not in only:
            continue
        rows = []
        for alias in aliases:
            for tr in transcriptions:
                for label, change in variants.items():
                    if not quiet:
                        print(f"tuning {name}: {alias} {tr} {label} ...", end=" ", flush=True)
                    row = {"problem": alias, "transcription": tr, "variant": label, **_one(alias, tr, change)}
                    rows.append(row)
                    if not quiet:
                        print(f"{row['status']} {row['iterations']} it {row['seconds']:.1f} s", flush=True)
        studies.append({"study": name, "question": question, "choice": choice, "rows": rows})
    out = Path(out_dir)
    result = {"wall_limit_s": WALL_LIMIT, "studies": studies}
    write_json(out / "tuning.json", result)
    atomic_write_text(out / "tuning.md", render(result))
    return result


def render(result: dict) -> str:
    """results/tuning.md from the JSON of :func:`run_tuning`."""
    lines = ["# Why gbr's solver defaults are what they are", "",
             "Written by `gbr bench --tuning` from `tuning.json` (each solve in one process, one after another,",
             f"2 cores; IPOPT stopped after {result['wall_limit_s']:.0f} s). The defaults live in `ocp/options.py`",
             "(by the size of the NLP) and `ocp/tuning.py` (by the kind of problem).", ""]
    for study in result["studies"]:
        lines += [f"## {study['study']}", "", study["question"], f"gbr's choice: **{study['choice']}**.", "",
                  "| problem | transcription | variables | setting | status | iterations | J | seconds |",
                  "|---|---|---|---|---|---|---|---|"]
        for r in study["rows"]:
            lines.append(f"| {r['problem']} | {r['transcription']} | {r['n_variables']} | {r['variant']} | {r['status']} | "
                         f"{r['iterations']} | {r['J']:.8g} | {r['seconds']:.2f} |")
        lines.append("")
    return "\n".join(lines)


def load(out_dir="results") -> dict:
    return json.loads((Path(out_dir) / "tuning.json").read_text())
