"""``gbr sweep``: grids of independent runs of one problem, on Dask (``pip install -e ".[sweep]"``).

A sweep is a base problem (a named problem or a problem file), a set of *axes* over problem-file
keys, and what to keep.  Every point of the grid is the base problem's document with the axes'
keys set, validated as a problem file is (:func:`problems.tomlfile.from_dict`) before anything
runs, and run as ``gbr solve`` or ``gbr simulate`` in a process of its own, with a wall-time
limit, on a Dask cluster: a LocalCluster by default (one worker process per core, one thread
each, a memory limit per worker), or an existing cluster (``--scheduler ADDRESS``).

Sweep files
-----------

A sweep file is TOML::

    name = "friction"              # optional (default: the file's stem); the default output folder
    description = "..."            # optional, one line
    base = "fig7"                  # required: a named problem, or a problem file (relative to this file)
    command = "solve"              # or "simulate" (default: "solve", "simulate" when the base has no [objective])
    combine = "product"            # or "zip" (the axes' i-th values together; equal lengths)
    keep = "summary"               # or "folders": also each point's trajectory.csv
    wall_limit = 600               # seconds per point (> 0); a point still running then is killed: "timeout"
    invalid = "error"              # or "skip": a point the problem-file checks refuse is recorded, not run
    samples = 1001                 # simulation output nodes (gbr simulate --samples)
    radius_threshold = 0.3         # the herd radius whose first passage t_radius_exceeds reports

    [set]                          # keys set in every point (optional)
    "method.intervals" = 50

    [axes]                         # one entry per axis: a problem-file key, dotted
    "model.friction" = [1.0, 2.0, 4.0]                     # a list of values (any TOML values)
    "agents.evaders.seed" = { seeds = 20 }                 # 0..19 ({ seeds = n, first = k }: k..k+n-1)
    "objective.delta_running" = { geomspace = [1e-3, 1e-1, 5] }  # 5 values, geometric, ends included
    "objective.target.0" = { linspace = [-4, 4, 17] }      # 17 values, ends included; ".0": list index
    "schedule.t_on" = { range = [0, 6.5, 0.5] }            # as Python's range: [start,] stop[, step], stop excluded

    [map]                          # optional: draw the points in the plane (map.png)
    at = "target"                  # "target" (objective.target) or "final" (the evaders' final barycenter)
    colour = "final_time"          # a column of the table

A key is dotted through the problem's tables (``objective.target``), a number indexes a list
(``agents.drivers.0.1``: the first driver's y); quote dotted keys (an unquoted ``a.b = 1`` is read
as nested tables, which is accepted too).  A sweep with ``[parts.NAME]`` tables runs several such
sweeps (each part takes the top-level keys as defaults and gets its own folder ``NAME/``).

On the command line, ``gbr sweep NAME|FILE --vary KEY=V1,V2,... --vary KEY=START:STOP[:STEP]``
sweeps a problem without a file (``--set KEY=VALUE`` for fixed keys; a range excludes STOP as in
Python); the same options add or replace axes of a sweep file or a named sweep.

Outputs (``--out DIR``, default ``out/sweeps/<name>``)
-----------------------------------------------------

* ``points/<key>/``: ``problem.toml`` (the point's complete problem file), ``point.json`` (its
  status, exit code, message, seconds, worker), ``summary.json`` (when the run wrote one),
  ``stderr.txt`` (when not empty), ``trajectory.csv`` with ``keep = "folders"``.  ``<key>`` is the
  first 16 hex digits of the sha256 of the canonical JSON of the point's validated document
  (every key, defaults included; not ``name``, ``description``, ``figure``, which change no
  result) with the command (and ``samples`` for runs that simulate).  Each folder is written in a
  staging folder and renamed into place: it is complete or absent.
* ``table.csv`` (and ``table.parquet`` when pyarrow imports): one row per point, see :data:`COLUMNS`.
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
2 for bad input (before anything runs).
"""

from __future__ import annotations

import argparse
import copy
import csv
import datetime as _dt
import difflib
import hashlib
import io
import itertools
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import tomllib
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from ..schema import ProblemFileError
from .runner import BadInput

__all__ = ["Sweep", "Part", "Point", "load_sweep", "parse_sweep", "expand", "point_key", "run_sweep", "run_point", "run_named",
           "reproduce_sweeps", "benchmark_sweep", "configure_parser", "cmd_sweep", "main", "COLUMNS", "DASK_MISSING", "FINAL"]

DASK_MISSING = 'gbr sweep needs Dask: pip install -e ".[sweep]"'
COMMANDS, COMBINES, KEEPS, INVALIDS = ("solve", "simulate"), ("product", "zip"), ("summary", "folders"), ("error", "skip")
TOP_KEYS = ("name", "description", "parts")
PART_KEYS = ("base", "command", "combine", "keep", "wall_limit", "invalid", "samples", "radius_threshold", "set", "axes", "map")
DEFAULTS = {"combine": "product", "keep": "summary", "wall_limit": 600.0, "invalid": "error", "samples": 1001, "radius_threshold": 0.3}
SPEC_KEYS = ("range", "linspace", "geomspace", "seeds")
# Statuses whose result a re-run would reproduce: not re-run.
FINAL = ("done", "not converged", "not verified", "bad input")
EXIT_STATUS = {0: "done", 2: "bad input", 3: "not converged", 4: "not verified", 130: "interrupted"}
# Keys of the document that change no result: left out of the point's hash.
META_KEYS = ("name", "description", "figure")
# The table's columns after the axes.  Always: ...; the cost terms and extras only when some point has them.
COLUMNS = ("key", "status", "exit_code", "message", "verified", "success", "solver_status", "J", "J_terminal", "J_running", "J_time",
           "J_evaders", "J_state", "running_unweighted", "final_time", "miss", "final_error", "reached", "iterations", "resim_gap",
           "local_gap", "seconds", "solve_seconds", "max_herd_radius", "t_radius_exceeds", "closest_time", "closest_distance",
           "evader_x", "evader_y", "fit_t_on", "fit_t_off", "fit_kappa_c", "fit_final_time")
_OPTIONAL = ("J_terminal", "J_running", "J_time", "J_evaders", "J_state", "max_herd_radius", "t_radius_exceeds", "closest_time",
             "closest_distance", "evader_x", "evader_y", "fit_t_on", "fit_t_off", "fit_kappa_c", "fit_final_time", "resim_gap", "local_gap")
_COST_TERMS = {"terminal": "J_terminal", "running": "J_running", "time": "J_time", "evaders": "J_evaders", "state": "J_state"}
_MAX_POINTS = 100_000


# --------------------------------------------------------------------------- the definition


@dataclass
class Point:
    """One point of a part: its axis values, and either its key and problem file (``toml``) or why it is invalid."""

    index: int
    values: dict
    key: str | None = None      # 16 hex digits (the folder name); None when invalid
    digest: str | None = None   # the whole sha256
    toml: str | None = None
    error: str | None = None


@dataclass
class Part:
    """One sweep: a base problem, its axes, what to run and keep.  A sweep file without parts has one part, named ""."""

    name: str
    base: str
    command: str
    combine: str
    keep: str
    wall_limit: float
    invalid: str
    samples: int
    radius_threshold: float
    set: dict
    axes: dict                  # key -> list of values
    map: dict | None
    base_spec: object = field(repr=False, default=None)
    base_doc: dict = field(repr=False, default_factory=dict)
    points: list = field(repr=False, default_factory=list)

    def definition(self) -> dict:
        out = {k: getattr(self, k) for k in PART_KEYS if k not in ("map",)}
        if self.map:
            out["map"] = self.map
        return out


@dataclass
class Sweep:
    name: str
    description: str | None
    parts: list
    source: str = "<dict>"
    composite: bool = False
    raw: dict = field(default_factory=dict, repr=False)  # the document as given (axes as written: ranges, seeds)

    def definition(self) -> dict:
        out = {"name": self.name}
        if self.description:
            out["description"] = self.description
        if self.composite:
            out["parts"] = {p.name: p.definition() for p in self.parts}
        else:
            out.update(self.parts[0].definition())
        return out


