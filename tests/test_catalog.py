"""Named problems: every one round-trips through its TOML text and builds its objects (nothing is solved)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from models import PiecewiseSchedule, simulate
from ocp import DirectCollocation, GuidanceProblem, MultipleShooting, StabilizationProblem
from problems import catalog
from problems.catalog import PAPER_NUMBERS, UnknownProblemError
from problems.schema import KINDS, ProblemFileError
from problems.tomlfile import dumps, load, parse

ALIASES = catalog.aliases()

# The paper's label each description must name (the paper's own labels, docs/model.md).
LABELS = {
    "fig1a": "multi", "fig1b": "multi", "fig3": "simus1", "fig4": "multi_target", "fig5": "simus2", "fig5-escobedo": "simus2",
    "fig6": "simus3", "fig7": "simus4", "fig8a": "simus5", "fig8b": "simus5", "fig9a": "simus6", "fig9b": "simus6",
    "fig10a": "simus7", "fig10b": "simus7", "fig11": "simus8-0", "fig12": "simus8-1", "fig13": "simus8", "fig13-sum": "simus8",
    "fig4-multiphase": "multi_target", "fig6-tf": "simus3", "fig8a-tf": "simus5", "fig8b-tf": "simus5", "fig8b-tf-k100": "simus5", "fig12-fine": "simus8-1",
    "fig11-k400": "simus8-0", "fig13-sum-k100": "simus8", "fig13-sum-k400": "simus8", "fig5-caption": "simus2",
    "fig14": "simus9", "fig15": "simus10", "fig16a": "feedback0", "fig16b": "feedback0", "fig17": "feedback1", "fig18": "feedback3", "fig19": "feedback4",
    "fig17-off-line": "feedback1", "fig18-off-line": "feedback3", "fig17-optimal": "feedback1", "fig19-optimal": "feedback4",
    # gbr's own scenarios name what they are
    "obstacle": "simus4", "obstacle-both": "simus4", "gate": "through a gate", "gate-16": "through a gate", "corridor": "along a corridor",
}
KIND = {
    "fig1a": "simulation", "fig1b": "simulation", "fig3": "simulation", "fig4": "waypoints", "fig4-multiphase": "waypoints", "fig5": "simulation",
    "fig5-escobedo": "simulation", "fig5-caption": "simulation", "fig11": "stabilization", "fig12": "stabilization", "fig12-fine": "stabilization", "fig13": "stabilization",
    "fig11-k400": "stabilization", "fig13-sum-k100": "stabilization", "fig13-sum-k400": "stabilization",
    "fig13-sum": "stabilization", "fig14": "stabilization", "fig15": "stabilization", "fig16a": "feedback", "fig16b": "feedback", "fig17": "feedback",
    "fig18": "feedback", "fig19": "feedback", "fig17-off-line": "feedback", "fig18-off-line": "feedback",
}
SIZE = {"fig1a": "1x5", "fig1b": "1x5", "fig8a": "2x1", "fig8b": "2x1", "fig9a": "2x1", "fig9b": "2x1", "fig10a": "2x2",
        "fig10b": "2x2", "fig12": "2x1", "fig12-fine": "2x1", "fig8a-tf": "2x1", "fig8b-tf": "2x1", "fig8b-tf-k100": "2x1", "fig13": "4x1", "fig13-sum": "4x1", "fig13-sum-k100": "4x1", "fig13-sum-k400": "4x1", "fig14": "4x16", "fig15": "4x16", "fig16b": "2x1", "fig17": "1x16",
        "fig18": "1x16", "fig19": "3x16", "fig17-off-line": "1x16", "fig18-off-line": "1x16",
        "fig17-optimal": "1x16", "fig19-optimal": "3x16", "gate": "3x8", "gate-16": "4x16", "corridor": "1x8"}


def test_every_figure_of_the_design_is_named():
    expected = {"fig1a", "fig1b", "fig3", "fig4", "fig5", "fig5-escobedo", "fig6", "fig7"} | {f"fig{n}{v}" for n in (8, 9, 10, 16) for v in "ab"}
    expected |= {f"fig{n}" for n in range(11, 16)} | {"fig17", "fig18", "fig19"} | {"fig13-sum"}
    # like-for-like and evidence variants: t_f fixed at the paper's value, fig4's multi-phase optimum, fig12 on a fine grid,
    # the grid checks of fig11 and fig13-sum, fig17/fig18 with the driver off the line behind the herd
    expected |= {"fig4-multiphase", "fig6-tf", "fig8a-tf", "fig8b-tf", "fig8b-tf-k100", "fig12-fine", "fig11-k400", "fig13-sum-k100", "fig13-sum-k400",
                 "fig5-caption", "fig17-off-line", "fig18-off-line", "fig17-optimal", "fig19-optimal"}
    # herding in a world: gbr's own scenarios
    expected |= {"obstacle", "obstacle-both", "gate", "gate-16", "corridor"}
    assert set(ALIASES) == expected and set(LABELS) == expected
    assert len(set(catalog.names())) == len(ALIASES)


@pytest.mark.parametrize("alias", ALIASES)
def test_named_problem_round_trips_and_builds(alias, tmp_path):
    spec = catalog.get(alias)
    assert spec.figure == alias and spec.kind in KINDS and spec.kind == KIND.get(alias, "guidance")
    assert spec.size == SIZE.get(alias, "1x1")
    assert LABELS[alias] in spec.description and "\n" not in spec.description
    assert spec.warnings == []
    text = dumps(spec)
    assert parse(text) == spec
    (tmp_path / f"{alias}.toml").write_text(text, encoding="utf-8")
    assert load(tmp_path / f"{alias}.toml") == spec
    # builders only: nothing is solved
    model = spec.model()
    x0 = spec.initial_state()
    assert x0.shape == (model.n_states,) and np.all(x0[2::4] == 0) and np.all(x0[3::4] == 0)  # zero initial velocities
    from ocp.methods import SingleShooting

    # the herds without a world are solved in the reduced space (docs/large-herds.md), the others by a transcription
    assert isinstance(spec.method(), SingleShooting if alias in ("fig14", "fig15", "fig17-optimal", "fig19-optimal") else (DirectCollocation, MultipleShooting))
    spec.solver()
    objective = spec["objective"]
    if objective is not None and objective["kind"] != "waypoints":
        problem = spec.problem()
        assert isinstance(problem, StabilizationProblem if objective["kind"] == "stabilization" else GuidanceProblem)
        spec.warm_start()
    if spec["schedule"] is not None:
        schedule, final_time = spec.schedule()
        assert final_time > 0 and schedule.segments(model.n_drivers, final_time)


def test_names_labels_and_aliases_reach_the_same_problem():
    assert catalog.get("min-time") == catalog.get("fig7") == catalog.get("simus4") == catalog.get("FIG7")
    assert catalog.get("multi_target") == catalog.get("fig4")
    assert catalog.get("stabilize-herd-no-flocking").figure == "fig15"
    assert catalog.get("simus8-summed") == catalog.get("fig13-sum") == catalog.get("stabilize-four-drivers-summed")


def test_method_overrides():
    spec = catalog.get("fig7", method={"transcription": "multiple-shooting", "intervals": 50})
    method = spec.method()
    assert isinstance(method, MultipleShooting) and method.intervals == 50 and method.substeps == 4
    assert catalog.get("fig7").method().intervals == 100
    with pytest.raises(ProblemFileError, match=r"method\.intervals = -3"):
        catalog.get("fig7", method={"intervals": -3})
    with pytest.raises(ProblemFileError, match=r"method\.degre; did you mean method\.degree"):
        catalog.get("fig7", method={"degre": 2})


def test_bare_two_variant_alias_explains_itself():
    with pytest.raises(UnknownProblemError) as info:
        catalog.get("fig8")
    assert str(info.value) == "fig8 has two variants: fig8a (running cost) and fig8b (minimum time); `gbr compare fig8` runs both"
    for bare, a, b in (("fig1", "fig1a", "fig1b"), ("fig9", "fig9a", "fig9b"), ("fig10", "fig10a", "fig10b"), ("fig16", "fig16a", "fig16b")):
        with pytest.raises(UnknownProblemError, match=rf"{bare} has two variants: {a} .* and {b} .*`gbr compare {bare}` runs both"):
            catalog.get(bare)
    with pytest.raises(UnknownProblemError, match=r"fig8 has two variants"):
        catalog.get("simus5")


def test_scenarios():
    assert catalog.scenario("fig8") == ["fig8a", "fig8b"]
    assert catalog.scenario("fig1") == ["fig1a", "fig1b"]
    assert catalog.scenario("fig16") == ["fig16a", "fig16b"]
    assert catalog.scenario("feedback0") == ["fig16a", "fig16b"]
    assert catalog.scenario("fig7") == ["fig7"] and catalog.scenario("min-time") == ["fig7"]
    with pytest.raises(UnknownProblemError):
        catalog.scenario("fig99")


def test_unknown_names_suggest_close_matches():
    with pytest.raises(UnknownProblemError, match=r"no named problem 'fig77'; did you mean fig7"):
        catalog.get("fig77")
    with pytest.raises(UnknownProblemError, match=r"did you mean min-time"):
        catalog.get("min-tme")
    with pytest.raises(UnknownProblemError, match=r"fig2 is the plot of the kernels"):
        catalog.get("fig2")
    assert issubclass(UnknownProblemError, ProblemFileError) and issubclass(UnknownProblemError, ValueError)


def test_entries():
    rows = catalog.entries()
    assert [r["alias"] for r in rows] == ALIASES
    for r in rows:
        assert set(r) >= {"name", "alias", "size", "kind", "description"}
        assert r["size"] == SIZE.get(r["alias"], "1x1") and r["kind"] == KIND.get(r["alias"], "guidance")


def test_seeded_herd_is_deterministic():
    first, second = catalog.get("fig14"), catalog.get("fig14")
    np.testing.assert_array_equal(first.initial_state(), second.initial_state())
    np.testing.assert_array_equal(parse(dumps(first)).initial_state(), first.initial_state())
    evaders = first.positions()[1]
    assert np.all(np.abs(evaders) <= 0.2)
    # a well-posed herd: no two evaders closer than 0.04 (seed 0's plain draw has a pair 0.006 apart)
    gaps = np.linalg.norm(evaders[:, None] - evaders[None, :], axis=-1)[np.triu_indices(16, 1)]
    assert gaps.min() >= 0.04
    # drawn in order by rejection: the first evader is the plain draw's first
    u = np.random.default_rng(0).uniform(size=(16, 2))
    np.testing.assert_array_equal(evaders[0], -0.2 + 0.4 * u[0])
    # the same herd in every 16-evader problem
    for alias in ("fig15", "fig17", "fig18", "fig19"):
        np.testing.assert_array_equal(catalog.get(alias).positions()[1], evaders)


def test_the_paper_data():
    fig3 = catalog.get("fig3")
    assert fig3["schedule"] == {"kind": "off-bang-off", "final_time": 13.0421, "kappa_p": 1.0, "kappa_c": 1.0, "t_on": 2.0, "t_off": 9.256}
    assert fig3["objective"]["target"] == [-1.0, 1.0] and fig3.initial_state()[:2].tolist() == [-3.0, 0.0]
    assert catalog.get("fig5")["schedule"]["kappa_c"] == 0.9094
    esc = catalog.get("fig5-escobedo")
    assert esc["model"]["kernels"] == "escobedo-2016" and esc["schedule"]["kappa_c"] == 1.5662 and esc["schedule"]["final_time"] == 5.1727
    for alias, delta, bounds in (("fig6", 0.0, [0.5, 12.0]), ("fig7", 0.01, [0.5, 12.0]), ("fig8a", 0.0, [0.5, 15.0]), ("fig8b", 0.01, [0.5, 15.0])):
        spec = catalog.get(alias)
        assert spec["objective"]["delta_running"] == 0.001 and spec["objective"]["delta_time"] == delta and spec["horizon"]["bounds"] == bounds
    assert catalog.get("fig9a")["objective"]["target"] == [0.0, -3.0]
    assert [catalog.get(a)["objective"]["delta_time"] for a in ("fig10a", "fig10b")] == [0.0, 0.1]
    assert catalog.get("fig10a")["objective"]["target"] == [2.0, 0.0]
    for alias, delta, tf in (("fig11", 0.01, 60.0), ("fig12", 0.01, 60.0), ("fig13", 0.1, 40.0), ("fig14", 0.1, 40.0), ("fig15", 0.1, 40.0)):
        spec = catalog.get(alias)
        assert spec["model"]["friction"] == 10.0 and spec["objective"]["target"] == [1.0, 1.0]
        assert spec["objective"]["delta_running"] == spec["objective"]["delta_state"] == delta and spec.problem().final_time == tf
    assert catalog.get("fig14")["model"]["flocking"] and not catalog.get("fig15")["model"]["flocking"]
    assert catalog.get("fig18")["schedule"]["release"] == [0.3, 0.27] and "release" not in catalog.get("fig17")["schedule"]
    fig19 = catalog.get("fig19")
    assert fig19["agents"]["drivers"] == [[-1.0, 0.0], [-1.0, -2.0], [0.0, -1.0]] and fig19["schedule"]["final_time"] == 25.0
    fig16b = catalog.get("fig16b")
    assert fig16b["agents"]["drivers"] == catalog.get("fig8a")["agents"]["drivers"] and fig16b["schedule"]["gain"] == 3.0
    assert catalog.get("fig4").waypoints.tolist() == [[3, 3], [4.5, 5], [6, 1], [9, 3], [7.5, 5], [6, 7]]


def test_paper_numbers():
    assert set(PAPER_NUMBERS) <= set(ALIASES)
    assert PAPER_NUMBERS["fig7"] == {"final_time": 6.9884, "running_unweighted": 6.9923}
    assert PAPER_NUMBERS["fig3"] == {"t_off": 9.256, "final_time": 13.0421}
    assert PAPER_NUMBERS["fig11"]["final_error"] == 0.12362 and PAPER_NUMBERS["fig16a"]["final_time"] == 7.582
    assert PAPER_NUMBERS["fig13-sum"] == PAPER_NUMBERS["fig13"]


def test_fig13_sum_is_fig13_with_summed_driver_terms_on_a_finer_grid():
    plain, summed = catalog.get("fig13"), catalog.get("fig13-sum")
    assert plain["objective"]["driver_terms"] == "mean" and summed["objective"]["driver_terms"] == "sum"
    assert {**summed["objective"], "driver_terms": "mean"} == plain["objective"]
    assert summed["agents"] == plain["agents"] and summed["model"] == plain["model"] and summed["horizon"] == plain["horizon"]
    assert summed["method"] == {**plain["method"], "intervals": 200} and summed["warm_start"] == plain["warm_start"]


def test_fig9_hand_warm_start_is_symmetric_and_plausible():
    spec = catalog.get("fig9a")
    ws = spec["warm_start"]
    kc = np.array(ws["kappa_c"])
    np.testing.assert_array_equal(kc[0], -kc[1])
    # simulated (not solved), the guess brings the evader near (0, -3) at its final time
    problem = spec.problem()
    traj = simulate(problem.model, problem.x0, PiecewiseSchedule(ws["times"], ws["kappa_p"], ws["kappa_c"]), ws["times"][-1], samples=51)
    assert np.linalg.norm(traj.evader_positions()[-1, 0] - problem.target) < 0.01


def test_the_notes_are_one_paragraph_per_experiment():
    """results/README.md's notes, read from problems/notes/<alias>.md: one paragraph each (wrapped lines joined by one
    space), every placeholder naming an experiment; fig13-sum's cites its printed cost, fig5-caption's points to fig5."""
    from problems.app.results_notes import PLACEHOLDER

    notes = catalog.notes()
    assert list(notes) == [a for a in ALIASES if a in notes] and len(notes) >= 20
    folder = Path(catalog.__file__).parent / catalog.NOTES_FOLDER
    for alias, text in notes.items():
        lines = (folder / f"{alias}.md").read_text(encoding="utf-8").splitlines()
        assert text == " ".join(lines) and "\n" not in text and "  " not in text
        assert all(len(line) <= 100 for line in lines), alias  # prose, wrapped
        assert {m.group(1) for m in PLACEHOLDER.finditer(text)} <= set(ALIASES), alias
    assert "{fig13-sum.readings.printed_cost.total" in notes["fig13"] and notes["fig5-caption"].endswith("(see fig5).")


def test_the_closed_loop_comparisons_are_named_but_are_not_problems():
    rows = catalog.comparisons()
    assert [r["alias"] for r in rows] == list(catalog.COMPARISONS) == ["fig12-mpc", "fig16a-mpc", "fig18-mpc", "gate-mpc"]
    assert all(r["kind"] == "comparison" and r["size"] == SIZE.get(r["base"], "1x1") for r in rows)
    for name, c in catalog.COMPARISONS.items():
        assert c.base in ALIASES and c.against in ("open loop", "feedback")
        with pytest.raises(UnknownProblemError, match=rf"{name} is a closed-loop comparison .*`gbr compare {name}` runs it; `gbr show {c.base}`"):
            catalog.get(name)
    with pytest.raises(UnknownProblemError, match=r"did you mean fig12-mpc"):
        catalog.get("fig12-mcp")


def _numbers(obj, out):
    """Every number of a nested document (booleans are not numbers)."""
    if isinstance(obj, dict):
        for v in obj.values():
            _numbers(v, out)
    elif isinstance(obj, (list, tuple)):
        for v in obj:
            _numbers(v, out)
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        out.add(float(obj))
    return out


# A number as a description writes one: not inside a name (escobedo-2016), not a size (2x1) nor an index (psi_e, d1).
_NUMBER = re.compile(r"(?<![\w.])(?<!\w-)-?\d+(?:\.\d+)?(?:e-?\d+)?(?![\w.]*[a-zA-Z(])")


def test_the_description_check_sees_the_numbers_a_description_writes():
    found = [m.group() for m in _NUMBER.finditer("2x1, u_d = (-3, +-0.5), t_f free in [0.5, 15], ko-zuazua-2020, psi_e, d1, first pass at t = 18.6, 1e-7")]
    assert found == ["-3", "-0.5", "0.5", "15", "18.6", "1e-7"]


@pytest.mark.parametrize("alias", ALIASES)
def test_a_description_quotes_no_number_but_the_set_up_and_the_papers(alias):
    """A catalogue description holds the set-up and the paper's numbers, never a result typed by hand (results change; a
    description would not): each number it quotes is a value of the problem's own file, one of the paper's numbers
    (PAPER_NUMBERS, PAPER_RADIUS_FIRST_PASS), or a number of the paper's own set-up it names (a default the file writes)."""
    spec = catalog.get(alias)
    allowed = _numbers(spec.to_dict() | {"description": None}, set()) | _numbers(catalog.PAPER_NUMBERS, set())
    allowed |= _numbers(catalog.PAPER_RADIUS_FIRST_PASS, set())
    text = (spec.description or "").replace("^2", "")
    stray = [m.group() for m in _NUMBER.finditer(text) if not any(abs(abs(float(m.group())) - abs(v)) <= 1e-9 * max(1.0, abs(v)) for v in allowed)]
    assert not stray, f"{alias}: {stray} in {spec.description!r}"
