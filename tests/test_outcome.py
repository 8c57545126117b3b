"""One judgement (ocp.outcome): the verdicts every reader uses, and the library paths that used to read them otherwise."""

import dataclasses
import json

import numpy as np
import pytest

import ocp
from ocp import outcome
from ocp.multistart import MultiStartWarmStart
from ocp.warmstart import ConstantWarmStart, OffBangOffWarmStart
from problems import catalog
from problems.app.cli import run_here


@pytest.mark.parametrize("status, accepted, converged", [("Solve_Succeeded", True, True), ("Solved_To_Acceptable_Level", True, False),
                                                         ("Maximum_Iterations_Exceeded", False, False), ("Restoration_Failed", False, False)])
def test_accepted_and_converged_read_ipopts_status(status, accepted, converged):
    assert outcome.accepted(status) is accepted and outcome.converged(status) is converged
    assert (outcome.acceptable_warning(status) is not None) is (accepted and not converged)


def test_verified_is_the_gap_within_its_tolerance_and_a_converged_resimulation():
    assert outcome.verified({"max_position_error": 1e-4, "tolerance": 1e-3})
    assert not outcome.verified({"max_position_error": 2e-3, "tolerance": 1e-3})
    assert not outcome.verified({"max_position_error": 1e-4, "tolerance": 1e-3, "converged": False})
    assert not outcome.verified({"max_position_error": float("nan"), "tolerance": 1e-3})
    assert not outcome.verified({})  # never re-simulated: not verified


def test_met_needs_convergence_verification_and_the_time():
    assert outcome.met("Solve_Succeeded", True, 1.0, 2.0) and outcome.met("Solve_Succeeded", True, 5.0, None)
    assert not outcome.met("Solved_To_Acceptable_Level", True, 1.0, 2.0)  # accepted is not converged
    assert not outcome.met("Solve_Succeeded", False, 1.0, 2.0)
    assert not outcome.met("Solve_Succeeded", True, 3.0, 2.0)


@pytest.fixture(scope="module")
def fig7():
    spec = catalog.get("fig7", {"intervals": 30})
    return spec.problem()


def test_a_solution_reads_its_verdicts_from_outcome(fig7):
    sol = ocp.solve(fig7, ocp.DirectCollocation(30))
    assert sol.accepted and sol.converged and sol.success and sol.verified
    assert sol.verification["converged"] and len(sol.verification["convergence"]["runs"]) == 2
    late = dataclasses.replace(sol, status="Solved_To_Acceptable_Level")
    assert late.accepted and late.success and not late.converged
    failed = dataclasses.replace(sol, status="Maximum_Iterations_Exceeded")
    assert not failed.accepted and not failed.success


def test_ocp_solve_runs_a_multi_starts_starts_with_its_own_method_and_options(fig7, monkeypatch):
    """ocp.solve(problem, MultipleShooting(K), MultiStartWarmStart(...), SolverOptions(max_iter=...)): every start is
    solved as the outer solve is (it used to take DirectCollocation() and SolverOptions() unless the CLI passed them)."""
    import ocp.entry

    seen = []
    real = ocp.entry.dispatch

    def spy(problem, method, warm_start, solver, seconds=None, progress=None):
        seen.append((method, solver.max_iter))
        return real(problem, method, warm_start, solver, seconds, progress)

    monkeypatch.setattr(ocp.entry, "dispatch", spy)
    starts = MultiStartWarmStart((ConstantWarmStart(), OffBangOffWarmStart()), defaults=False)
    method = ocp.MultipleShooting(30, 2)
    sol = ocp.solve(fig7, method, starts, ocp.SolverOptions(max_iter=60))
    assert seen == [(method, 60)] * 3  # two starts, then the outer solve
    assert sol.method == method and sol.warm_start["kind"] == "multi-start" and len(sol.warm_start["starts"]) == 2
    assert all(s["iterations"] <= 60 for s in sol.warm_start["starts"])
    # The multi-start itself is left as it was: frozen, no record of the solve
    assert starts == MultiStartWarmStart((ConstantWarmStart(), OffBangOffWarmStart()), defaults=False)
    assert [s["start"]["kind"] for s in starts.describe()["starts"]] == ["constant", "off-bang-off"] and "chosen" not in starts.describe()


