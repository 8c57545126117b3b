"""Sweep files: grids of runs of one problem, the format beside the problem file's (:mod:`problems.tomlfile`).

A sweep is a base problem (a named problem or a problem file), a set of *axes* over problem-file
keys, and what to keep.  Every point of the grid is the base problem's document with the axes'
keys set, validated as a problem file is (:func:`problems.tomlfile.from_dict`) before anything
runs; :mod:`problems.app.sweep` runs the points (``gbr sweep``).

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

A point's key (its folder's name) is the first 16 hex digits of :func:`point_key`: the sha256 of
the canonical JSON of the point's validated document (every key, defaults included; not
``name``, ``description``, ``figure``, which change no result) with the command (and
``samples`` for runs that simulate).  Anything wrong raises :class:`SweepError`, one line naming
the key or the point and the fix.
"""

from __future__ import annotations

import copy
import difflib
import hashlib
import itertools
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from . import checks
from .checks import Invalid, ProblemFileError
from .toml_literals import key_text, value_text

__all__ = ["Sweep", "Part", "Point", "SweepError", "load_sweep", "parse_sweep", "dumps_sweep", "expand", "point_key", "axis_values",
           "parse_vary", "parse_set", "describe", "tidy", "COMMANDS", "COMBINES", "KEEPS", "INVALIDS", "PART_KEYS", "DEFAULTS", "MAX_POINTS"]

COMMANDS, COMBINES, KEEPS, INVALIDS = ("solve", "simulate"), ("product", "zip"), ("summary", "folders"), ("error", "skip")
TOP_KEYS = ("name", "description", "parts")
PART_KEYS = ("base", "command", "combine", "keep", "wall_limit", "invalid", "samples", "radius_threshold", "set", "axes", "map")
DEFAULTS = {"combine": "product", "keep": "summary", "wall_limit": 600.0, "invalid": "error", "samples": 1001, "radius_threshold": 0.3}
SPEC_KEYS = ("range", "linspace", "geomspace", "seeds")
# Keys of the document that change no result: left out of the point's hash.
META_KEYS = ("name", "description", "figure")
MAX_POINTS = 100_000
# What a point holds beside its problem file's text (its values, key, record, the table's row), in bytes.
POINT_BYTES = 4_000


class SweepError(ProblemFileError):
    """A sweep (a file, a named sweep, ``--vary`` / ``--set``, or one of its points) is not valid: one line naming the key and the fix."""


@dataclass
class Point:
    """One point of a part: its axis values, and either its key and problem file (``toml``) or why it is invalid."""

    index: int
    values: dict
    key: str | None = None      # 16 hex digits (the folder name); None when invalid
    digest: str | None = None   # the whole sha256
    toml: str | None = None
    error: str | None = None
    simulates: bool = False     # the run simulates (gbr simulate, or a problem that is a schedule): --samples applies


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


def _fail(source, message, key=None):
    return SweepError(message, key, source)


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
    try:
        return _axis_values(key, spec, source)
    except Invalid as exc:
        raise _fail(source, exc.message, exc.key) from None


def _axis_values(key, spec, source):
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
    path = f"axes.{key_text(key)}"  # the axis's key as the file writes it: axes."agents.evaders.seed".seeds
    if kind == "seeds":
        n = checks.integer(arg, f"{path}.seeds", 1)
        first = checks.integer(spec.get("first", 0), f"{path}.first", 0)
        _cap(n, source, f"{where}seeds = {n}")
        return list(range(first, first + n))
    if not isinstance(arg, list) or not all(isinstance(a, (int, float)) and not isinstance(a, bool) and math.isfinite(a) for a in arg):
        raise _fail(source, f"{where}{kind} = {arg!r}: expected a list of finite numbers")
    if kind == "range":
        return _range(arg, source, where)
    if len(arg) != 3 or not isinstance(arg[2], int) or isinstance(arg[2], bool) or arg[2] < 1:
        raise _fail(source, f"{where}{kind} = {arg!r}: expected [start, stop, n] with an integer n >= 1")
    a, b, n = float(arg[0]), float(arg[1]), arg[2]
    _cap(n, source, f"{where}{kind} = {arg!r}")
    if kind == "geomspace" and (a <= 0 or b <= 0):
        raise _fail(source, f"{where}geomspace = {arg!r}: start and stop must be > 0")
    if n == 1:
        return [a]
    if kind == "linspace":
        return [tidy(a + (b - a) * k / (n - 1)) for k in range(n)]
    return [tidy(a * (b / a) ** (k / (n - 1))) for k in range(n)]


def tidy(x: float) -> float:
    """Round off the last bits of grid values (0.30000000000000004 -> 0.3), so files and keys read as written."""
    r = float(f"{x:.12g}")
    return r if abs(r - x) <= 1e-12 * max(1.0, abs(x)) else x


