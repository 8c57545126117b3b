"""[method] continuation: a problem file's grid continuation (ocp.solve's ``continuation``), as the corridor uses it."""

import json

import pytest

import ocp

from problems import ProblemFileError, catalog, dumps, from_dict, load
from problems.app.cli import run_here


def _fig7(**method):
    d = catalog.get("fig7").to_dict()
    d["method"] = d["method"] | method
    return d


def test_a_solve_with_a_continuation_starts_from_the_coarser_grid(tmp_path):
    """gbr solve of a file with continuation = 2 on K = 40: a solve on K = 20 first, recorded as the warm start, and the
    solve on K = 40 from it ends in the optimum of one solve on K = 40 (J to 1e-6), verified."""
    spec = from_dict(_fig7(intervals=40, continuation=2))
    assert spec.continuation() == 2 and from_dict(_fig7()).continuation() is None
    path = tmp_path / "fig7-c.toml"
    path.write_text(dumps(spec))
    assert load(path).continuation() == 2  # the key survives gbr show's round trip
    out = tmp_path / "o"
    assert run_here(["solve", str(path), "--quiet", "--no-plot", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["verified"] and summary["method"]["intervals"] == 40
    steps = summary["warm_start"]["from"]
    assert summary["warm_start"]["kind"] == "continuation" and [s["intervals"] for s in steps] == [20] and steps[0]["status"] == "Solve_Succeeded"
    assert summary["seconds"]["continuation"] > 0
    plain = from_dict(_fig7(intervals=40))
    once = ocp.solve(plain.problem(), plain.method(), plain.warm_start(), plain.solver())
    assert once.verified and summary["cost"]["total"] == pytest.approx(once.cost["total"], rel=1e-6)


@pytest.mark.parametrize("value, words", [(0, ">= 1"), (1.5, "integer"), ("2", "integer")])
def test_a_bad_continuation_is_refused_on_its_key(value, words):
    with pytest.raises(ProblemFileError) as exc:
        from_dict(_fig7(continuation=value))
    assert exc.value.key == "method.continuation" and words in str(exc.value), str(exc.value)


def test_a_continuation_is_refused_where_no_grid_is_refined(tmp_path, capsys):
    """A waypoints problem's solve starts from its off-bang-off chain, and gbr mpc from the last plan: refused, naming the key
    (gbr mpc: exit 2, before any solve)."""
    d = catalog.get("fig4-multiphase").to_dict()
    d["method"] = d["method"] | {"continuation": 2}
    with pytest.raises(ProblemFileError, match="remove method.continuation") as exc:
        from_dict(d)
    assert exc.value.key == "method.continuation"
    path = tmp_path / "fig7-c.toml"
    path.write_text(dumps(from_dict(_fig7(intervals=40, continuation=2))))
    assert run_here(["mpc", str(path), "--quiet", "--out", str(tmp_path / "m")]) == 2
    assert "method.continuation = 2: gbr mpc starts each step from the last plan" in capsys.readouterr().err
    assert not (tmp_path / "m").exists()
