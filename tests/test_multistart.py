"""The multi-start warm start: keeps the best of its starts, records every one, survives failing ones; its problem-file table."""

from __future__ import annotations

import pytest

from ocp import ConstantWarmStart, DirectCollocation, FeedbackWarmStart, MultiStartWarmStart, OffBangOffWarmStart, solve
from ocp.multistart import Start, _choose, default_starts
from problems import catalog
from problems.app.cli import main
from problems.schema import ProblemFileError
from problems.tomlfile import dumps, from_dict, parse

# K = 30: the cheapest grid on which fig7 still has its two local optima below (about a second a start).
K = 30


@pytest.fixture(scope="module")
def fig7_run():
    """fig7 from four starts: the constant fit (the optimum, J 0.077), off-bang-off with kappa_c = -1 (a worse
    local optimum at t_f = 0.5, J 2.07), off-bang-off with a turn that does not exist in [0.5, 12] (its fit fails)
    and pure pursuit stopped after 2 iterations (IPOPT does not converge)."""
    spec = catalog.get("fig7")
    starts = (ConstantWarmStart(), OffBangOffWarmStart(kappa_c=-1.0), OffBangOffWarmStart(turns=1),
              Start(ConstantWarmStart(0.0, 6.0), {"max_iter": 2}))
    phases = []
    method, solver = DirectCollocation(K), spec.solver()
    warm = MultiStartWarmStart(starts, defaults=False).for_solve(method, solver, lambda event, **info: phases.append(info["name"]) if event == "phase" else None)
    sol = solve(spec.problem(), method, warm, solver)
    return sol, phases


def test_keeps_the_best_converged_start_and_records_every_one(fig7_run):
    sol, phases = fig7_run
    record = sol.warm_start
    starts = record["starts"]
    assert record["kind"] == "multi-start" and len(starts) == 4
    for entry in starts:
        assert {"start", "J", "status", "iterations", "seconds", "final_time"} <= set(entry)
    assert [e["start"]["kind"] for e in starts] == ["constant", "off-bang-off", "off-bang-off", "constant"]
    converged = [i for i, e in enumerate(starts) if e["success"]]
    assert converged == [0, 1]
    # The two converged starts end in different local optima; the lower is kept.
    assert starts[1]["J"] > 10 * starts[0]["J"]
    assert record["chosen"] == min(converged, key=lambda i: starts[i]["J"]) == 0
    # The outer solve starts at the kept optimum and stays there.
    assert sol.success
    assert all(sol.cost["total"] <= e["J"] * (1 + 1e-6) for e in starts if e["success"])
    assert sol.final_time == pytest.approx(starts[0]["final_time"], rel=1e-6)
    assert sum(p.startswith("start ") for p in phases) == 4 and phases[0] == "start 1/4: constant"


def test_a_failing_start_is_recorded_not_fatal(fig7_run):
    starts = fig7_run[0].warm_start["starts"]
    no_fit = starts[2]
    assert no_fit["status"].startswith("error: off-bang-off warm start: turns = 1") and no_fit["J"] is None and not no_fit["success"]
    stopped = starts[3]
    assert stopped["status"] == "Maximum_Iterations_Exceeded" and stopped["iterations"] == 2 and not stopped["success"]
    assert stopped["start"]["options"] == {"max_iter": 2}


def test_choice_rule():
    rec = lambda J, ok=True, verified=True: {"J": J, "success": ok, "verified": verified}  # noqa: E731
    # A verified optimum beats a lower unverified one; a non-converged start is never chosen.
    assert _choose([rec(1.0), rec(0.5, verified=False), rec(0.1, ok=False, verified=False)]) == 0
    assert _choose([rec(1.0, verified=False), rec(0.5, verified=False)]) == 1
    # One optimum reached twice (rounding apart): the earlier start.
    assert _choose([rec(0.3), rec(0.2 + 1e-14), rec(0.2)]) == 1
    assert _choose([rec(0.2, ok=False, verified=False)]) is None


def test_default_starts():
    one, two = catalog.get("fig7").problem(), catalog.get("fig10b").problem()
    kinds = lambda p: [s.warm_start.kind for s in default_starts(p)]  # noqa: E731
    assert kinds(one) == ["constant"] + ["off-bang-off"] * 6 + ["feedback", "constant"]
    # Two drivers: the sign patterns (+, +) and (+, -) of the constant fit (a pattern and its negative fit the same controls).
    patterns = [s.warm_start.signs for s in default_starts(two) if s.warm_start.kind == "constant"]
    assert patterns == [None, (1, -1), None]
    assert [s.warm_start.turns for s in default_starts(two) if s.warm_start.kind == "off-bang-off"] == [0, 1, 2, 0, 1, 2]
    pursuit = default_starts(two)[-1].warm_start
    assert pursuit.kappa_c == 0.0 and pursuit.final_time == pytest.approx(7.75)
    herd = default_starts(catalog.get("fig14").problem())
    assert [s.warm_start.kind for s in herd] == ["constant", "constant", "barycenter"]
    # One evader, four drivers (fig13): the constants 0, fit, +-0.5, 1, the alternating pattern, the feedback law with gains 1 and 3.
    four = default_starts(catalog.get("fig13").problem())
    assert [s.warm_start.kappa_c for s in four if s.warm_start.kind == "constant"] == [0.0, None, 0.5, -0.5, 1.0, (1.0, -1.0, 1.0, -1.0)]
    assert [s.warm_start.gain for s in four if s.warm_start.kind == "feedback"] == [1.0, 3.0]
    assert all(s.warm_start.final_time == 40.0 for s in four if s.warm_start.kind == "constant" and s.warm_start.kappa_c is not None)