def _cap(n: int, source, what: str) -> None:
    """Refuse an axis of more than :data:`MAX_POINTS` values, counted before a single one is made."""
    if n > MAX_POINTS:
        raise _fail(source, f"{what} has {n:,} values, more than the {MAX_POINTS:,} a sweep may have; give a coarser step or fewer values")


def _range(arg, source="<sweep>", where=""):
    if not 1 <= len(arg) <= 3:
        raise _fail(source, f"{where}range = {arg!r}: expected [stop], [start, stop] or [start, stop, step]")
    start, stop, step = (0, arg[0], 1) if len(arg) == 1 else (arg[0], arg[1], 1) if len(arg) == 2 else tuple(arg)
    if step == 0:
        raise _fail(source, f"{where}range = {arg!r}: the step must not be 0")
    if all(isinstance(v, int) for v in (start, stop, step)):
        ints = range(start, stop, step)
        n = len(ints)  # counted, not made: a range of 10**18 values costs nothing until listed
    else:
        ratio = (stop - start) / step
        if not math.isfinite(ratio):
            raise _fail(source, f"{where}range = {arg!r}: start, stop and step give no finite number of values")
        n = max(math.ceil(ratio - 1e-9), 0)
    if n == 0:
        raise _fail(source, f"{where}range = {arg!r} is empty")
    _cap(n, source, f"{where}range = {arg!r}")
    return list(ints) if all(isinstance(v, int) for v in (start, stop, step)) else [tidy(start + k * step) for k in range(n)]


def parse_sweep(doc: dict, source: str = "<dict>", base_dir=None) -> Sweep:
    """Validate a sweep document (what ``tomllib`` returns from a sweep file) into a :class:`Sweep` (points not yet expanded)."""
    try:
        return _parse_sweep(doc, source, base_dir)
    except Invalid as exc:
        raise _fail(source, exc.message, exc.key) from None


def _parse_sweep(doc, source, base_dir):
    if not isinstance(doc, dict):
        raise _fail(source, "a sweep must be a table")
    checks.known_keys(doc, "", TOP_KEYS + PART_KEYS)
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


def _base_problem(base: str, base_dir):
    """The base problem of a part: a problem file (relative to the sweep file, else to the working folder) or a named problem."""
    from . import catalog
    from .tomlfile import load

    for path in ([Path(base_dir) / base] if base_dir is not None and not Path(base).is_absolute() else []) + [Path(base)]:
        if path.is_file():
            return load(path.resolve())
    if not base.endswith(".toml") and base in catalog.aliases() + catalog.names():
        return catalog.get(base)  # a named problem, whatever folder of that name the working folder holds
    if Path(base).is_dir():
        raise ProblemFileError(f"{base} is a folder, not a problem file; give the path of a .toml file or a name from `gbr list`")
    if base.endswith(".toml"):
        raise ProblemFileError(f"no such problem file {base!r}; give a path to a .toml file or a name from `gbr list`")
    return catalog.get(base)


def _parse_part(pname: str, d: dict, source, base_dir) -> Part:
    where = f"parts.{pname}." if pname else ""
    checks.known_keys(d, f"parts.{pname}" if pname else "", PART_KEYS)
    if "base" not in d:
        raise _fail(source, f"{where}base: required (a named problem, or a problem file relative to the sweep file)")
    base = d["base"]
    if not isinstance(base, str) or not base:
        raise _fail(source, f"{where}base = {base!r}: expected a named problem or a path")
    try:
        spec = _base_problem(base, base_dir)
    except ProblemFileError as exc:
        raise _fail(source, f"{where}base = {base!r}: {exc}") from None
    default_command = "solve" if spec.tables["objective"] is not None else "simulate"
    command = checks.choice(d.get("command", default_command), f"{where}command", COMMANDS)
    if command == "simulate" and spec.tables["schedule"] is None:
        raise _fail(source, f'{where}command = "simulate": the base {base!r} has no [schedule] to simulate; use command = "solve"')
    combine = checks.choice(d.get("combine", DEFAULTS["combine"]), f"{where}combine", COMBINES)
    keep = checks.choice(d.get("keep", DEFAULTS["keep"]), f"{where}keep", KEEPS)
    invalid = checks.choice(d.get("invalid", DEFAULTS["invalid"]), f"{where}invalid", INVALIDS)
    wall = checks.positive(d.get("wall_limit", DEFAULTS["wall_limit"]), f"{where}wall_limit", " (seconds per point)")
    samples = checks.integer(d.get("samples", DEFAULTS["samples"]), f"{where}samples", 2)
    radius = checks.positive(d.get("radius_threshold", DEFAULTS["radius_threshold"]), f"{where}radius_threshold", " (a herd radius)")
    sets = d.get("set", {}) or {}
    if not isinstance(sets, dict):
        raise _fail(source, f"{where}set: expected a table of KEY = value")
    sets = _flatten(sets)
    raw_axes = d.get("axes", {}) or {}
    if not isinstance(raw_axes, dict):
        raise _fail(source, f"{where}axes: expected a table of KEY = values")
    axes = {k: _axis_values(k, v, source) for k, v in _flatten(raw_axes, stop=_is_spec).items()}
    for k in axes:
        if k in sets:
            raise _fail(source, f"{where}{k} is both in [set] and in [axes]; keep one")
    mp = d.get("map")
    if mp is not None:
        if not isinstance(mp, dict) or set(mp) - {"at", "colour"}:
            raise _fail(source, f'{where}map: expected {{ at = "target"|"final", colour = COLUMN }}')
        mp = {"at": checks.choice(mp.get("at", "final"), f"{where}map.at", ("target", "final")), "colour": str(mp.get("colour", "final_time"))}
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
        raise SweepError(f"{what}: {key!r} is not a dotted key (a.b.c)")
    node = doc
    for depth, p in enumerate(parts):
        last = depth == len(parts) - 1
        if isinstance(node, list):
            if not re.fullmatch(r"\d+", p) or int(p) >= len(node):
                raise SweepError(f"{what}: {'.'.join(parts[:depth]) or 'the document'} is a list of {len(node)} in the base problem; "
                                 f"{p!r} is not an index of it (0..{len(node) - 1})")
            p = int(p)
        elif not isinstance(node, dict):
            raise SweepError(f"{what}: {'.'.join(parts[:depth])} is a value in the base problem, not a table")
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


