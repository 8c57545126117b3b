"""`gbr bench`: the scale study's set-up, its outputs and its input errors (the timings themselves are not tested)."""

from __future__ import annotations

import csv
import json
import math

import pytest

from problems.benchmark import SCALE_COLUMNS, fit_exponent, run_scale, scale_spec
from problems.cli import main
from problems.spec import from_dict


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


def test_run_scale_writes_csv_json_and_plot(tmp_path):
    study = run_scale((1, 2), out_dir=tmp_path, quiet=True)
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


@pytest.mark.parametrize("argv", [["bench", "--scale", "--sizes", "0"], ["bench", "--scale", "--sizes", "4,x"],
                                  ["bench", "--only", "fig99"], ["bench", "--wall-limit", "0"]])
def test_bad_bench_arguments_exit_2(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("gbr: error:") and len(err.strip().splitlines()) == 1
