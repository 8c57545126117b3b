"""Problem files as TOML text: :func:`parse`, :func:`load` and :func:`from_dict` read one, :func:`dumps` writes one.

Reading is the standard library's ``tomllib`` followed by :func:`problems.spec.validate`
(the README's "Problem files" section is the reference of the format); writing is
:mod:`problems.toml_literals`' keys and values in tables; ``parse(dumps(spec)) == spec``.
Anything wrong raises :class:`ProblemFileError`.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from .checks import ProblemFileError
from .spec import ProblemSpec, validate
from .toml_literals import key_text, value_text

__all__ = ["parse", "load", "from_dict", "dumps"]

# Tables written inline by dumps (the rest as [sections]).
_INLINE = {("agents", "evaders"), ("solver", "options")}


# --------------------------------------------------------------------------- reading


def from_dict(data, source: str = "<dict>", base_dir=None) -> ProblemSpec:
    """Validate a problem given as nested dicts (what ``tomllib`` returns): :func:`problems.spec.validate`."""
    return validate(data, source, base_dir)


def parse(text: str, source: str = "<string>", base_dir=None) -> ProblemSpec:
    """Parse and validate the TOML ``text`` of a problem file."""
    if not isinstance(text, str):
        raise ProblemFileError(f"expected the file's text as a string, got {type(text).__name__}", None, source)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProblemFileError(f"not valid TOML: {exc}", None, source) from None
    return from_dict(data, source, base_dir)


def load(path) -> ProblemSpec:
    """Read and validate the problem file at ``path`` (relative paths inside it start at its folder)."""
    p = Path(path)
    if p.is_dir():
        raise ProblemFileError("is a folder, not a problem file; give the path of a .toml file", None, str(p))
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise ProblemFileError("no such problem file", None, str(p)) from None
    except OSError as exc:
        raise ProblemFileError(f"cannot read the problem file ({exc.strerror or exc})", None, str(p)) from None
    try:
        text = raw.decode("utf-8-sig")  # a byte-order mark, as some editors write, is no error
    except UnicodeDecodeError as exc:
        raise ProblemFileError(f"not UTF-8 text (byte {exc.start}); save the file as UTF-8", None, str(p)) from None
    return parse(text, str(p), p.parent)


# --------------------------------------------------------------------------- writing


def _dump_table(path: list, table: dict, lines: list):
    lines += ["", "[" + ".".join(key_text(p) for p in path) + "]"]
    subs = []
    for k, v in table.items():
        if isinstance(v, dict) and tuple(path + [k]) not in _INLINE:
            subs.append((k, v))
        else:
            lines.append(f"{key_text(k)} = {value_text(v)}")
    for k, v in subs:
        _dump_table(path + [k], v, lines)


def dumps(spec) -> str:
    """TOML text of a :class:`ProblemSpec` (every key, defaults included), or of a plain dict.

    Tables are written as ``[sections]``; ``agents.evaders`` (a uniform herd) and
    ``solver.options`` as inline tables; floats by ``repr``.
    """
    data = spec.to_dict() if isinstance(spec, ProblemSpec) else spec
    if not isinstance(data, dict):
        raise TypeError("dumps takes a ProblemSpec or a dict")
    lines = [f"{key_text(k)} = {value_text(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            _dump_table([k], v, lines)
    return "\n".join(lines).lstrip("\n") + "\n"
