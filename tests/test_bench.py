"""`gbr bench`: the scale study's set-up, its outputs and its input errors (the timings themselves are not tested)."""

from __future__ import annotations

import copy
import csv
import json
import math

import pytest

from problems.app.benchmark import SCALE_COLUMNS, fit_exponent, run_scale, scale_spec
from problems.app.cli import main, run_here
from problems.tomlfile import from_dict


def test_fit_exponent_recovers_a_power_law():
    assert fit_exponent([4, 8, 16, 32], [3 * n**2.5 for n in (4, 8, 16, 32)]) == pytest.approx(2.5, abs=1e-12)
    assert math.isnan(fit_exponent([8, 8], [1.0, 2.0]))


def test_scale_spec_is_figure_14_with_n_evaders():
    spec = from_dict(scale_spec(24))
    fig14 = from_dict(scale_spec(16))
    assert spec.n_evaders == 24 and spec.n_drivers == 4 and spec.kind == "stabilization"
    assert spec["objective"] == fig14["objective"] and spec["method"] == fig14["method"] and spec["warm_start"]["kind"] == "barycenter"
    # the herd is the seeded uniform draw in [-0.2, 0.2]^2
    pos = spec.initial_state().reshape(-1, 4)[4:, :2]
    assert pos.shape == (24, 2) and abs(pos).max() <= 0.2


# What the child of `run_isolated(scale_spec(n))` returned for N = 1 and 2 (collocation, BLAS shim on), recorded.  The
# bookkeeping tests stub the child with these rows; the smoke test checks that a real child's row still has their shape and J.
RECORDED = {
    1: {
        "status": "Solve_Succeeded",
        "success": True,
        "accepted": True,
        "converged": True,
        "verified": True,
        "iterations": 26,
        "seconds": {"build": 0.15212778699992668, "warm_start": 0.0933747990000029, "solve": 1.58930589900001, "verify": 0.2874203830000397},
        "timing": {"nlp_f": 0.012617797, "nlp_g": 0.03564444899999998, "nlp_grad": 0.0, "nlp_grad_f": 0.019934379000000002,
                   "nlp_hess_l": 0.134343494, "nlp_jac_g": 0.08726018799999999, "ipopt_other": 1.29950559200001},
        "n_variables": 5821,
        "n_constraints": 5000,
        "cost": {"evaders": 15.894623344510938, "running": 2.9371534499497023, "state": 5.57716630242201, "total": 24.40894309688265},
        "running_unweighted": 29.37153449949703,
        "final_time": 40.0,
        "miss": 0.00899880065876156,
        "max_position_error": 0.0005454998056337966,
        "max_interval_error": 0.0005454994608690324,
        "peak_gb": 0.116456,
        "method": {"transcription": "collocation", "intervals": 100, "degree": 3, "scheme": "radau", "form": "second-order"},
        "blas": True,
    },
    2: {
        "status": "Solve_Succeeded",
        "success": True,
        "accepted": True,
        "converged": True,
        "verified": True,
        "iterations": 13,
        "seconds": {"build": 0.20499825700005658, "warm_start": 0.8481426660000579, "solve": 0.9688313230000176, "verify": 0.3449768210000457},
        "timing": {"nlp_f": 0.008497010000000001, "nlp_g": 0.009176906, "nlp_grad": 0.0, "nlp_grad_f": 0.015104436000000002,
                   "nlp_hess_l": 0.094891088, "nlp_jac_g": 0.06381529600000001, "ipopt_other": 0.7773465870000176},
        "n_variables": 6825,
        "n_constraints": 6000,
        "cost": {"evaders": 19.855099769626026, "running": 3.2496714992313653, "state": 6.30727238811264, "total": 29.41204365697003},
        "running_unweighted": 32.496714992313656,
        "final_time": 40.0,
        "miss": 0.05779387603744744,
        "max_position_error": 0.0005958843723382601,
        "max_interval_error": 0.0005958840388874448,
        "peak_gb": 0.144936,
        "method": {"transcription": "collocation", "intervals": 100, "degree": 3, "scheme": "radau", "form": "second-order"},
        "blas": True,
    },
}


def _recorded_child(calls, rows=RECORDED):
    """A stand-in for run_isolated: the recorded row of the spec's N (``rows[n]``: a row, or an error), each call noted."""

    def run(spec_dict, wall_limit, peer=None, blas="numpy"):
        n = spec_dict["agents"]["evaders"]["count"]
        calls.append((n, spec_dict["method"]["transcription"], wall_limit, peer, blas))
        assert spec_dict == scale_spec(n)  # the scale study's own problem, nothing else
        return copy.deepcopy(rows[n])

    return run


