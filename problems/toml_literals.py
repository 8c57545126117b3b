"""TOML literals: a key or a value as a TOML file writes it.

One rendering for :func:`problems.tomlfile.dumps`, the sweep files' writer and the checkers'
messages, which quote a value as the user would write it in the file.  Apart from
:mod:`problems.tomlfile` because the checkers need it and the reader needs the checkers.
"""

from __future__ import annotations

import re

import numpy as np

__all__ = ["key_text", "value_text", "string_text"]

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")
_ESCAPES = {'"': '\\"', "\\": "\\\\", "\n": "\\n", "\t": "\\t", "\r": "\\r", "\b": "\\b", "\f": "\\f"}


def string_text(s: str) -> str:
    """A basic (double-quoted) TOML string; a lone surrogate, which TOML cannot hold, raises ValueError."""
    out = []
    for ch in s:
        if ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        elif 0xD800 <= ord(ch) <= 0xDFFF:
            raise ValueError("a lone surrogate cannot be written to TOML")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def key_text(k) -> str:
    """A key: bare when it may be, else quoted."""
    k = str(k)
    return k if _BARE_KEY.fullmatch(k) else string_text(k)


def value_text(v) -> str:
    """A value: booleans, integers, floats (by ``repr``), strings, arrays and inline tables; TypeError for anything else."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)  # 'nan', 'inf', '-inf', '1e-08' are TOML floats too
    if isinstance(v, np.generic):
        return value_text(v.item())
    if isinstance(v, str):
        return string_text(v)
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(value_text(x) for x in list(v)) + "]"
    if isinstance(v, dict):
        if not v:
            return "{}"
        return "{ " + ", ".join(f"{key_text(k)} = {value_text(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")
