"""`gbr bench`: the scale study's set-up, its outputs and its input errors (the timings themselves are not tested)."""

from __future__ import annotations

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


@pytest.fixture(scope="module")
def scale_study(tmp_path_factory):
    """One small scale study (N = 1, 2; each size solved in its own process), shared by the tests below."""
    out = tmp_path_factory.mktemp("scale")
    return out, run_scale((1, 2), out_dir=out, quiet=True)


@pytest.mark.slow
def test_run_scale_writes_csv_json_and_plot(scale_study):
    tmp_path, study = scale_study
    rows = list(csv.DictReader((tmp_path / "scaling.csv").open()))
    assert [r["N"] for r in rows] == ["1", "2"] and list(rows[0]) == list(SCALE_COLUMNS)
    for r in rows:
        assert r["status"] == "Solve_Succeeded"
        assert float(r["peak_gb"]) > 0 and float(r["total_s"]) > 0
        assert float(r["max_interval_error"]) < 1e-3
    data = json.loads((tmp_path / "scaling.json").read_text())
    assert "time_exponent" in data and data["rows"][1]["n_variables"] > data["rows"][0]["n_variables"]
    assert (tmp_path / "scaling.png").stat().st_size > 10_000
    assert study["rows"][0]["N"] == 1


@pytest.mark.slow
def test_a_partial_scale_run_keeps_the_other_sizes(scale_study, tmp_path):
    import shutil

    for name in ("scaling.csv", "scaling.json"):
        shutil.copy(scale_study[0] / name, tmp_path / name)
    first = scale_study[1]["rows"][1]  # N = 2, from the full study
    study = run_scale((1,), out_dir=tmp_path, quiet=True, plot=False)
    assert [r["N"] for r in study["rows"]] == [1, 2]
    assert study["rows"][1]["measured"] == first["measured"] and study["rows"][1]["J"] == first["J"]
    assert study["rows"][0]["measured"] >= scale_study[1]["rows"][0]["measured"]  # N = 1 measured again
    rows = list(csv.DictReader((tmp_path / "scaling.csv").open()))
    assert [r["N"] for r in rows] == ["1", "2"] and rows[1]["measured"] == first["measured"]
    assert "time_exponent" in study  # fitted over both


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
    """`gbr bench` is the quick look (no fig14, fig15), `--all` adds them; a later quick run keeps the herds' rows."""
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