def test_a_failed_multiphase_waypoints_solve_exits_3_with_ipopts_status(tmp_path):
    """fig4-multiphase with max_iter = 1: the failed optimum is reported as such (it used to exit 0 with status
    "simulated", the chain's numbers in its place)."""
    out = tmp_path / "w"
    code = run_here(["solve", "fig4-multiphase", "--max-iter", "1", "--no-plot", "--quiet", "--out", str(out)])
    summary = json.loads((out / "summary.json").read_text())
    assert code == 3
    assert summary["status"] == "Maximum_Iterations_Exceeded" and summary["accepted"] is False and summary["success"] is False
    assert "verified" in summary and summary["waypoints"]["chosen"] == "multiphase"
    assert summary["waypoints"]["off-bang-off"]["status"] == "fitted"  # the chain is there, beside the failed optimum


def test_the_mpc_controller_is_stepped_by_its_user(fig7):
    """controller.step(measurement, t) -> controls, the plant the user's own: stepping it on the model itself (no
    mismatch) gives run_mpc's own closed loop."""
    from models import ConstantSchedule, simulate
    from ocp.mpc import Controller, MPCOptions, run_mpc

    options = MPCOptions(step=0.5)
    loop = run_mpc(fig7, options=options, method=ocp.DirectCollocation(30), open_loop=False)
    ctl = Controller(fig7, ocp.DirectCollocation(30), options=options)
    x, t, applied = fig7.x0.copy(), 0.0, []
    while True:
        u = ctl.step(x, t)
        if u is None:
            break
        for a, b, kp, kc in zip(u.times[:-1], u.times[1:], u.kappa_p, u.kappa_c):
            x = simulate(fig7.model, x, ConstantSchedule(tuple(kp), tuple(kc)), b - a, samples=2).final_state
        t = float(u.times[-1])
        applied.append(u.status)
    assert ctl.finished and t == pytest.approx(loop.trajectory.final_time, rel=1e-9)
    np.testing.assert_allclose(x, loop.trajectory.final_state, atol=1e-6)
    assert len(ctl.steps) == len(loop.steps) and loop.accepted and loop.verified


def test_the_exit_4_message_names_what_failed_the_verdict():
    """gbr solve's exit-4 line reads the same verification as ocp.outcome.verified, in its order."""
    from problems.app.cli import _unverified_reason
    base = {"max_position_error": 1e-6, "tolerance": 1e-3, "converged": True,
            "convergence": {"rule": "each of gap, J, final error and miss agrees within 1% of itself plus 1e-07"}}
    drift = base | {"max_position_error": 0.2}
    assert not outcome.verified(drift) and "drifts 0.2 from the solution" in _unverified_reason({"verification": drift, "verify_tolerance": 1e-3})
    wall = base | {"constraints": {"fence 1": {"largest": 0.01, "time": 2.5, "kind": "path"}, "pond": {"largest": -0.1, "time": 0.0}}}
    assert not outcome.verified(wall) and "violate fence 1 by 0.01 at t = 2.5" in _unverified_reason({"verification": wall, "verify_tolerance": 1e-3})
    loose = base | {"converged": False}
    assert not outcome.verified(loose) and _unverified_reason({"verification": loose, "verify_tolerance": 1e-3}).startswith("verification not converged")
    failed = {"max_position_error": None, "tolerance": 1e-3, "error": "CVODES flag -4"}
    assert "failed (CVODES flag -4)" in _unverified_reason({"verification": failed, "verify_tolerance": 1e-3})


@pytest.mark.parametrize("tighter_gap, converged", [(1.2975e-4, True), (1.40e-4, False)])
def test_a_check_that_disagrees_is_settled_by_a_tighter_run(monkeypatch, tighter_gap, converged):
    """The looser check (1e-10) may be the run that has not converged (a long unstable herd): the reported run (1e-12) is
    then converged when a tighter one (1e-13) agrees with it, and not otherwise."""
    from types import SimpleNamespace

    from ocp import evaluation

    gaps = {1e-12: 1.2974e-4, 1e-10: 1.2750e-4, evaluation.TIGHTER: tighter_gap}  # 1e-10 is off by 1.7 %

    def fake(sol, tol):
        return SimpleNamespace(states=gaps[tol]), {"cost": {"total": 0.1389}, "final_error": 0.0119, "miss": 0.183}

    monkeypatch.setattr(evaluation, "resimulated", fake)
    sol = SimpleNamespace(states=0.0, layout=SimpleNamespace(position_gap=lambda a, b: abs(b - a)))
    run = evaluation.converged_resimulation(sol)
    assert run["gap"] == gaps[1e-12] and run["convergence"]["converged"] is converged
    assert run["convergence"]["tolerances"] == [1e-12, 1e-10, evaluation.TIGHTER]