def _total(r):
    return r["seconds"]["build"] + r["seconds"]["warm_start"] + r["seconds"]["solve"]


@pytest.mark.slow
def test_one_scale_size_solves_in_its_own_process(tmp_path, monkeypatch):
    """The smoke test: the smallest size solved for real in a child process, its row as the recorded ones."""
    import problems.app.benchmark as bench
    from ocp import blas

    children = []
    real = bench.run_isolated
    monkeypatch.setattr(bench, "run_isolated", lambda *a, **k: children.append(real(*a, **k)) or children[-1])
    study = run_scale((1,), out_dir=tmp_path, quiet=True)
    [child] = children
    assert "error" not in child, child
    # the recorded rows are what a child returns: the same keys at every level, the same optimum
    assert set(child) == set(RECORDED[1])
    assert all(set(child[key]) == set(RECORDED[1][key]) for key in ("seconds", "timing", "cost", "method"))
    assert child["cost"]["total"] == pytest.approx(RECORDED[1]["cost"]["total"], rel=1e-6)
    assert child["n_variables"] == RECORDED[1]["n_variables"] and child["status"] == "Solve_Succeeded"
    assert child["blas"] == blas.status()["active"]  # the child activates the shim where the parent (conftest) could
    [row] = list(csv.DictReader((tmp_path / "scaling.csv").open()))
    assert list(row) == list(SCALE_COLUMNS) and row["N"] == "1" and row["status"] == "Solve_Succeeded" and row["converged"] == "True"
    assert float(row["peak_gb"]) > 0 and float(row["total_s"]) > 0 and float(row["max_interval_error"]) < 1e-3
    assert row["verified"] == "True" and float(row["J"]) == child["cost"]["total"]
    assert study["rows"][0]["N"] == 1 and "time_exponent" not in study  # one size: nothing to fit
    assert (tmp_path / "scaling.png").stat().st_size > 10_000


def test_run_scale_writes_csv_json_and_plot(tmp_path, monkeypatch):
    import problems.app.benchmark as bench

    calls = []
    monkeypatch.setattr(bench, "run_isolated", _recorded_child(calls))
    study = run_scale((1, 2), out_dir=tmp_path, quiet=True, wall_limit=77.0)
    assert calls == [(1, "collocation", 77.0, None, "numpy"), (2, "collocation", 77.0, None, "numpy")]  # one child per size
    rows = list(csv.DictReader((tmp_path / "scaling.csv").open()))
    assert [r["N"] for r in rows] == ["1", "2"] and list(rows[0]) == list(SCALE_COLUMNS)
    for r, n in zip(rows, (1, 2)):
        child = RECORDED[n]
        assert r["status"] == "Solve_Succeeded" and r["converged"] == "True" and r["verified"] == "True" and r["transcription"] == "collocation"
        assert int(r["n_variables"]) == child["n_variables"] and int(r["iterations"]) == child["iterations"]
        assert float(r["J"]) == child["cost"]["total"] and float(r["peak_gb"]) == child["peak_gb"]
        assert float(r["total_s"]) == pytest.approx(_total(child), rel=1e-12)  # build + warm start + solve, not verification
        assert float(r["seconds_per_iteration"]) == pytest.approx(child["seconds"]["solve"] / child["iterations"], rel=1e-12)
        assert float(r["max_interval_error"]) == child["max_interval_error"] and r["J_vs_collocation"] == "0.0"
        assert r["measured"].startswith("20")
    data = json.loads((tmp_path / "scaling.json").read_text())
    assert data["time_exponent"] == pytest.approx(fit_exponent([1, 2], [_total(RECORDED[n]) for n in (1, 2)]), rel=1e-12)
    assert data["memory_exponent"] == pytest.approx(fit_exponent([1, 2], [RECORDED[n]["peak_gb"] for n in (1, 2)]), rel=1e-12)
    assert data["methods"]["collocation"]["fitted_on"] == [1, 2]
    assert [r["n_variables"] for r in data["rows"]] == [RECORDED[1]["n_variables"], RECORDED[2]["n_variables"]]
    assert all(r["wall_limit_s"] == 77.0 for r in data["rows"])
    assert (tmp_path / "scaling.png").stat().st_size > 10_000
    assert study["rows"][0]["N"] == 1 and study["rows"] == data["rows"]