def _fail(source, message):
    return ProblemFileError(message, None, source)


def _check_choice(source, where, key, value, choices):
    if value not in choices:
        raise _fail(source, f"{where}{key} = {value!r} is not one of {', '.join(repr(c) for c in choices)}")
    return value


def _number(source, where, key, value, positive=True, integer=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (integer and not isinstance(value, int)):
        raise _fail(source, f"{where}{key} = {value!r}: expected {'an integer' if integer else 'a number'}")
    if not math.isfinite(value) or (positive and value <= 0):
        raise _fail(source, f"{where}{key} = {value!r}: expected a finite number > 0")
    return value


def _unknown(source, where, key, known):
    close = difflib.get_close_matches(key, known, n=1, cutoff=0.6)
    hint = f"; did you mean {close[0]!r}?" if close else f"; the keys are {', '.join(known)}"
    return _fail(source, f"{where}unknown key {key!r}{hint}")


def _flatten(table: dict, prefix="", stop=None) -> dict:
    """Nested tables ``{"a": {"b": 1}}`` as dotted keys ``{"a.b": 1}``; ``stop(value)`` keeps a dict as a value."""
    out = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and v and not (stop and stop(v)):
            out.update(_flatten(v, key + ".", stop))
        else:
            out[key] = v
    return out


def _is_spec(v) -> bool:
    return isinstance(v, dict) and any(k in v for k in SPEC_KEYS)


def axis_values(key: str, spec, source="<sweep>") -> list:
    """The values of one axis from its specification: a list, or ``{range|linspace|geomspace|seeds = ...}``."""
    where = f"axes.{key}: "
    if isinstance(spec, list):
        if not spec:
            raise _fail(source, f"{where}an empty list of values; give at least one")
        return list(spec)
    if not isinstance(spec, dict):
        return [spec]
    kinds = [k for k in SPEC_KEYS if k in spec]
    extra = set(spec) - set(SPEC_KEYS) - {"first"}
    if len(kinds) != 1 or extra or ("first" in spec and kinds != ["seeds"]):
        raise _fail(source, f"{where}{spec!r}: give a list, or one of {{ range = [start, stop, step] }}, {{ linspace = [start, stop, n] }}, "
                            "{ geomspace = [start, stop, n] }, { seeds = n, first = 0 }")
    kind, arg = kinds[0], spec[kinds[0]]
    if kind == "seeds":
        n = _number(source, where, "seeds", arg, integer=True)
        first = spec.get("first", 0)
        if isinstance(first, bool) or not isinstance(first, int) or first < 0:
            raise _fail(source, f"{where}first = {first!r}: expected an integer >= 0")
        return list(range(first, first + n))
    if not isinstance(arg, list) or not all(isinstance(a, (int, float)) and not isinstance(a, bool) and math.isfinite(a) for a in arg):
        raise _fail(source, f"{where}{kind} = {arg!r}: expected a list of finite numbers")
    if kind == "range":
        return _range(arg, source, where)
    if len(arg) != 3 or not isinstance(arg[2], int) or isinstance(arg[2], bool) or arg[2] < 1:
        raise _fail(source, f"{where}{kind} = {arg!r}: expected [start, stop, n] with an integer n >= 1")
    a, b, n = float(arg[0]), float(arg[1]), arg[2]
    if kind == "geomspace" and (a <= 0 or b <= 0):
        raise _fail(source, f"{where}geomspace = {arg!r}: start and stop must be > 0")
    if n == 1:
        return [a]
    if kind == "linspace":
        return [_tidy(a + (b - a) * k / (n - 1)) for k in range(n)]
    return [_tidy(a * (b / a) ** (k / (n - 1))) for k in range(n)]


def _tidy(x: float) -> float:
    """Round off the last bits of grid values (0.30000000000000004 -> 0.3), so files and keys read as written."""
    r = float(f"{x:.12g}")
    return r if abs(r - x) <= 1e-12 * max(1.0, abs(x)) else x


def _range(arg, source="<sweep>", where=""):
    if not 1 <= len(arg) <= 3:
        raise _fail(source, f"{where}range = {arg!r}: expected [stop], [start, stop] or [start, stop, step]")
    start, stop, step = (0, arg[0], 1) if len(arg) == 1 else (arg[0], arg[1], 1) if len(arg) == 2 else tuple(arg)
    if step == 0:
        raise _fail(source, f"{where}range = {arg!r}: the step must not be 0")
    if all(isinstance(v, int) for v in (start, stop, step)):
        values = list(range(start, stop, step))
    else:
        n = math.ceil((stop - start) / step - 1e-9)
        values = [_tidy(start + k * step) for k in range(max(n, 0))]
    if not values:
        raise _fail(source, f"{where}range = {arg!r} is empty")
    if len(values) > _MAX_POINTS:
        raise _fail(source, f"{where}range = {arg!r} has {len(values)} values; at most {_MAX_POINTS}")
    return values


def parse_sweep(doc: dict, source: str = "<dict>", base_dir=None) -> Sweep:
    """Validate a sweep document (what ``tomllib`` returns from a sweep file) into a :class:`Sweep` (points not yet expanded)."""
    if not isinstance(doc, dict):
        raise _fail(source, "a sweep must be a table")
    known = TOP_KEYS + PART_KEYS
    for k in doc:
        if k not in known:
            raise _unknown(source, "", k, list(known))
    name = doc.get("name", "sweep")
    if not isinstance(name, str) or not name or "/" in name or "\\" in name:
        raise _fail(source, f"name = {name!r}: expected a non-empty string without / or \\")
    description = doc.get("description")
    if description is not None and not isinstance(description, str):
        raise _fail(source, "description: expected a string")
    defaults = {k: v for k, v in doc.items() if k in PART_KEYS}
    parts_doc = doc.get("parts")
    if parts_doc is None:
        parts = [_parse_part("", defaults, source, base_dir)]
    else:
        if not isinstance(parts_doc, dict) or not parts_doc:
            raise _fail(source, "parts: expected a table of [parts.NAME] tables")
        for k in ("axes", "map"):
            if k in defaults:
                raise _fail(source, f"{k}: with [parts] give {k} in each part, not at the top level")
        parts = []
        for pname, pdoc in parts_doc.items():
            if not isinstance(pdoc, dict):
                raise _fail(source, f"parts.{pname}: expected a table")
            if not re.fullmatch(r"[A-Za-z0-9_.-]+", pname) or pname.startswith("."):
                raise _fail(source, f"parts.{pname}: a part's name is a folder name: letters, digits, - _ .")
            merged = dict(defaults)
            merged.update(pdoc)
            for k in ("set",):
                if isinstance(defaults.get(k), dict) and isinstance(pdoc.get(k), dict):
                    merged[k] = {**_flatten(defaults[k]), **_flatten(pdoc[k])}
            parts.append(_parse_part(pname, merged, source, base_dir))
    return Sweep(name, description, parts, source, parts_doc is not None, copy.deepcopy(doc))


def _parse_part(pname: str, d: dict, source, base_dir) -> Part:
    from .runner import load_spec

    where = f"parts.{pname}." if pname else ""
    for k in d:
        if k not in PART_KEYS:
            raise _unknown(source, where, k, list(PART_KEYS))
    if "base" not in d:
        raise _fail(source, f"{where}base: required (a named problem, or a problem file relative to the sweep file)")
    base = d["base"]
    if not isinstance(base, str) or not base:
        raise _fail(source, f"{where}base = {base!r}: expected a named problem or a path")
    from .. import catalog

    ref = base
    if base_dir is not None and not Path(base).is_absolute() and (Path(base_dir) / base).is_file():
        ref = str((Path(base_dir) / base).resolve())
    elif Path(base).is_file():
        ref = str(Path(base).resolve())
    try:
        if ref == base and not base.endswith(".toml") and base in catalog.aliases() + catalog.names():
            spec = catalog.get(base)  # a named problem, whatever the current folder holds
        else:
            spec = load_spec(ref)
    except ProblemFileError as exc:
        raise _fail(source, f"{where}base = {base!r}: {exc}") from None
    default_command = "solve" if spec.tables["objective"] is not None else "simulate"
    command = _check_choice(source, where, "command", d.get("command", default_command), COMMANDS)
    if command == "simulate" and spec.tables["schedule"] is None:
        raise _fail(source, f'{where}command = "simulate": the base {base!r} has no [schedule] to simulate; use command = "solve"')
    combine = _check_choice(source, where, "combine", d.get("combine", DEFAULTS["combine"]), COMBINES)
    keep = _check_choice(source, where, "keep", d.get("keep", DEFAULTS["keep"]), KEEPS)
    invalid = _check_choice(source, where, "invalid", d.get("invalid", DEFAULTS["invalid"]), INVALIDS)
    wall = float(_number(source, where, "wall_limit", d.get("wall_limit", DEFAULTS["wall_limit"])))
    samples = _number(source, where, "samples", d.get("samples", DEFAULTS["samples"]), integer=True)
    if samples < 2:
        raise _fail(source, f"{where}samples = {samples}: expected an integer >= 2")
    radius = float(_number(source, where, "radius_threshold", d.get("radius_threshold", DEFAULTS["radius_threshold"])))
    sets = d.get("set", {}) or {}
    if not isinstance(sets, dict):
        raise _fail(source, f"{where}set: expected a table of KEY = value")
    sets = _flatten(sets)
    raw_axes = d.get("axes", {}) or {}
    if not isinstance(raw_axes, dict):
        raise _fail(source, f"{where}axes: expected a table of KEY = values")
    axes = {k: axis_values(k, v, source) for k, v in _flatten(raw_axes, stop=_is_spec).items()}
    for k in axes:
        if k in sets:
            raise _fail(source, f"{where}{k} is both in [set] and in [axes]; keep one")
    mp = d.get("map")
    if mp is not None:
        if not isinstance(mp, dict) or set(mp) - {"at", "colour"}:
            raise _fail(source, f'{where}map: expected {{ at = "target"|"final", colour = COLUMN }}')
        mp = {"at": _check_choice(source, where, "map.at", mp.get("at", "final"), ("target", "final")), "colour": str(mp.get("colour", "final_time"))}
    base_doc = spec.to_dict()
    ws = base_doc.get("warm_start") or {}
    if ws.get("kind") == "solution" and not Path(ws["path"]).expanduser().is_absolute():
        ws["path"] = str(((spec.base_dir or Path.cwd()) / Path(ws["path"]).expanduser()).resolve())
    return Part(pname, base, command, combine, keep, wall, invalid, samples, radius, sets, axes, mp, spec, base_doc)


# --------------------------------------------------------------------------- the points


def _assign(doc: dict, key: str, value, what: str):
    """Set the dotted ``key`` of the problem document ``doc`` to ``value`` (numbers index lists)."""
    parts = key.split(".")
    if not all(parts):
        raise BadInput(f"{what}: {key!r} is not a dotted key (a.b.c)")
    node = doc
    for depth, p in enumerate(parts):
        last = depth == len(parts) - 1
        if isinstance(node, list):
            if not re.fullmatch(r"\d+", p) or int(p) >= len(node):
                raise BadInput(f"{what}: {'.'.join(parts[:depth]) or 'the document'} is a list of {len(node)} in the base problem; "
                               f"{p!r} is not an index of it (0..{len(node) - 1})")
            p = int(p)
        elif not isinstance(node, dict):
            raise BadInput(f"{what}: {'.'.join(parts[:depth])} is a value in the base problem, not a table")
        if last:
            node[p] = copy.deepcopy(value)
        else:
            nxt = node[p] if (isinstance(node, list) or p in node) else None
            if not isinstance(nxt, (dict, list)):
                nxt = {}
                node[p] = nxt
            node = nxt


def point_key(doc: dict, command: str, samples: int | None = None) -> str:
    """The sha256 (hex) of a point: canonical JSON of its validated document (without name, description, figure) and the command.

    ``samples`` is part of it for runs that simulate (it changes their output).
    """
    core = {k: v for k, v in doc.items() if k not in META_KEYS}
    payload = {"command": command, "problem": core}
    if samples is not None:
        payload["samples"] = int(samples)
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def _describe(values: dict) -> str:
    return ", ".join(f"{k} = {json.dumps(v)}" for k, v in values.items()) or "no axes"


def _combos(part: Part):
    keys = list(part.axes)
    lists = [part.axes[k] for k in keys]
    if part.combine == "zip":
        lengths = {len(v) for v in lists}
        if len(lengths) > 1:
            raise BadInput(f"{'parts.' + part.name + ': ' if part.name else ''}combine = \"zip\" needs axes of equal lengths, got "
                           + ", ".join(f"{k}: {len(v)}" for k, v in zip(keys, lists)))
        combos = list(zip(*lists))
    else:
        n = math.prod(len(v) for v in lists)
        if n > _MAX_POINTS:
            raise BadInput(f"the product of the axes has {n} points; at most {_MAX_POINTS}")
        combos = list(itertools.product(*lists))
    return [dict(zip(keys, c)) for c in combos]


def expand(part: Part) -> list:
    """The part's points, each validated as a problem file (:func:`problems.tomlfile.from_dict`); fills ``part.points``.

    Raises :class:`BadInput` naming the point and the axis for a value the checks refuse
    (unless ``invalid = "skip"``: the point is kept, with its ``error``).
    """
    from ..tomlfile import dumps, from_dict

    label = f"parts.{part.name}: " if part.name else ""
    combos = _combos(part)
    points = []
    for i, values in enumerate(combos):
        doc = copy.deepcopy(part.base_doc)
        where = f"{label}point {i + 1} of {len(combos)} ({_describe(values)})"
        for k, v in part.set.items():
            _assign(doc, k, v, f"{where}: set {k}")
        for k, v in values.items():
            _assign(doc, k, v, f"{where}: axis {k}")
        try:
            spec = from_dict(doc, source=where, base_dir=part.base_spec.base_dir)
        except ProblemFileError as exc:
            if part.invalid == "skip":
                points.append(Point(i, values, error=exc.detail))
                continue
            raise BadInput(f"{where}: {exc.detail}") from None
        kind_simulates = part.command == "simulate" or spec.kind in ("simulation", "feedback", "waypoints")
        digest = point_key(spec.to_dict(), part.command, part.samples if kind_simulates else None)
        points.append(Point(i, values, digest[:16], digest, dumps(spec)))
    if not any(p.key for p in points):
        raise BadInput(f"{label}every point is invalid; the first: {points[0].error if points else 'no points'}")
    part.points = points
    return points


# --------------------------------------------------------------------------- loading


def _parse_value(text: str):
    """One command-line value: a TOML value (1, 1.5, "a", true, [1, 2]) or, failing that, the bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text.strip()


_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


def _assignment(text: str, option: str, form: str) -> tuple[str, str]:
    """``KEY=REST`` of a command-line option, both sides non-empty, or :class:`BadInput` naming the expected form."""
    key, sep, rhs = (part.strip() for part in text.partition("="))
    if not (sep and key and rhs):
        raise BadInput(f"{option} {text!r}: expected {form}")
    return key, rhs


def parse_vary(text: str):
    """``KEY=V1,V2,...`` or ``KEY=START:STOP[:STEP]`` (STOP excluded, as Python's range): ``(key, values)``."""
    key, rhs = _assignment(text, "--vary", "KEY=V1,V2,... or KEY=START:STOP[:STEP]")
    if re.fullmatch(rf"{_NUM}:{_NUM}(?::{_NUM})?", rhs):
        nums = [_parse_value(x) for x in rhs.split(":")]
        try:
            return key, _range(nums, "--vary", f"{key}: ")
        except ProblemFileError as exc:
            raise BadInput(f"--vary {text!r}: {exc.detail}") from None
    try:
        values = tomllib.loads(f"v = [{rhs}]")["v"]
    except tomllib.TOMLDecodeError:
        values = [_parse_value(x) for x in rhs.split(",") if x.strip()]
    if not values:
        raise BadInput(f"--vary {text!r}: no values")
    return key, values


def parse_set(text: str):
    """``KEY=VALUE`` (a TOML value or a bare string): ``(key, value)``."""
    key, rhs = _assignment(text, "--set", "KEY=VALUE")
    return key, _parse_value(rhs)


def _is_sweep_document(data: dict) -> bool:
    return "agents" not in data and any(k in data for k in ("base", "axes", "parts"))


def load_sweep(ref: str, vary=(), sets=(), overrides: dict | None = None) -> Sweep:
    """A sweep from a named sweep, a sweep file, or a problem (named or a file) with ``vary``.

    ``vary``: ``KEY=VALUES`` strings (:func:`parse_vary`), which add or replace axes; ``sets``:
    ``KEY=VALUE`` strings; ``overrides``: top-level keys (``command``, ``combine``, ``keep``,
    ``wall_limit``, ``samples``) that replace the file's (in every part).
    """
    from .. import sweeps as named

    base_dir, source = None, f"<named sweep {ref}>"
    path = Path(ref)
    if named.has(ref) and not path.is_file():
        doc = named.get(ref)
    elif ref.endswith(".toml") or path.is_file():
        if not path.is_file():
            raise ProblemFileError("no such sweep or problem file", None, ref)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise ProblemFileError(f"not valid TOML: {exc}", None, ref) from None
        if _is_sweep_document(data):
            doc, base_dir, source = data, path.parent, str(path)
            doc.setdefault("name", path.stem)
        else:
            doc, source = {"name": f"{path.stem}-sweep", "base": str(path.resolve())}, "--vary"
    else:
        from .. import catalog

        try:
            catalog.get(ref)
        except ProblemFileError as exc:
            close = difflib.get_close_matches(ref.lower(), named.names(), n=2, cutoff=0.5)
            hint = f" (a named sweep? did you mean {', '.join(close)}?)" if close else "; `gbr sweep --list` shows the named sweeps"
            raise BadInput(f"{ref!r} is neither a named sweep, a sweep file, nor a problem: {exc}{hint}") from None
        doc, source = {"name": f"{ref}-sweep", "base": ref}, "--vary"
    quick = source == "--vary"
    for key, value in (overrides or {}).items():
        if value is None:
            continue
        doc[key] = value
        for pdoc in (doc.get("parts") or {}).values():
            if isinstance(pdoc, dict):
                pdoc[key] = value
    if vary or sets:
        if doc.get("parts"):
            raise BadInput(f"--vary/--set: {ref} has parts ({', '.join(doc['parts'])}); edit a copy of it (`gbr sweep --show {ref}`)")
        axes = _flatten(doc.get("axes") or {}, stop=_is_spec) if isinstance(doc.get("axes"), dict) else doc.get("axes", {})
        for text in vary:
            key, values = parse_vary(text)
            axes[key] = values
        doc["axes"] = axes
        setd = _flatten(doc.get("set") or {}) if isinstance(doc.get("set"), dict) else doc.get("set", {})
        for text in sets:
            key, value = parse_set(text)
            setd[key] = value
        doc["set"] = setd
        if quick:
            names = [re.sub(r"[^A-Za-z0-9_.-]", "", k.split(".")[-1] if not k.split(".")[-1].isdigit() else ".".join(k.split(".")[-2:]))
                     for k in axes]
            doc["name"] = "-".join([doc["name"].removesuffix("-sweep")] + names)[:80]
    if quick and not doc.get("axes"):
        raise BadInput(f"{ref} is a problem, not a sweep: give axes with --vary KEY=V1,V2,... (or a sweep file, or a named sweep: `gbr sweep --list`)")
    return parse_sweep(doc, source, base_dir)


def dumps_sweep(sweep_or_doc) -> str:
    """TOML text of a sweep document (``gbr sweep --show``)."""
    from ..schema import _key_text, _value_text

    doc = (sweep_or_doc.raw or sweep_or_doc.definition()) if isinstance(sweep_or_doc, Sweep) else sweep_or_doc

    def value(v):
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{_key_text(k)} = {value(x)}" for k, x in v.items()) + " }"
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return _value_text(v)

    def table(prefix, d, lines):
        subs = [(k, v) for k, v in d.items() if isinstance(v, dict) and k in ("set", "axes", "map", "parts")]
        for k, v in d.items():
            if not (isinstance(v, dict) and k in ("set", "axes", "map", "parts")):
                lines.append(f"{_key_text(k)} = {value(v)}")
        for k, v in subs:
            if k == "parts":
                for pname, pdoc in v.items():
                    lines.append("")
                    lines.append(f"[parts.{_key_text(pname)}]")
                    table(f"parts.{_key_text(pname)}.", pdoc, lines)
                continue
            lines.append("")
            lines.append(f"[{prefix}{k}]")
            for kk, vv in v.items():
                lines.append(f"{_key_text(kk)} = {value(vv)}")

    lines: list = []
    table("", doc, lines)
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- one point (on a worker)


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
    """Run one point in a process of its own (the Dask task; also callable directly) and return its record.

    ``task``: ``problem`` (TOML text), ``argv`` (the gbr arguments after the interpreter, with
    ``{problem}`` and ``{out}`` to fill in), ``wall_limit`` (s), ``memory_limit`` (bytes or None),
    ``keep`` ("summary" or "folders"), ``python`` (the interpreter command, default this one's),
    ``radius_threshold``.  The child runs in a temporary folder of the worker, which is removed;
    what it wrote comes back in the record (``files``: name -> bytes), so workers need no shared
    file system.
    """
    t0 = time.monotonic()
    started = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    tmp = Path(tempfile.mkdtemp(prefix="gbr-point-"))
    record = {"status": "error", "exit_code": None, "message": "", "worker": f"{os.uname().nodename}:{os.getpid()}", "started": started}
    try:
        (tmp / "problem.toml").write_text(task["problem"])
        python = task.get("python") or sys.executable
        argv = [python] + [a.format(problem=str(tmp / "problem.toml"), out=str(tmp / "out")) for a in task["argv"]]
        env = dict(os.environ)
        env["PYTHONPATH"] = _package_root() + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            env.setdefault(var, "1")
        env.setdefault("MPLBACKEND", "Agg")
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
                    if f.is_file() and f.name != "summary.json":
                        files[f.name] = f.read_bytes()
        record["extras"] = extras
        record["files"] = files
        return record
    except Exception as exc:  # noqa: BLE001 - a point's own failure is a row, never a lost task
        record.update({"status": "error", "message": f"{type(exc).__name__}: {exc}", "seconds": time.monotonic() - t0, "files": {}, "extras": {}})
        return record
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


# --------------------------------------------------------------------------- the engine (client side)


def _require_dask():
    try:
        import dask  # noqa: F401
        import distributed
    except ImportError:
        raise BadInput(DASK_MISSING) from None
    return distributed


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _hms(seconds) -> str:
    if seconds is None or not math.isfinite(seconds):
        return "?"
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def _write_text(path: Path, text: str):
    from models.trajectory import atomic_write_text

    atomic_write_text(path, text)


def _write_json(path: Path, data):
    from .output import jsonable

    _write_text(path, json.dumps(jsonable(data), indent=2, sort_keys=True, allow_nan=False) + "\n")


def _part_dir(out: Path, part: Part) -> Path:
    return out / part.name if part.name else out


def _read_record(folder: Path) -> dict | None:
    try:
        return json.loads((folder / "point.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _clean_staging(points_dir: Path):
    if points_dir.is_dir():
        for p in points_dir.iterdir():
            if p.name.startswith((".stage-", ".old-")):
                shutil.rmtree(p, ignore_errors=True)


def _store(points_dir: Path, point: Point, record: dict):
    """Write a point's folder through a staging folder and a rename: it is whole or absent."""
    points_dir.mkdir(parents=True, exist_ok=True)
    stage = points_dir / f".stage-{point.key}-{uuid.uuid4().hex[:8]}"
    stage.mkdir()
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
        old = points_dir / f".old-{point.key}-{uuid.uuid4().hex[:8]}"
        os.rename(final, old)
        os.rename(stage, final)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.rename(stage, final)
    return record


def _task(part: Part, point: Point, memory_limit, python, blas) -> dict:
    argv = ["-m", "problems.app.sweep_point", f"{part.wall_limit:g}", "--"]
    if blas:
        argv += ["--blas", blas]
    argv += [part.command, "{problem}", "--out", "{out}", "--no-plot", "--quiet", "--samples", str(part.samples)]
    return {"problem": point.toml, "argv": argv, "wall_limit": part.wall_limit, "memory_limit": memory_limit, "keep": part.keep,
            "python": python, "radius_threshold": part.radius_threshold, "key": point.key}


class Progress:
    """Points done / failed / running / left, elapsed and estimated time left: one updating line on a terminal, else a line every ``every`` s."""

    def __init__(self, label: str, total: int, finished_before: int, quiet=False, stream=None, every=10.0):
        self.label, self.total, self.before = label, total, finished_before
        self.quiet, self.stream = quiet, stream or sys.stdout
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.t0, self.every, self.last = time.monotonic(), every, 0.0
        self.done = self.failed = self.running = 0
        self._width = 0

    def line(self) -> str:
        elapsed = time.monotonic() - self.t0
        ran = self.done + self.failed
        left = self.total - ran
        eta = elapsed / ran * left if ran else None
        return (f"{self.label}: {self.before + self.done}/{self.before + self.total} done, {self.failed} failed, {self.running} running, "
                f"{left - self.running if left > self.running else 0} queued; {_hms(elapsed)} elapsed, ~{_hms(eta) if left else '0:00:00'} left")

    def update(self, done, failed, running, force=False):
        self.done, self.failed, self.running = done, failed, running
        if self.quiet:
            return
        now = time.monotonic()
        if self.tty:
            if force or now - self.last >= 0.5:
                text = self.line()
                self.stream.write("\r" + text + " " * max(0, self._width - len(text)))
                self.stream.flush()
                self._width, self.last = len(text), now
        elif force or now - self.last >= self.every:
            self.stream.write(self.line() + "\n")
            self.stream.flush()
            self.last = now

    def close(self):
        if not self.quiet and self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _total_memory() -> int | None:
    try:
        import psutil

        return int(psutil.virtual_memory().total)
    except ImportError:  # pragma: no cover
        return None


def _parse_bytes(text):
    if text is None or isinstance(text, (int, float)):
        return None if text is None else int(text)
    try:
        from dask.utils import parse_bytes

        return int(parse_bytes(text))
    except (ImportError, ValueError):
        raise BadInput(f"--memory-limit {text!r}: expected a size such as 4GB or 2GiB") from None


def _execute(tasks: list, on_result, *, scheduler=None, workers=None, memory_limit=None, allowed_failures=1, progress=None):
    """Run ``tasks`` (:func:`run_point`'s) on Dask; call ``on_result(index, record)`` for each as it finishes.

    Returns the wall time from the first submission to the last result (s).
    """
    distributed = _require_dask()
    import logging

    import dask

    from problems.app.sweep import run_point as task_function  # by reference, also when this file runs as __main__

    cluster = client = None
    config = {"distributed.scheduler.allowed-failures": int(allowed_failures), "distributed.scheduler.worker-saturation": 1.0}
    with dask.config.set(config):
        if scheduler:
            try:
                client = distributed.Client(scheduler, timeout="20s")
            except (OSError, TimeoutError) as exc:
                raise BadInput(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        else:
            n = min(workers or _default_workers(), max(1, len(tasks)))
            # dashboard_address ":0": any free port (the scheduler always serves HTTP; 8787 may belong to another cluster)
            cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                               memory_limit=memory_limit if memory_limit else "auto",
                                               dashboard_address=":0", silence_logs=logging.ERROR)
            client = distributed.Client(cluster)
    pending = {}
    try:
        t0 = time.monotonic()
        for i, task in enumerate(tasks):
            fut = client.submit(task_function, task, key=f"gbr-point-{task.get('key', i)}-{uuid.uuid4().hex[:8]}", pure=False)
            pending[fut] = i
        threads, threads_at = sum(client.nthreads().values()), time.monotonic()
        done = failed = 0
        while pending:
            finished = [f for f in pending if f.done()]
            for fut in finished:
                i = pending.pop(fut)
                if fut.status == "finished":
                    try:
                        record = fut.result()
                    except Exception as exc:  # noqa: BLE001
                        record = {"status": "error", "message": f"{type(exc).__name__}: {exc}"}
                elif fut.status == "cancelled":
                    record = {"status": "cancelled", "message": "the task was cancelled"}
                else:
                    exc = fut.exception()
                    if type(exc).__name__ == "KilledWorker":
                        record = {"status": "worker died", "message": f"the Dask worker running it died, and Dask gave up on it ({_first_line(exc)})"}
                    else:
                        record = {"status": "error", "message": f"{type(exc).__name__}: {_first_line(exc)}"}
                record.setdefault("files", {})
                on_result(i, record)
                if record["status"] == "done":
                    done += 1
                else:
                    failed += 1
            if time.monotonic() - threads_at > 5:
                threads, threads_at = sum(client.nthreads().values()), time.monotonic()
            if progress:
                progress.update(done, failed, min(len(pending), threads))
            if pending:
                time.sleep(0.2)
        elapsed = time.monotonic() - t0
        return elapsed
    except BaseException:
        if pending:
            try:
                client.cancel(list(pending))
            except Exception:  # noqa: BLE001 - shutting down
                pass
        raise
    finally:
        try:
            client.close()
        finally:
            if cluster is not None:
                cluster.close()


def _first_line(exc) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


# --------------------------------------------------------------------------- tables, statistics


def _mean_xy(points):
    if not points:
        return None, None
    xs = [p[0] for p in points]
    ys = [p[1] for p in points]
    return sum(xs) / len(xs), sum(ys) / len(ys)


def point_row(point: Point, record: dict | None, summary: dict | None) -> dict:
    """The table's row of a point (axes first, then :data:`COLUMNS`)."""
    row = dict(point.values)
    row["key"] = point.key
    if point.error is not None:
        row.update({"status": "invalid", "message": point.error})
        return row
    if record is None:
        row["status"] = "pending"
        return row
    row.update({"status": record.get("status"), "exit_code": record.get("exit_code"), "message": record.get("message") or None,
                "seconds": record.get("seconds")})
    extras = record.get("extras") or {}
    for k in ("max_herd_radius", "t_radius_exceeds"):
        if extras.get(k) is not None:
            row[k] = extras[k]
    if summary:
        cost = summary.get("cost") or {}
        ver = summary.get("verification") or {}
        row.update({
            "verified": summary.get("verified"),
            "success": summary.get("success"),
            "solver_status": summary.get("status"),
            "J": cost.get("total"),
            "running_unweighted": summary.get("running_unweighted"),
            "final_time": summary.get("final_time"),
            "miss": summary.get("miss"),
            "final_error": summary.get("final_error"),
            "reached": summary.get("reached"),
            "iterations": summary.get("iterations"),
            "resim_gap": ver.get("max_position_error"),
            "local_gap": ver.get("max_interval_error"),
            "solve_seconds": sum(v for v in (summary.get("seconds") or {}).values() if isinstance(v, (int, float))) or None,
        })
        for term, col in _COST_TERMS.items():
            if term in cost:
                row[col] = cost[term]
        if summary.get("max_herd_radius") is not None:
            row["max_herd_radius"] = summary["max_herd_radius"]
        ca = summary.get("closest_approach") or {}
        if ca:
            row["closest_time"], row["closest_distance"] = ca.get("time"), ca.get("distance")
        ev = summary.get("evaders_final")
        if ev:
            row["evader_x"], row["evader_y"] = _mean_xy(ev)
        for k, v in (summary.get("fit") or {}).items():
            if f"fit_{k}" in COLUMNS:
                row[f"fit_{k}"] = v
    return row


def table_columns(axes, rows) -> list:
    cols = list(axes) + [c for c in COLUMNS if c not in _OPTIONAL or any(r.get(c) is not None for r in rows)]
    return cols


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return str(v)


def write_table(folder: Path, columns, rows) -> list:
    """``table.csv`` (and ``table.parquet`` when pyarrow imports) of ``rows``; returns the files written."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_cell(r.get(c)) for c in columns])
    _write_text(folder / "table.csv", buf.getvalue())
    written = [folder / "table.csv"]
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return written
    data = {}
    for c in columns:
        col = [r.get(c) for r in rows]
        kinds = {("bool" if isinstance(v, bool) else "num" if isinstance(v, (int, float)) else "str" if isinstance(v, str) else "json")
                 for v in col if v is not None}
        if kinds == {"num"}:
            col = [None if v is None else float(v) for v in col] if any(isinstance(v, float) for v in col) else col
        elif len(kinds) > 1 or kinds == {"json"}:
            col = [None if v is None else v if isinstance(v, str) else json.dumps(v) for v in col]
        data[c] = col
    tmp = folder / f".table.parquet.{uuid.uuid4().hex[:8]}.tmp"
    try:
        pq.write_table(pa.table(data), tmp)
        os.replace(tmp, folder / "table.parquet")
        written.append(folder / "table.parquet")
    except Exception as exc:  # noqa: BLE001 - Parquet is a convenience; the CSV is the table
        tmp.unlink(missing_ok=True)
        print(f"gbr: warning: table.parquet not written ({type(exc).__name__}: {exc})", file=sys.stderr)
    return written


def _numeric(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def statistics(rows, columns) -> dict:
    """n, median, quartiles, min, max and mean of each numeric column over the ``done`` rows."""
    import numpy as np

    out = {}
    done = [r for r in rows if r.get("status") == "done"]
    for c in columns:
        vals = [r.get(c) for r in done]
        nums = [v for v in vals if _numeric(v)]
        if not nums or c in ("exit_code",):
            if c == "reached" and any(isinstance(v, bool) for v in vals):
                out[c] = {"n": len(vals), "true": sum(1 for v in vals if v is True)}
            continue
        a = np.asarray(nums, float)
        q1, med, q3 = np.percentile(a, [25, 50, 75])
        out[c] = {"n": int(a.size), "missing": len(vals) - int(a.size), "median": float(med), "q1": float(q1), "q3": float(q3),
                  "min": float(a.min()), "max": float(a.max()), "mean": float(a.mean())}
    return out


# --------------------------------------------------------------------------- plots


_PLOT_METRICS = ("J", "final_time", "running_unweighted", "miss", "final_error", "t_radius_exceeds", "max_herd_radius", "closest_time",
                 "iterations", "seconds")
_LABELS = {"J": "J", "final_time": "t_f", "miss": "miss", "final_error": "final error", "running_unweighted": "running cost (1/M)∫κc²",
           "t_radius_exceeds": "first t with herd radius > {thr:g}", "max_herd_radius": "max herd radius", "closest_time": "closest approach t",
           "iterations": "iterations", "seconds": "seconds (point)"}


def _label(column, part) -> str:
    return _LABELS.get(column, column).format(thr=part.radius_threshold)


def _metrics(rows, limit=6):
    done = [r for r in rows if r.get("status") == "done"]
    ms = [m for m in _PLOT_METRICS if any(_numeric(r.get(m)) for r in done) and len({r.get(m) for r in done}) > 1]
    return ms[:limit]


def _figure(n_panels, width=4.2, height=3.2, cols=3):
    from matplotlib.figure import Figure

    cols = min(cols, max(1, n_panels))
    rows = math.ceil(n_panels / cols)
    fig = Figure(figsize=(width * cols, height * rows))  # fixed margins: a layout engine costs seconds per figure
    fig.subplots_adjust(left=0.75 / (width * cols), right=1 - 0.25 / (width * cols), bottom=0.6 / (height * rows),
                        top=1 - 0.55 / (height * rows), wspace=0.42, hspace=0.45)
    axes = [fig.add_subplot(rows, cols, k + 1) for k in range(n_panels)]
    return fig, axes


def _save(fig, path: Path):
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.png")
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, path)


def plot_part(folder: Path, part: Part, rows, title: str) -> list:
    """The part's plots: lines per numeric axis, a heat map for a two-axis product; returns the files."""
    import matplotlib

    matplotlib.use("Agg")
    written = []
    metrics = _metrics(rows)
    if not metrics:
        return written
    numeric_axes = [k for k in part.axes if all(_numeric(v) for v in part.axes[k])]
    done = [r for r in rows if r.get("status") == "done"]
    failed = [r for r in rows if r.get("status") not in ("done", "invalid", "pending")]
    # A line per axis (against the first axis for zipped ones); a two-axis product gets its heat map instead.
    line_axes = numeric_axes[:1] if part.combine == "zip" else [] if len(part.axes) == 2 and len(numeric_axes) == 2 else numeric_axes
    for axis in line_axes:
        others = [k for k in part.axes if k != axis] if part.combine == "product" else []
        groups = {}
        for r in done:
            groups.setdefault(tuple(json.dumps(r.get(k)) for k in others), []).append(r)
        fig, axs = _figure(len(metrics))
        aggregate = len(groups) > 8
        for ax, m in zip(axs, metrics):
            if aggregate:
                import numpy as np

                xs = sorted({r[axis] for r in done})
                med = [np.nanmedian([r[m] if _numeric(r.get(m)) else np.nan for r in done if r[axis] == x] or [np.nan]) for x in xs]
                ax.plot(xs, med, "o-", color="black", label=f"median over {len(groups)} combinations")
            else:
                for g, rs in sorted(groups.items()):
                    rs = sorted((r for r in rs if _numeric(r.get(m))), key=lambda r: r[axis])
                    label = ", ".join(f"{k.split('.')[-1]}={json.loads(v)}" for k, v in zip(others, g)) or None
                    ax.plot([r[axis] for r in rs], [r[m] for r in rs], "o" if axis.endswith("seed") else "o-", ms=3.5, lw=1, label=label)
            if axis.endswith("seed"):
                vals = [r[m] for r in done if _numeric(r.get(m))]
                if vals:
                    import numpy as np

                    ax.axhline(float(np.median(vals)), color="grey", ls="--", lw=1, label="median")
            for r in failed:
                if _numeric(r.get(axis)):
                    ax.axvline(r[axis], color="red", lw=0.6, alpha=0.4)
            ax.set_xlabel(axis)
            ax.set_ylabel(_label(m, part))
            if m in ("J", "final_error", "miss") and all(r[m] > 0 for r in done if _numeric(r.get(m))):
                vals = [r[m] for r in done if _numeric(r.get(m))]
                if vals and max(vals) / min(vals) > 100:
                    ax.set_yscale("log")
            ax.grid(alpha=0.3)
        handles, labels = axs[0].get_legend_handles_labels()
        if labels and len(labels) <= 10:
            axs[0].legend(fontsize=7)
        fig.suptitle(f"{title}: {len(done)} done, {len(failed)} failed" + (" (red lines)" if failed else ""))
        name = "lines.png" if len(line_axes) == 1 else f"lines-{axis.replace('.', '_')}.png"
        _save(fig, folder / name)
        written.append(folder / name)
    if part.combine == "product" and len(part.axes) == 2:
        written += _heatmap(folder, part, rows, metrics[:4], title)
    return written


def _heatmap(folder, part, rows, metrics, title):
    import numpy as np

    (kx, xs), (ky, ys) = list(part.axes.items())
    fig, axs = _figure(len(metrics), width=4.6, height=3.8)
    index = {(json.dumps(r.get(kx)), json.dumps(r.get(ky))): r for r in rows}
    for ax, m in zip(axs, metrics):
        grid = np.full((len(ys), len(xs)), np.nan)
        for i, y in enumerate(ys):
            for j, x in enumerate(xs):
                r = index.get((json.dumps(x), json.dumps(y)))
                if r is not None and r.get("status") == "done" and _numeric(r.get(m)):
                    grid[i, j] = r[m]
        mesh = ax.pcolormesh(np.arange(len(xs) + 1) - 0.5, np.arange(len(ys) + 1) - 0.5, np.ma.masked_invalid(grid), shading="flat", cmap="viridis")
        fig.colorbar(mesh, ax=ax, label=_label(m, part))
        for i, y in enumerate(ys):
            for j, x in enumerate(xs):
                r = index.get((json.dumps(x), json.dumps(y)))
                if r is not None and r.get("status") not in ("done", "invalid"):
                    ax.plot(j, i, "x", color="red", ms=5)
        step_x, step_y = max(1, len(xs) // 8), max(1, len(ys) // 8)
        ax.set_xticks(range(0, len(xs), step_x), [_short(v) for v in xs[::step_x]])
        ax.set_yticks(range(0, len(ys), step_y), [_short(v) for v in ys[::step_y]])
        ax.set_xlabel(kx)
        ax.set_ylabel(ky)
    fig.suptitle(f"{title} (red x: failed, blank: invalid or failed)")
    _save(fig, folder / "heatmap.png")
    return [folder / "heatmap.png"]


def _short(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else json.dumps(v) if isinstance(v, (list, dict)) else str(v)


def _map_points(part: Part, rows):
    """(x, y, colour value, status, reached) per row of a part with a [map]."""
    out = []
    tomls = {p.key: p.toml for p in part.points if p.key}
    for r in rows:
        if r.get("status") in ("invalid", "pending"):
            continue
        if part.map["at"] == "target":
            doc = tomllib.loads(tomls[r["key"]]) if r.get("key") in tomls else None
            target = (doc or {}).get("objective", {}).get("target")
            if target is None:
                continue
            x, y = target
        else:
            if r.get("evader_x") is None:
                continue
            x, y = r["evader_x"], r["evader_y"]
        c = r.get(part.map["colour"])
        out.append((x, y, c if _numeric(c) else None, r.get("status"), r.get("reached")))
    return out


def plot_map(path: Path, parts_rows: list, title: str):
    """``map.png``: for each part with a [map], its points in the plane coloured by the map's column; start positions marked.

    Points ``at = "target"`` that are not reached (or did not finish) are grey crosses; every
    other part's points are drawn in light grey behind.
    """
    import matplotlib

    matplotlib.use("Agg")
    from .plots import DRIVER_COLORS, EVADER_COLORS

    mapped = [(part, rows) for part, rows in parts_rows if part.map]
    if not mapped:
        return None
    fig, axs = _figure(len(mapped), width=6.0, height=5.4, cols=2)
    everything = [(part, _map_points(part, rows)) for part, rows in mapped]
    for ax, (part, pts) in zip(axs, everything):
        for other, opts in everything:
            if other is not part and opts:
                ax.scatter([p[0] for p in opts], [p[1] for p in opts], s=6, color="0.85", zorder=1,
                           label=f"{other.name or 'other'} (grey)")
        good = [p for p in pts if p[3] == "done" and (part.map["at"] != "target" or p[4]) and p[2] is not None]
        bad = [p for p in pts if p not in good]
        if good:
            sc = ax.scatter([p[0] for p in good], [p[1] for p in good], c=[p[2] for p in good], s=26 if part.map["at"] == "target" else 12,
                            cmap="viridis", zorder=3, marker="s" if part.map["at"] == "target" else "o")
            fig.colorbar(sc, ax=ax, label=_label(part.map["colour"], part))
        if bad:
            label = "not reached / failed" if part.map["at"] == "target" else "failed"
            ax.scatter([p[0] for p in bad], [p[1] for p in bad], marker="x", color="0.35", s=22, zorder=2, label=label)
        drivers, evaders = part.base_spec.positions()
        ax.scatter(drivers[:, 0], drivers[:, 1], marker="s", s=70, color=DRIVER_COLORS[0], edgecolor="black", zorder=4, label="driver start")
        ax.scatter(evaders[:, 0], evaders[:, 1], marker="s", s=70, color=EVADER_COLORS[0], edgecolor="black", zorder=4, label="evader start")
        what = "reached targets (squares)" if part.map["at"] == "target" else "evader final positions"
        n_reached = sum(1 for p in pts if p[3] == "done" and p[4]) if part.map["at"] == "target" else len(good)
        ax.set_title(f"{part.name or title}: {what}, {n_reached}/{len(pts)}", fontsize=10)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.set_xlabel("x")
        ax.set_ylabel("y")
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(title)
    _save(fig, path)
    return path


# --------------------------------------------------------------------------- running a sweep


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
    _write_json(folder / "sweep.json", data)
    if plots:
        try:
            files += plot_part(folder, part, rows, title)
            if part.map and not sweep.composite:
                plot_map(folder / "map.png", [(part, rows)], title)
                files.append(folder / "map.png")
        except Exception as exc:  # noqa: BLE001 - a plot must not lose a table
            print(f"gbr: warning: plots of {title} not drawn ({type(exc).__name__}: {exc})", file=sys.stderr)
    return {"rows": rows, "columns": columns, "counts": counts, "stats": stats, "files": files}


def run_sweep(sweep: Sweep, out, *, scheduler=None, workers=None, memory_limit=None, python=None, blas=None, retry_failed=False,
              quiet=False, plots=True, allowed_failures=1, stream=None) -> dict:
    """Run the sweep's points that have not finished into ``out`` and write its tables, sweep.json and plots.

    Returns ``{"exit": 0 | 3, "parts": {name: {counts, stats, rows, ...}}, "ran": n, "skipped": n, "seconds": s}``.
    A KeyboardInterrupt cancels the rest, writes what finished, and propagates.  From a script, call
    it under ``if __name__ == "__main__":``: the LocalCluster spawns its workers, which import the
    main module (the ``gbr`` command and ``python -m`` have the guard).
    """
    out = Path(out)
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
            rec = _read_record(folder / "points" / p.key)
            ok = rec is not None and rec.get("key") == p.digest and (rec.get("status") == "done" if retry_failed else rec.get("status") in FINAL)
            if ok:
                finished_before += 1
            else:
                todo.append((part, p))
    # sweep.json before anything runs: the definition and every point's key (pending or finished).
    for part in sweep.parts:
        _finish_part(_part_dir(out, part), sweep, part, plots=False, started=started)
    mem_point = _parse_bytes(memory_limit)
    if mem_point is None and not scheduler:
        total = _total_memory()
        n = min(workers or _default_workers(), max(1, len(todo)))
        mem_point = total // n if total else None
    say = (lambda text: None) if quiet else (lambda text: print(text, flush=True, file=stream or sys.stdout))
    say(f"sweep {sweep.name}: {finished_before + len(todo)} points to have"
        + (f" ({finished_before} finished before, {len(todo)} to run)" if finished_before else f", {len(todo)} to run")
        + f" -> {out}" + (f" on {scheduler}" if scheduler else ""))
    elapsed = 0.0
    t0 = time.monotonic()
    if todo:
        tasks = [_task(part, p, mem_point, python, blas) for part, p in todo]
        progress = Progress(f"sweep {sweep.name}", len(todo), finished_before, quiet, stream)
        last_write = [time.monotonic()]

        def on_result(i, record):
            part, p = todo[i]
            _store(_part_dir(out, part) / "points", p, record)
            if time.monotonic() - last_write[0] > 30:  # keep sweep.json and the table current during long sweeps
                for q in sweep.parts:
                    _finish_part(_part_dir(out, q), sweep, q, plots=False, started=started)
                last_write[0] = time.monotonic()

        try:
            elapsed = _execute(tasks, on_result, scheduler=scheduler, workers=workers, memory_limit=mem_point,
                               allowed_failures=allowed_failures, progress=progress)
        except BaseException:
            progress.close()
            for part in sweep.parts:
                _finish_part(_part_dir(out, part), sweep, part, plots=False, started=started)
            raise
        progress.update(progress.done, progress.failed, 0, force=True)
        progress.close()
    result = {"parts": {}, "ran": len(todo), "skipped": finished_before, "seconds": elapsed, "wall": time.monotonic() - t0}
    parts_rows = []
    bad = 0
    for part in sweep.parts:
        info = _finish_part(_part_dir(out, part), sweep, part, plots=plots, started=started)
        result["parts"][part.name] = info
        parts_rows.append((part, info["rows"]))
        bad += sum(1 for r in info["rows"] if r["status"] not in ("done", "invalid"))
    if sweep.composite:
        top = {"name": sweep.name, "description": sweep.description, "definition": sweep.definition(), "updated": _now(),
               "parts": {part.name: {"folder": part.name, "counts": result["parts"][part.name]["counts"]} for part in sweep.parts}}
        _write_json(out / "sweep.json", top)
        if plots and any(p.map for p in sweep.parts):
            try:
                plot_map(out / "map.png", parts_rows, sweep.name)
            except Exception as exc:  # noqa: BLE001
                print(f"gbr: warning: map.png not drawn ({type(exc).__name__}: {exc})", file=sys.stderr)
    result["exit"] = 3 if bad else 0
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
            lines.append(f"  failed: {_describe({k: r[k] for k in part.axes})}: {r['status']}: {r.get('message') or ''}")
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
        _require_dask()
    except BadInput as exc:
        print(f"gbr: sweeps skipped: {exc}", file=sys.stderr)
        return 0
    status = 0
    for name in names or named.REPRODUCE:
        res = run_named(name, Path(out) / "sweeps" / name, quiet=getattr(args, "quiet", False), blas=getattr(args, "blas", None))
        status = max(status, res["exit"])
    return status


# --------------------------------------------------------------------------- benchmark


def benchmark_sweep(n: int = 100, out="results", workers=None, quiet=False, blocks: int = 10) -> dict:
    """``n`` cheap points (Figure 3's off-bang-off simulation over ``n`` values of t_off) on a LocalCluster against the same
    points one after another in this process, through the same runner (:func:`run_point`: a process per point, both ways).

    The points go in ``blocks`` blocks, each run both ways, in alternating order (parallel first in
    even blocks, sequential first in odd ones): on a shared machine, load from other work then weighs on
    both alike (``blocks = 1``: the whole sweep, then the whole sequence).  One LocalCluster (``workers``
    processes, one thread each) serves every block; its start-up is timed apart.  Writes
    ``out/sweep-bench.json``: the wall times, their ratio sequential / parallel (with and without the
    cluster's start-up), cores, workers, per-block times and load averages.
    """
    import logging

    import numpy as np

    distributed = _require_dask()
    out = Path(out)
    values = [_tidy(2.5 + (13.0 - 2.5) * k / max(1, n - 1)) for k in range(n)]
    doc = {"name": "sweep-bench", "base": "fig3", "command": "simulate", "wall_limit": 120, "axes": {"schedule.t_off": values}}
    part = parse_sweep(doc, "<benchmark>").parts[0]
    expand(part)
    cores = _default_workers()
    workers = workers or cores
    blocks = max(1, min(int(blocks), n))
    tasks = [_task(part, p, None, None, None) for p in part.points]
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
        client.run(lambda: __import__("problems.app.sweep"))  # what a worker imports for its first task, as a sweep's start-up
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
                    _execute([tasks[i] for i in chunk], lambda i, rec: got.append(rec["status"]), scheduler=cluster.scheduler_address)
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
        "measured": _now(),
    }
    out.mkdir(parents=True, exist_ok=True)
    _write_json(out / "sweep-bench.json", data)
    say(f"  parallel {parallel:.1f} s (+ {startup:.1f} s cluster start-up), sequential {sequential:.1f} s: ratio {data['ratio']:.2f} "
        f"({data['ratio_without_startup']:.2f} without the start-up) on {cores} cores -> {out / 'sweep-bench.json'}")
    return data


# --------------------------------------------------------------------------- the command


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
    p.add_argument("--wall-limit", type=float, metavar="S", help="seconds per point (default: the sweep's, else 600)")
    p.add_argument("--samples", type=int, metavar="N", help="simulation output nodes (default 1001)")
    p.add_argument("--out", metavar="DIR", help="the sweep's folder (default out/sweeps/<name>); a re-run into it resumes")
    p.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask cluster (tcp://host:8786); default: a LocalCluster")
    p.add_argument("--workers", type=int, metavar="N", help="LocalCluster worker processes (default: the cores), one thread each")
    p.add_argument("--memory-limit", metavar="SIZE", help="per worker and per point, e.g. 4GB (default: the memory / workers)")
    p.add_argument("--python", metavar="PATH", help="the interpreter that runs each point on the workers (default: the worker's own)")
    p.add_argument("--retry-failed", action="store_true", help="also re-run points that did not converge, were not verified or were bad input")
    p.add_argument("--dry-run", action="store_true", help="list the points (and which are finished) without running")
    p.add_argument("--show", action="store_true", help="print the sweep as a TOML sweep file")
    p.add_argument("--list", action="store_true", help="the named sweeps")
    p.add_argument("--no-plot", action="store_true", help="write no PNG")
    p.add_argument("--benchmark", type=int, nargs="?", const=100, metavar="N",
                   help="N cheap points on the LocalCluster against one after another; writes OUT/sweep-bench.json (OUT default results)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    p.set_defaults(func=cmd_sweep)
    return p


def cmd_sweep(args) -> int:
    """``gbr sweep``: exit 0 every point done, 3 some point failed, 2 bad input (raised as BadInput / ProblemFileError)."""
    from .. import sweeps as named

    if getattr(args, "list", False):
        rows = named.entries()
        width = max(len(r["name"]) for r in rows)
        for r in rows:
            parts = f" [parts: {', '.join(r['parts'])}]" if r["parts"] else ""
            print(f"{r['name']:<{width + 2}}{r['description']}{parts}")
        return 0
    if getattr(args, "benchmark", None) is not None:
        _require_dask()
        benchmark_sweep(args.benchmark, args.out or "results", args.workers, args.quiet)
        return 0
    if not args.sweep:
        raise BadInput("give a sweep file, a named sweep (`gbr sweep --list`), or a problem with --vary KEY=V1,V2,...")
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
                print(f"{(part.name + ' ') if part.name else ''}{p.index + 1:>5}  {p.key or '-':<16}  {status:<14} {_describe(p.values)}")
            valid = sum(1 for p in part.points if p.key)
            print(f"{sweep.name}{'/' + part.name if part.name else ''}: {len(part.points)} points, {valid} valid, {n_final} finished -> {folder}")
        return 0
    if any(not _read_ok(_part_dir(out, part), p) for part in sweep.parts for p in part.points if p.key):
        _require_dask()
    result = run_sweep(sweep, out, scheduler=args.scheduler, workers=args.workers, memory_limit=args.memory_limit, python=args.python,
                       blas=getattr(args, "blas", None) if getattr(args, "blas", None) == "casadi" else None,
                       retry_failed=args.retry_failed, quiet=args.quiet, plots=not args.no_plot)
    return result["exit"]


def _read_ok(folder, point) -> bool:
    rec = _read_record(folder / "points" / point.key)
    return rec is not None and rec.get("key") == point.digest and rec.get("status") in FINAL


def main(argv=None) -> int:
    """``python -m problems.app.sweep [ARGS]``: ``gbr sweep`` on its own (the same exit codes); one point runs in
    :mod:`problems.app.sweep_point`."""
    import traceback

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = configure_parser(argparse.ArgumentParser(prog="gbr sweep", description="grids of solves or simulations on Dask"))
    parser.add_argument("--blas", choices=("numpy", "casadi"), default="numpy", help="the BLAS of the points' solves")
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ProblemFileError, BadInput) as exc:
        if args.debug:
            traceback.print_exc()
        print(f"gbr: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("gbr: interrupted; the points that finished are kept (a re-run resumes)", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
