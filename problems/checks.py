"""The checkers of single values of a problem or sweep file: each returns the value checked, or raises :class:`Invalid`.

Every checker takes the value and its dotted ``key`` (``"objective.delta_time"``) and fails with
one line that names the key, quotes the value as the file writes it and says what to give
instead.  :mod:`problems.schema` checks the tables of a problem file with them,
:mod:`problems.sweepfile` the keys of a sweep file; :func:`problems.spec.validate` turns
:class:`Invalid` into :class:`ProblemFileError` with the file's name.
"""

from __future__ import annotations

import difflib
import math

from .toml_literals import value_text

__all__ = ["ProblemFileError", "Invalid", "fail", "show", "type_name", "is_number", "number", "nonnegative", "positive", "integer",
           "boolean", "string", "choice", "required", "known_keys", "array", "point", "points", "interval", "per_agent", "times", "rows", "release",
           "MAX_COORDINATE"]

# Coordinates beyond this overflow the kernels' powers of distances (1/r^4 of 1e300 is 0, r^2 is inf).
MAX_COORDINATE = 1e6


class ProblemFileError(ValueError):
    """A problem file (or dict) is not valid; the message names the key and the fix.

    Attributes
    ----------
    key : str or None
        The offending key, dotted (``"objective.delta_time"``).
    source : str or None
        The file (or ``"<string>"``) it came from.
    """

    def __init__(self, message: str, key: str | None = None, source: str | None = None):
        message = " ".join(str(message).split("\n"))
        self.key, self.source, self.detail = key, source, message
        super().__init__(message if not source else f"{source}: {message}")


class Invalid(Exception):
    """A value the checks refuse: its dotted ``key`` and the one-line ``message`` (without the file's name)."""

    def __init__(self, key, message):
        super().__init__(message)
        self.key, self.message = key, message


def fail(key, text, value=None, quote=True):
    """Raise :class:`Invalid`: ``"key = value text"`` (the value quoted as TOML), or ``"key text"`` with ``quote=False``."""
    raise Invalid(key, f"{key} = {show(value)} {text}" if quote else f"{key} {text}")


def show(value) -> str:
    """A value for a message: as a TOML file writes it, cut to 60 characters."""
    try:
        text = value_text(value)
    except Exception:  # noqa: BLE001 - only for messages
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def type_name(value) -> str:
    """What a value is, in the words of a message: "a number", "an array", "a table", ..."""
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, (int, float)):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "a table"
    return f"a {type(value).__name__}"