def test_a_partial_scale_run_keeps_the_other_sizes(tmp_path, monkeypatch):
    import problems.app.benchmark as bench

    calls = []
    monkeypatch.setattr(bench, "run_isolated", _recorded_child(calls))
    full = run_scale((1, 2), out_dir=tmp_path, quiet=True, plot=False)
    # N = 1 measured again, and this time its child returns another row (so that "replaced" is visible, not a timestamp)
    again = copy.deepcopy(RECORDED[1])
    again["cost"]["total"], again["iterations"], again["seconds"]["solve"] = 25.0, 30, 4.0
    monkeypatch.setattr(bench, "run_isolated", _recorded_child(calls, {1: again}))
    study = run_scale((1,), out_dir=tmp_path, quiet=True, plot=False)
    assert [c[0] for c in calls] == [1, 2, 1]  # only the size asked for ran
    assert [r["N"] for r in study["rows"]] == [1, 2]
    assert study["rows"][1] == full["rows"][1]  # N = 2 kept whole, measured when it was
    assert study["rows"][0]["J"] == 25.0 and study["rows"][0]["iterations"] == 30
    rows = list(csv.DictReader((tmp_path / "scaling.csv").open()))
    assert [r["N"] for r in rows] == ["1", "2"] and rows[1]["measured"] == full["rows"][1]["measured"]
    assert float(rows[0]["J"]) == 25.0 and float(rows[1]["J"]) == RECORDED[2]["cost"]["total"]
    # fitted over both: the new N = 1 and the kept N = 2
    assert study["time_exponent"] == pytest.approx(fit_exponent([1, 2], [_total(again), _total(RECORDED[2])]), rel=1e-12)
    assert json.loads((tmp_path / "scaling.json").read_text())["rows"] == study["rows"]


def test_a_size_whose_child_fails_is_a_row_that_says_so(tmp_path, monkeypatch, capsys):
    import problems.app.benchmark as bench

    calls = []
    failed = {"error": "no result from the child process (killed after the wall limit)"}
    monkeypatch.setattr(bench, "run_isolated", _recorded_child(calls, {**RECORDED, 4: failed}))
    study = run_scale((1, 2, 4), out_dir=tmp_path, quiet=False, plot=False)
    assert [c[0] for c in calls] == [1, 2, 4]  # the failure stopped nothing
    bad = study["rows"][2]
    assert bad["N"] == 4 and bad["status"] == "error" and bad["converged"] is False and bad["error"] == failed["error"]
    assert study["methods"]["collocation"]["fitted_on"] == [1, 2]  # the failed size is not fitted
    rows = list(csv.DictReader((tmp_path / "scaling.csv").open()))
    assert [(r["N"], r["status"], r["J"]) for r in rows][2] == ("4", "error", "")
    assert "N =   4: ERROR no result from the child process" in capsys.readouterr().out


@pytest.mark.parametrize("argv", [["bench", "--scale", "--sizes", "0"], ["bench", "--scale", "--sizes", "4,x"],
                                  ["bench", "--only", "fig99"], ["bench", "--wall-limit", "0"]])
