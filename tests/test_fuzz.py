"""Mutated problem files never crash gbr: every outcome is an exit status of docs/outputs.md with one line.

Hypothesis mutates valid files (types, signs, sizes, missing and extra keys, nesting) and runs
``gbr solve`` on each, small (a few intervals, a few iterations) so that a run takes a second.
"""

from __future__ import annotations

import copy

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from problems import catalog
from problems.app.cli import run_here
from problems.tomlfile import dumps

BASES = {alias: catalog.get(alias).to_dict() for alias in ("fig7", "fig3", "fig13", "fig10b")}


def _paths(doc, prefix=()):
    """Every (path, value) of a document: tables, keys, list entries."""
    for key, value in doc.items() if isinstance(doc, dict) else enumerate(doc):
        yield prefix + (key,), value
        if isinstance(value, (dict, list)):
            yield from _paths(value, prefix + (key,))


def _set(doc, path, value):
    node = doc
    for key in path[:-1]:
        node = node[key]
    if value is _DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value


_DELETE = object()
VALUES = st.one_of(st.integers(-10**6, 10**6), st.floats(allow_nan=False, allow_infinity=False, width=32), st.booleans(),
                   st.text(max_size=8), st.lists(st.floats(-10, 10, width=32), max_size=4), st.just({}), st.just([]))


@st.composite
def mutated(draw):
    alias = draw(st.sampled_from(sorted(BASES)))
    doc = copy.deepcopy(BASES[alias])
    for _ in range(draw(st.integers(1, 3))):
        paths = list(_paths(doc))
        path, value = draw(st.sampled_from(paths))
        how = draw(st.sampled_from(["type", "sign", "size", "delete", "extra", "nest"]))
        if how == "type":
            new = draw(VALUES)
        elif how == "sign" and isinstance(value, (int, float)) and not isinstance(value, bool):
            new = -value
        elif how == "size" and isinstance(value, (int, float)) and not isinstance(value, bool):
            new = value * draw(st.sampled_from([0, 1e-9, 1e3, 1e9]))
        elif how == "size" and isinstance(value, list):
            new = value * draw(st.integers(0, 3))
        elif how == "delete" and path[0] != "name" and isinstance(path[-1], str):
            new = _DELETE
        elif how == "extra" and isinstance(value, dict):
            path, new = path + (draw(st.sampled_from(["bogus", "kind", "tol", "seed", "options"])),), draw(VALUES)
        else:
            new = [value] if draw(st.booleans()) else {"x": value}
        try:
            _set(doc, path, new)
        except (KeyError, IndexError, TypeError):
            pass
    return doc


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(doc=mutated())
def test_a_mutated_problem_file_gets_an_exit_status_and_one_line(doc, tmp_path, capsys):
    path = tmp_path / "p.toml"
    try:
        path.write_text(dumps(doc))  # dumps writes any plain document, valid or not, as a user might
    except (TypeError, ValueError):
        return  # a value TOML cannot hold: no file could say it
    code = run_here(["solve", str(path), "--out", str(tmp_path / "o"), "--no-plot", "--quiet", "--intervals", "6", "--max-iter", "5"])
    err = capsys.readouterr().err
    assert code in (0, 2, 3, 4), err
    assert "Traceback" not in err and "internal error" not in err, err
    if code == 2:
        lines = [line for line in err.strip().splitlines() if line.startswith("gbr: error:")]
        assert len(lines) == 1, err
        # the message names a key (dotted) or the option or file at fault
        assert any(mark in lines[0] for mark in (".", "--", "[")), lines[0]