def describe(values: dict) -> str:
    """A point's axis values in one line: ``key = value, ...``."""
    return ", ".join(f"{k} = {json.dumps(v)}" for k, v in values.items()) or "no axes"


def _combos(part: Part):
    keys = list(part.axes)
    lists = [part.axes[k] for k in keys]
    if part.combine == "zip":
        lengths = {len(v) for v in lists}
        if len(lengths) > 1:
            raise SweepError(f"{'parts.' + part.name + ': ' if part.name else ''}combine = \"zip\" needs axes of equal lengths, got "
                             + ", ".join(f"{k}: {len(v)}" for k, v in zip(keys, lists)))
        combos = list(zip(*lists))
    else:
        n = math.prod(len(v) for v in lists)
        if n > MAX_POINTS:
            raise SweepError(f"the product of the axes has {n} points; at most {MAX_POINTS}")
        combos = list(itertools.product(*lists))
    return [dict(zip(keys, c)) for c in combos]


def expand(part: Part) -> list:
    """The part's points, each validated as a problem file (:func:`problems.tomlfile.from_dict`); fills ``part.points``.

    Raises :class:`SweepError` naming the point and the axis for a value the checks refuse
    (unless ``invalid = "skip"``: the point is kept, with its ``error``).
    """
    from .tomlfile import dumps, from_dict

    from ocp.resources import check_points

    label = f"parts.{part.name}: " if part.name else ""
    combos = _combos(part)
    # Each point holds a copy of the base document while it is checked, its problem file and its record: refused before
    # the first is made when they would not fit in memory.
    check_points(len(combos), POINT_BYTES + 4 * len(json.dumps(part.base_doc, default=str)))
    points = []
    for i, values in enumerate(combos):
        doc = copy.deepcopy(part.base_doc)
        where = f"{label}point {i + 1} of {len(combos)} ({describe(values)})"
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
            raise SweepError(f"{where}: {exc.detail}", exc.key) from None
        kind_simulates = part.command == "simulate" or spec.kind in ("simulation", "feedback", "waypoints")
        digest = point_key(spec.to_dict(), part.command, part.samples if kind_simulates else None)
        points.append(Point(i, values, digest[:16], digest, dumps(spec), simulates=kind_simulates))
    if not any(p.key for p in points):
        raise SweepError(f"{label}every point is invalid; the first: {points[0].error if points else 'no points'}")
    part.points = points
    return points


# --------------------------------------------------------------------------- the command line's axes and loading