def test_bad_bench_arguments_exit_2(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("gbr: error:") and len(err.strip().splitlines()) == 1


# --------------------------------------------------------------------------- the peer comparison (rockit)


@pytest.mark.parametrize("transcription", ["collocation", "multiple-shooting"])
def test_rockit_fig7_reaches_gbrs_optimum(transcription):
    pytest.importorskip("rockit")
    from ocp import solve
    from problems import catalog
    from problems.app.peer import solve_fig7_rockit

    # K = 30 keeps the test short; both tools solve the same spec.
    spec = catalog.get("fig7", {"transcription": transcription, "intervals": 30})
    ours = solve(spec.problem(), spec.method(), spec.warm_start(), spec.solver())
    r = solve_fig7_rockit(transcription, spec=spec)
    assert ours.success and r["success"] and r["status"] == "Solve_Succeeded"
    assert r["J"] == pytest.approx(ours.cost["total"], rel=1e-2)
    assert r["t_f"] == pytest.approx(ours.final_time, rel=1e-2)
    assert r["method"]["intervals"] == 30 and r["tool"] == "rockit"
    assert r["total_s"] == pytest.approx(r["build_s"] + r["warm_start_s"] + r["solve_s"]) and min(r["build_s"], r["solve_s"]) > 0


def _fake_timed(spec_dict, repeats, wall_limit, peer=None, blas="numpy"):
    """A row of _timed's shape without solving: rockit 'takes' 3 s, gbr 0.5 s; ``blas`` as the child would record it."""
    total = 0.5 if peer is None else 3.0
    return {"status": "Solve_Succeeded", "success": True, "accepted": True, "converged": True, "verified": True, "iterations": 18,
            "cost": {"total": 0.077}, "J": 0.077,
            "build_s": total / 2, "warm_start_s": 0.0, "solve_s": total / 2, "total_s": total, "peak_gb": 0.1, "runs": 1,
            "blas": blas == "numpy", "max_interval_error": 1e-6}


@pytest.mark.parametrize("available", [True, False])
def test_bench_fig7_peer_section(available, tmp_path, monkeypatch, capsys):
    import problems.app.benchmark as bench
    import problems.app.peer as peer

    monkeypatch.setattr(bench, "_timed", _fake_timed)
    monkeypatch.setattr(peer, "rockit_available", lambda: available)
    assert main(["bench", "--only", "fig7", "--repeats", "1", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    data = json.loads((tmp_path / "bench.json").read_text())
    # gbr's own rows keep their shape
    assert [(r["problem"], r["transcription"]) for r in data["guidance"]] == [("fig7", "collocation"), ("fig7", "multiple-shooting")]
    assert all("tool" not in r and "rockit_over_gbr" not in r for r in data["guidance"])
    # every row says when it was measured and under which wall limit (rows of older runs are merged beside it)
    assert all(r["measured"].startswith("20") and r["wall_limit_s"] == 900.0 for r in data["guidance"])
    if available:
        rows = data["peer"]["rows"]
        assert [(r["tool"], r["transcription"]) for r in rows] == [("rockit", "collocation"), ("rockit", "multiple-shooting")]
        assert all(r["rockit_over_gbr"] == pytest.approx(6.0) for r in rows)
        assert out.count(" rockit ") == 2
        # rockit runs on casadi's BLAS unless asked, gbr on numpy's (ocp.blas) unless --blas casadi
        assert all(r["blas"] is False for r in rows) and all(r["blas"] is True for r in data["guidance"])
        assert out.count("BLAS casadi") == 2
    else:
        assert "rows" not in data["peer"] and "not installed" in data["peer"]["skipped"]
        assert 'peer comparison skipped' in out and 'pip install -e ".[peer]"' in out


@pytest.mark.parametrize("argv, gbr_blas, peer_blas", [([], "numpy", "casadi"), (["--peer-blas", "numpy"], "numpy", "numpy"),
                                                       (["--blas", "casadi"], "casadi", "casadi")])
def test_bench_passes_the_blas_choice_to_its_children(argv, gbr_blas, peer_blas, tmp_path, monkeypatch):
    import problems.app.benchmark as bench
    import problems.app.cli as cli
    import problems.app.peer as peer

    calls = []
    monkeypatch.setattr(bench, "run_isolated", lambda spec_dict, wall_limit, peer=None, blas="numpy": calls.append((peer, blas)) or {"error": "not run"})
    monkeypatch.setattr(peer, "rockit_available", lambda: True)
    monkeypatch.setattr(cli, "activate_blas", lambda args: None)  # the parent's own BLAS is not under test
    blas_first = argv[:2] if argv[:1] == ["--blas"] else []
    rest = argv if not blas_first else argv[2:]
    assert run_here([*blas_first, "bench", "--only", "fig7", "--repeats", "1", "--out", str(tmp_path), *rest]) == 0
    # gbr's own children (its solves, its MPC loop) on gbr's BLAS, the peer's on the peer's
    assert {b for p, b in calls if p in (None, "mpc")} == {gbr_blas} and {b for p, b in calls if p not in (None, "mpc")} == {peer_blas}


def test_the_tuning_note_is_its_measurements_and_backs_the_defaults():
    """results/tuning.md is rendered from results/tuning.json, and gbr's default setting converged in every row measured."""
    from pathlib import Path

    from ocp.tuning import RUNNING_COST_OBJECTIVE_SCALE, THETA_MAX_FACT
    from problems.app.tuning_study import STUDIES, load, render

    results = Path(__file__).resolve().parent.parent / "results"
    data = load(results)
    assert (results / "tuning.md").read_text() == render(data)
    assert {s["study"] for s in data["studies"]} == {s[0] for s in STUDIES}
    by = {s["study"]: s for s in data["studies"]}
    assert THETA_MAX_FACT["guidance"] == 1.0 and RUNNING_COST_OBJECTIVE_SCALE == 100.0  # what the studies measured as "gbr"
    for study in ("theta_max_fact", "objective_scaling", "collocation_form"):
        chosen = [r for r in by[study]["rows"] if r["variant"] == by[study]["choice"]]
        assert chosen and all(r["status"] == "Solve_Succeeded" for r in chosen), study
    metis = [r for r in by["mumps_ordering"]["rows"] if r["variant"] == "METIS" and r["n_variables"] > 6000]
    assert metis and all(r["status"] == "Solve_Succeeded" for r in metis)


def test_bench_default_leaves_out_the_herds(tmp_path, monkeypatch, capsys):
    """`gbr bench` is the quick look (no fig14, fig15, gate, gate-16), `--all` adds them; a later quick run keeps their rows."""
    import problems.app.benchmark as bench
    import problems.app.peer as peer

    monkeypatch.setattr(bench, "_timed", _fake_timed)
    monkeypatch.setattr(peer, "rockit_available", lambda: False)
    assert main(["bench", "--all", "--out", str(tmp_path)]) == 0
    full = json.loads((tmp_path / "bench.json").read_text())
    assert [r["problem"] for r in full["stabilization"]] == list(bench.STABILIZATION_TARGETS)
    assert main(["bench", "--out", str(tmp_path)]) == 0
    quick = json.loads((tmp_path / "bench.json").read_text())
    assert {r["problem"] for r in quick["guidance"]} == set(bench.GUIDANCE_TARGETS)
    ran = capsys.readouterr().out.split("bench.json")[1]  # the second run's lines
    assert "fig13 " in ran and not any(f"{h} " in ran for h in bench.HERDS)
    # one transcription per problem, but fig7 by both (rockit's comparison needs them)
    assert "fig8a   collocation" in ran and "fig8a   multiple-shooting" not in ran
    assert "fig7    collocation" in ran and "fig7    multiple-shooting" in ran
    assert len([r for r in quick["guidance"] if r["transcription"] == "multiple-shooting"]) == len(bench.GUIDANCE_TARGETS)  # kept from --all
    # the herds' rows of the --all run are kept beside the new ones
    assert sorted(r["problem"] for r in quick["stabilization"]) == sorted(bench.STABILIZATION_TARGETS)
    assert sorted(r["problem"] for r in quick["world"]) == sorted(bench.WORLD_TARGETS)
    assert "obstacle" in ran and "gate " not in ran and "gate-16" not in ran
    pond = next(r for r in quick["world"] if r["problem"] == "obstacle")  # twice fig7's collocation total of the same run
    assert pond["target_s"] == 2 * 0.5 and pond["ratio"] == 1.0 and pond["met"]


def test_kept_rows_from_before_the_verification_are_not_verified_and_break_nothing(tmp_path, monkeypatch):
    """scaling.json's collocation rows measured before rows were verified have no ``verified``: a run of another method
    keeps them, and the target size's row counts as not verified (it was: KeyError after the whole study had run)."""
    import problems.app.benchmark as bench

    old = bench._scale_row(bench.SCALE_TARGET["N"], "collocation", copy.deepcopy(RECORDED[1])) | {"measured": "2026-12-15T11:00:59+00:00"}
    del old["verified"]
    assert old["converged"] and old["total_s"] < bench.SCALE_TARGET["seconds"]  # so that only the missing verification can fail it
    (tmp_path / "scaling.json").write_text(json.dumps({"rows": [old]}))
    monkeypatch.setattr(bench, "run_isolated", _recorded_child([]))
    study = run_scale((1,), out_dir=tmp_path, quiet=True, plot=False)
    assert [(r["transcription"], r["N"]) for r in study["rows"]] == [("collocation", 1), ("collocation", bench.SCALE_TARGET["N"])]
    assert study["methods"]["collocation"]["target_met"] is False  # converged in time, but never verified


def test_a_closed_loop_row_is_the_median_of_its_repeated_loops(monkeypatch):
    """bench_closed_loop runs ``repeats`` loops (each in its own process: stubbed here) and keeps the loop whose step median
    is the median of theirs, listing them all; one loop of fig18-mpc's 13 steps alone scattered 147-203 ms."""
    import problems.app.benchmark as bench

    medians = iter([0.30, 0.10, 0.20])
    calls = []

    def child(spec_dict, wall_limit, peer=None, blas="numpy"):
        calls.append(peer)
        m = next(medians)
        return {"seconds": {"build": 0.1, "solve": 1.0}, "peak_gb": 0.1, "median_s": m, "max_s": 2 * m, "steps": 13, "failed_steps": 0}

    monkeypatch.setattr(bench, "run_isolated", child)
    (row,) = bench.bench_closed_loop(["fig18-mpc"], repeats=3)
    assert calls == ["mpc"] * 3 and row["loops"] == 3 and row["step_medians_s"] == [0.30, 0.10, 0.20]
    assert row["median_s"] == 0.20 and row["max_s"] == 0.40 and row["met"] is (0.20 <= bench.MPC_BENCH["fig18-mpc"]["median_s"])