def test_bad_starts_are_refused_at_construction():
    with pytest.raises(ValueError, match="no starts"):
        MultiStartWarmStart((), defaults=False)
    with pytest.raises(ValueError, match="other than multi-start"):
        MultiStartWarmStart((MultiStartWarmStart(),))
    with pytest.raises(ValueError, match="theta_max_fakt"):
        MultiStartWarmStart((Start(FeedbackWarmStart(), {"theta_max_fakt": 1.0}),))
    with pytest.raises(ValueError, match="turns"):
        OffBangOffWarmStart(turns=-1)


def _doc(warm_start: dict) -> dict:
    doc = catalog.get("fig10b").to_dict()
    doc["warm_start"] = warm_start
    return doc


def test_problem_file_builds_the_starts_in_order():
    table = {"kind": "multi-start", "defaults": False, "max_iter": 500, "time_limit": 60.0,
             "starts": [{"kind": "constant", "signs": [1, -1]}, {"kind": "off-bang-off", "turns": 1},
                        {"kind": "constant", "kappa_c": 0.0, "final_time": 5.6, "options": {"theta_max_fact": 10000.0}}]}
    spec = from_dict(_doc(table))
    warm = spec.warm_start()
    assert isinstance(warm, MultiStartWarmStart) and not warm.defaults and warm.max_iter == 500 and warm.time_limit == 60.0
    assert [s.warm_start for s in warm.starts] == [ConstantWarmStart(signs=(1, -1)), OffBangOffWarmStart(turns=1), ConstantWarmStart(0.0, 5.6)]
    assert [dict(s.options) for s in warm.starts] == [{}, {}, {"theta_max_fact": 10000.0}]
    # The written file reads back as the same problem.
    assert parse(dumps(spec)).tables["warm_start"] == spec.tables["warm_start"]
    assert from_dict(_doc({"kind": "multi-start"})).warm_start() == MultiStartWarmStart()


@pytest.mark.parametrize("table, key", [
    ({"starts": {"kind": "constant"}}, "warm_start.starts"),
    ({"starts": ["constant"]}, "warm_start.starts[0]"),
    ({"starts": [{"kind": "feedback"}, {"kind": "feedback", "gian": 3.0}]}, "warm_start.starts[1].gian"),
    ({"starts": [{"kind": "multi-start"}]}, "warm_start.starts[0].kind"),
    ({"starts": [{"kind": "constant", "signs": [1, 1, 1]}]}, "warm_start.starts[0].signs"),
    ({"starts": [{"kind": "constant", "options": {"theta_max_fakt": 1.0}}]}, "warm_start.starts[0].options.theta_max_fakt"),
    ({"starts": [{"kind": "constant", "options": 3}]}, "warm_start.starts[0].options"),
    ({"starts": [{"kind": "off-bang-off", "turns": 1, "t_off": 3.0}]}, "warm_start.starts[0].turns"),
    ({"max_iter": -1}, "warm_start.max_iter"),
    ({"time_limit": 0.0}, "warm_start.time_limit"),
    ({"defaults": "yes"}, "warm_start.defaults"),
    ({"defaults": False}, "warm_start.starts"),
    ({"start": []}, "warm_start.start"),
])
def test_bad_multi_start_tables_name_the_key(table, key):
    with pytest.raises(ProblemFileError) as err:
        from_dict(_doc({"kind": "multi-start"} | table))
    assert err.value.key == key
    assert key in str(err.value) and "\n" not in str(err.value)


def test_cli_exit_2_for_a_bad_multi_start_table(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    spec = from_dict(_doc({"kind": "multi-start", "starts": [{"kind": "feedback", "gain": 3.0}]}))
    bad.write_text(dumps(spec).replace("gain = 3.0", "gain = -3.0"))
    assert main(["solve", str(bad), "--out", str(tmp_path / "o"), "--quiet", "--no-plot"]) == 2
    err = capsys.readouterr().err.strip()
    assert "warm_start.starts[0].gain" in err and "Traceback" not in err and len(err.splitlines()) == 1


def test_the_chosen_starts_own_optimum_is_kept_when_the_solve_from_it_ends_worse(fig7_run):
    """ChosenStart.settle: the outer solve from the chosen start is returned unless the start's own optimum is verified and
    the solve ends worse by more than J_TIE (a nearby optimum: obstacle's re-solve ended 2e-4 above its chosen start)."""
    from dataclasses import replace

    from ocp.multistart import J_TIE, KEPT_RULE, ChosenStart
    from ocp.warmstart import SolutionWarmStart

    best = fig7_run[0]
    assert best.success and best.verified
    chosen = ChosenStart(SolutionWarmStart(best), {"kind": "multi-start", "chosen": 0})
    J = best.cost["total"]
    worse = replace(best, cost=best.cost | {"total": J * (1 + 10 * J_TIE)}, iterations=99, warm_start={"kind": "multi-start", "chosen": 0},
                    seconds={"solve": 5.0})
    kept = chosen.settle(worse)
    assert kept.cost["total"] == J and kept.iterations == best.iterations and kept.seconds == {"solve": 5.0}
    assert kept.warm_start["kept"] == {"rule": KEPT_RULE, "resolve": {"J": worse.cost["total"], "status": best.status, "iterations": 99,
                                                                       "verified": True}}
    # within J_TIE, or better: the solve's own result
    for J_solve in (J * (1 + 0.5 * J_TIE), J * (1 - 1e-3)):
        same = replace(best, cost=best.cost | {"total": J_solve})
        assert chosen.settle(same) is same
    # an unverified solve gives way to a verified start even at a lower J
    unverified = replace(best, cost=best.cost | {"total": J * 0.5}, verification=best.verification | {"max_position_error": 1.0})
    assert not unverified.verified and chosen.settle(unverified).cost["total"] == J