def is_number(v) -> bool:
    """An int or a float, not a boolean."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def number(v, key) -> float:
    """A finite number, as a float."""
    if not is_number(v):
        fail(key, f"is {type_name(v)}; give a number", v)
    try:
        x = float(v)
    except OverflowError:
        fail(key, "is too large; give a finite number", v)
    if not math.isfinite(x):
        fail(key, "is not finite; give a finite number", v)
    return x


def nonnegative(v, key, what="") -> float:
    """A finite number >= 0; ``what`` ends the message (" (a weight of the cost)")."""
    x = number(v, key)
    if x < 0:
        fail(key, f"is negative; give a number >= 0{what}", v)
    return x


def positive(v, key, what="") -> float:
    """A finite number > 0."""
    x = number(v, key)
    if x <= 0:
        fail(key, f"must be > 0{what}", v)
    return x


def integer(v, key, lo=None, hi=None) -> int:
    """An integer (not a boolean, not 2.0) within ``[lo, hi]`` where given."""
    if isinstance(v, bool) or not isinstance(v, int):
        fail(key, f"is {type_name(v)}; give an integer", v)
    if lo is not None and v < lo:
        fail(key, f"must be an integer >= {lo}" + ("" if hi is None else f" and <= {hi}"), v)
    if hi is not None and v > hi:
        fail(key, f"must be an integer <= {hi}" + ("" if lo is None else f" and >= {lo}"), v)
    return int(v)


def boolean(v, key) -> bool:
    """true or false."""
    if not isinstance(v, bool):
        fail(key, f"is {type_name(v)}; give true or false", v)
    return v


def string(v, key, empty=False) -> str:
    """A string of valid text, not blank unless ``empty``."""
    if not isinstance(v, str):
        fail(key, f"is {type_name(v)}; give a string", v)
    try:
        v.encode("utf-8")
    except UnicodeEncodeError:
        fail(key, "is not valid text (lone surrogate); give plain text", None, quote=False)
    if not empty and not v.strip():
        fail(key, "is empty; give a non-empty string", v)
    return v


def choice(v, key, choices, aliases=None) -> str:
    """One of ``choices`` (or an alias of one, returned as the choice); a typo gets "did you mean"."""
    if not isinstance(v, str):
        fail(key, f"is {type_name(v)}; give one of " + ", ".join(f'"{c}"' for c in choices), v)
    aliases = aliases or {}
    if v in aliases:
        return aliases[v]
    if v in choices:
        return v
    close = difflib.get_close_matches(v, list(choices) + list(aliases), n=1, cutoff=0.5)
    hint = f'did you mean "{aliases.get(close[0], close[0])}"? ' if close else ""
    fail(key, f"is unknown; {hint}use one of " + ", ".join(f'"{c}"' for c in choices), v)


def array(v, key, what) -> list:
    """A list; ``what`` says what it should hold."""
    if not isinstance(v, list):
        fail(key, f"is {type_name(v)}; give {what}", v)
    return v


def point(v, key) -> list[float]:
    """A pair ``[x, y]`` of finite coordinates within +-:data:`MAX_COORDINATE`."""
    if not isinstance(v, list) or len(v) != 2:
        fail(key, "is not a point; give a pair [x, y]", v)
    out = [number(v[0], f"{key}[0]"), number(v[1], f"{key}[1]")]
    if max(abs(c) for c in out) > MAX_COORDINATE:
        fail(key, f"is too far out; give coordinates within +-{MAX_COORDINATE:g} (the model's kernels overflow beyond)", v)
    return out


def points(v, key, what, count=None) -> list[list[float]]:
    """A non-empty array of points (``count`` of them where given); a bare pair is refused with the fix."""
    array(v, key, f"an array of [x, y] pairs ({what})")
    if not v:
        fail(key, f"is empty; give at least one [x, y] ({what})", v)
    if len(v) == 2 and all(is_number(x) for x in v):
        fail(key, f"is a single pair; write an array of pairs: [{show(v)}]", v)
    pts = [point(p, f"{key}[{i}]") for i, p in enumerate(v)]
    if count is not None and len(pts) != count:
        fail(key, f"has {len(pts)} pairs; give {count} ({what})", v)
    return pts


def interval(v, key, strict=False, what="[lower, upper]") -> list[float]:
    """``[lower, upper]`` with lower <= upper (lower < upper when ``strict``)."""
    if not isinstance(v, list) or len(v) != 2:
        fail(key, f"is not an interval; give {what}", v)
    lo, hi = number(v[0], f"{key}[0]"), number(v[1], f"{key}[1]")
    if lo > hi:
        fail(key, f"is inverted; give {what} with lower <= upper", v)
    if strict and lo == hi:
        fail(key, f"is empty; give {what} with lower < upper", v)
    return [lo, hi]


def per_agent(v, key, count, what, check=number):
    """One number, or a list of ``count`` numbers (one per driver/evader), each checked by ``check``."""
    if isinstance(v, list):
        if len(v) != count:
            fail(key, f"has {len(v)} values; give one number or {count} (one per {what})", v)
        return [check(x, f"{key}[{i}]") for i, x in enumerate(v)]
    return check(v, key)


def times(v, key) -> list[float]:
    """``[0, t1, ..., tK]``: strictly increasing, from 0."""
    array(v, key, "an array [0, t1, ..., tK] of increasing times")
    if len(v) < 2:
        fail(key, "needs at least two values [0, t1]", v)
    t = [number(x, f"{key}[{i}]") for i, x in enumerate(v)]
    if t[0] != 0:
        fail(key, "must start at 0", v)
    for i in range(1, len(t)):
        if t[i] <= t[i - 1]:
            fail(key, f"must be strictly increasing ({key}[{i}] = {t[i]!r} is not after {t[i - 1]!r})", v)
    return t


def rows(v, key, n_drivers, k):
    """``[K values]`` (all drivers alike) or ``[[K values] per driver]``."""
    array(v, key, f"[[{k} values] per driver]")
    if v and all(isinstance(r, list) for r in v):
        if len(v) != n_drivers:
            fail(key, f"has {len(v)} rows; give one row of {k} values per driver ({n_drivers})", v)
        out = []
        for j, r in enumerate(v):
            if len(r) != k:
                fail(f"{key}[{j}]", f"has {len(r)} values; give {k} (one per interval of times)", r)
            out.append([number(x, f"{key}[{j}][{i}]") for i, x in enumerate(r)])
        return out
    if len(v) != k:
        fail(key, f"has {len(v)} values; give {k} (one per interval of times), or one row of {k} per driver", v)
    return [number(x, f"{key}[{i}]") for i, x in enumerate(v)]


def release(v, key) -> list[float]:
    """``[upper, lower]`` thresholds on the herd radius, 0 < lower < upper."""
    if not isinstance(v, list) or len(v) != 2:
        fail(key, "is not a pair; give [upper, lower] thresholds on the herd radius", v)
    upper, lower = number(v[0], f"{key}[0]"), number(v[1], f"{key}[1]")
    if not 0 < lower < upper:
        fail(key, "must be [upper, lower] with 0 < lower < upper (release above upper, resume below lower)", v)
    return [upper, lower]


def required(table, key, path, fix):
    """``table[key]``, or an Invalid naming ``path.key`` and the ``fix`` when it is missing."""
    if key not in table:
        raise Invalid(f"{path}.{key}", f"{path}.{key} is missing; {fix}")
    return table[key]


def known_keys(table: dict, path: str, allowed, kind=None, by_kind=None, hints=None):
    """Every key of ``table`` (at the dotted ``path``; "" for the top level) is one of ``allowed``.

    An unknown key gets its ``hints`` entry (full key -> where it belongs), the kinds it belongs to
    (``by_kind``: kind -> keys, ``kind`` the table's), a "did you mean", or the keys allowed.
    """
    for k in table:
        if not isinstance(k, str):
            raise Invalid(path, f"{path or 'the file'} has a non-string key {k!r}")
        if k in allowed:
            continue
        full = f"{path}.{k}" if path else k
        if full in (hints or {}):
            raise Invalid(full, f"unknown key {full}: {hints[full]}")
        if by_kind:
            owners = [kd for kd, keys in by_kind.items() if k in keys]
            if owners:
                kinds = " or ".join(f'"{o}"' for o in owners)
                raise Invalid(full, f'{full} is not a key of {path}.kind = "{kind}"; it belongs to kind {kinds} (remove it or change {path}.kind)')
        close = difflib.get_close_matches(k, list(allowed), n=1, cutoff=0.6)
        where = f"{path}." if path else ""
        if close:
            raise Invalid(full, f"unknown key {full}; did you mean {where}{close[0]}?")
        raise Invalid(full, f"unknown key {full}; {'[' + path + ']' if path else 'the top level'} accepts " + ", ".join(allowed))