def _parse_value(text: str):
    """One command-line value: a TOML value (1, 1.5, "a", true, [1, 2]) or, failing that, the bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text.strip()


_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


def _assignment(text: str, option: str, form: str) -> tuple[str, str]:
    """``KEY=REST`` of a command-line option, both sides non-empty, or :class:`SweepError` naming the expected form."""
    key, sep, rhs = (part.strip() for part in text.partition("="))
    if not (sep and key and rhs):
        raise SweepError(f"{option} {text!r}: expected {form}")
    return key, rhs


def parse_vary(text: str):
    """``KEY=V1,V2,...`` or ``KEY=START:STOP[:STEP]`` (STOP excluded, as Python's range): ``(key, values)``."""
    key, rhs = _assignment(text, "--vary", "KEY=V1,V2,... or KEY=START:STOP[:STEP]")
    if re.fullmatch(rf"{_NUM}:{_NUM}(?::{_NUM})?", rhs):
        nums = [_parse_value(x) for x in rhs.split(":")]
        try:
            return key, _range(nums, "--vary", f"{key}: ")
        except ProblemFileError as exc:
            raise SweepError(f"--vary {text!r}: {exc.detail}") from None
    try:
        values = tomllib.loads(f"v = [{rhs}]")["v"]
    except tomllib.TOMLDecodeError:
        values = [_parse_value(x) for x in rhs.split(",") if x.strip()]
    if not values:
        raise SweepError(f"--vary {text!r}: no values")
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
    from . import sweeps as named

    base_dir, source = None, f"<named sweep {ref}>"
    path = Path(ref)
    if named.has(ref) and not path.is_file():
        doc = named.get(ref)
    elif ref.endswith(".toml") or path.is_file():
        if not path.is_file():
            raise SweepError("no such sweep or problem file", None, ref)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise SweepError(f"not valid TOML: {exc}", None, ref) from None
        if _is_sweep_document(data):
            doc, base_dir, source = data, path.parent, str(path)
            doc.setdefault("name", path.stem)
        else:
            doc, source = {"name": f"{path.stem}-sweep", "base": str(path.resolve())}, "--vary"
    else:
        from . import catalog

        try:
            catalog.get(ref)
        except ProblemFileError as exc:
            close = difflib.get_close_matches(ref.lower(), named.names(), n=2, cutoff=0.5)
            hint = f" (a named sweep? did you mean {', '.join(close)}?)" if close else "; `gbr sweep --list` shows the named sweeps"
            raise SweepError(f"{ref!r} is neither a named sweep, a sweep file, nor a problem: {exc}{hint}") from None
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
            raise SweepError(f"--vary/--set: {ref} has parts ({', '.join(doc['parts'])}); edit a copy of it (`gbr sweep --show {ref}`)")
        axes = _flatten(doc.get("axes") or {}, stop=_is_spec) if isinstance(doc.get("axes"), dict) else doc.get("axes", {})
        given = set()
        for text in vary:
            key, values = parse_vary(text)
            if key in given:
                raise SweepError(f"--vary {key}=... is given twice; give each key once, with all its values (--vary {key}=V1,V2,...)")
            given.add(key)
            axes[key] = values
        doc["axes"] = axes
        setd = _flatten(doc.get("set") or {}) if isinstance(doc.get("set"), dict) else doc.get("set", {})
        set_given = set()
        for text in sets:
            key, value = parse_set(text)
            if key in set_given:
                raise SweepError(f"--set {key}=... is given twice; give each key once")
            if key in given:
                raise SweepError(f"{key} is both in --set and in --vary; keep one")
            set_given.add(key)
            setd[key] = value
        doc["set"] = setd
        if quick:
            names = [re.sub(r"[^A-Za-z0-9_.-]", "", k.split(".")[-1] if not k.split(".")[-1].isdigit() else ".".join(k.split(".")[-2:]))
                     for k in axes]
            doc["name"] = "-".join([doc["name"].removesuffix("-sweep")] + names)[:80]
    if quick and not doc.get("axes"):
        raise SweepError(f"{ref} is a problem, not a sweep: give axes with --vary KEY=V1,V2,... (or a sweep file, or a named sweep: `gbr sweep --list`)")
    return parse_sweep(doc, source, base_dir)


def dumps_sweep(sweep_or_doc) -> str:
    """TOML text of a sweep document (``gbr sweep --show``)."""
    doc = (sweep_or_doc.raw or sweep_or_doc.definition()) if isinstance(sweep_or_doc, Sweep) else sweep_or_doc

    def value(v):
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{key_text(k)} = {value(x)}" for k, x in v.items()) + " }"
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return value_text(v)

    def table(prefix, d, lines):
        subs = [(k, v) for k, v in d.items() if isinstance(v, dict) and k in ("set", "axes", "map", "parts")]
        for k, v in d.items():
            if not (isinstance(v, dict) and k in ("set", "axes", "map", "parts")):
                lines.append(f"{key_text(k)} = {value(v)}")
        for k, v in subs:
            if k == "parts":
                for pname, pdoc in v.items():
                    lines.append("")
                    lines.append(f"[parts.{key_text(pname)}]")
                    table(f"parts.{key_text(pname)}.", pdoc, lines)
                continue
            lines.append("")
            lines.append(f"[{prefix}{k}]")
            for kk, vv in v.items():
                lines.append(f"{key_text(kk)} = {value(vv)}")

    lines: list = []
    table("", doc, lines)
    return "\n".join(lines) + "\n"
