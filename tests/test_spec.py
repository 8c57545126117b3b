"""Problem files: every class of bad input refused by name, defaults, round trips, builders, the TOML writer."""

from __future__ import annotations

import copy
import math
import tomllib

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis import strategies as st

from ocp import (
    BarycenterWarmStart,
    ConstantWarmStart,
    DirectCollocation,
    FeedbackWarmStart,
    GuidanceProblem,
    MultipleShooting,
    NoWarmStart,
    OffBangOffWarmStart,
    PiecewiseWarmStart,
    SolutionWarmStart,
    StabilizationProblem,
)
from models import ConstantSchedule, FeedbackSchedule, OffBangOffSchedule, PiecewiseSchedule
from problems import catalog
from ocp.problem import DRIVER_TERMS
from problems.schema import ProblemFileError
from problems.spec import ProblemSpec
from problems.tomlfile import dumps, from_dict, load, parse

MINIMAL = """
name = "tiny"
[agents]
drivers = [[-3.0, 0.0]]
evaders = [[0.0, 0.0]]
[objective]
target = [-1.0, 1.0]
"""


def base() -> dict:
    """A valid guidance problem with every table."""
    return {
        "name": "case",
        "description": "a test case",
        "figure": "fig7",
        "model": {"kernels": "ko-zuazua-2020", "friction": 2.0, "flocking": True},
        "agents": {"drivers": [[-3.0, 0.0]], "evaders": [[0.0, 0.0]]},
        "objective": {"kind": "guidance", "target": [-1.0, 1.0], "delta_running": 0.001, "delta_time": 0.01},
        "horizon": {"final_time": "free", "bounds": [0.5, 12.0]},
        "controls": {"pursuit": [0.0, 1.0], "circumvention": [-5.0, 5.0]},
        "warm_start": {"kind": "constant", "kappa_c": 1.0, "final_time": 8.0},
        "method": {"transcription": "collocation", "intervals": 100},
        "solver": {"max_iter": 100, "tol": 1e-8, "options": {"mu_strategy": "adaptive"}},
    }


def with_(doc: dict, path: str, value=None, delete=False) -> dict:
    """Copy of ``doc`` with the dotted ``path`` set to ``value`` (or deleted)."""
    doc = copy.deepcopy(doc)
    *head, last = path.split(".")
    node = doc
    for key in head:
        node = node.setdefault(key, {})
    if delete:
        del node[last]
    else:
        node[last] = value
    return doc


SCHEDULE = {"kind": "off-bang-off", "final_time": 13.0, "t_on": 2.0, "t_off": 9.0}

BAD = [
    # unknown keys, with suggestions
    (with_(base(), "objectiv", {}), r"unknown key objectiv; did you mean objective\?"),
    (with_(base(), "objective.delta_tme", 0.1), r"objective\.delta_tme; did you mean objective\.delta_time\?"),
    (with_(base(), "method.intevals", 10), r"did you mean method\.intervals"),
    (with_(base(), "agents.evaders", {"uniform": [[-0.2, 0.2], [-0.2, 0.2]], "count": 4, "sed": 1}), r"agents\.evaders\.sed; did you mean agents\.evaders\.seed"),
    (with_(base(), "warm_start.t_off", 3.0), r"warm_start\.t_off is not a key of warm_start\.kind = \"constant\".*off-bang-off"),
    (with_(with_(base(), "objective.kind", "stabilization"), "horizon.final_time", 40.0), r"objective\.delta_time is not a key of objective\.kind = \"stabilization\""),
    (with_(base(), "schedule", dict(SCHEDULE, target=[1.0, 1.0])), r"schedule\.target.*objective\.target"),
    # wrong types
    (with_(base(), "objective.delta_time", "0.01"), r"objective\.delta_time = \"0\.01\" is a string; give a number"),
    (with_(base(), "objective.delta_running", True), r"objective\.delta_running = true is a boolean"),
    (with_(base(), "method.intervals", 100.0), r"method\.intervals = 100\.0 is a number; give an integer"),
    (with_(base(), "model.flocking", 1), r"model\.flocking = 1 is a number; give true or false"),
    (with_(base(), "model", 5), r"model = 5 is a number; \[model\] must be a table"),
    (with_(base(), "horizon.final_time", "fre"), r"horizon\.final_time = \"fre\".*\"free\""),
    (with_(base(), "solver.options", {"x": [1, 2]}), r"solver\.options\.x"),
    # IPOPT's own names, types and ranges, checked before anything is built
    (with_(base(), "solver.options", {"max_itr": 3}), r"solver\.options\.max_itr is not an IPOPT option; did you mean max_iter"),
    (with_(base(), "solver.options", {"bogus_ipopt_option": 1}), r"solver\.options\.bogus_ipopt_option is not an IPOPT option"),
    (with_(base(), "solver.options", {"max_iter": "lots"}), r"solver\.options\.max_iter = 'lots': IPOPT's max_iter is an integer"),
    (with_(base(), "solver.options", {"max_iter": 2.5}), r"solver\.options\.max_iter = 2\.5: IPOPT's max_iter is an integer"),
    (with_(base(), "solver.options", {"tol": "small"}), r"solver\.options\.tol = 'small': IPOPT's tol is a number"),
    (with_(base(), "solver.options", {"mu_strategy": "adaptiv"}), r"solver\.options\.mu_strategy = 'adaptiv' is refused by IPOPT: use one of monotone, adaptive"),
    (with_(base(), "solver.options", {"mumps_pivot_order": 9}), r"solver\.options\.mumps_pivot_order = 9 is refused by IPOPT: its range is 0 <= \(7\) <= 7"),
    (with_(base(), "solver.options", {"warm_start_init_point": True}), r"warm_start_init_point = True: IPOPT's warm_start_init_point is a string"),
    (with_(base(), "name", "a/b"), r"name = \"a/b\""),
    (with_(base(), "name", 3), r"name = 3 is a number; give a string"),
    # wrong lengths
    (with_(base(), "agents.drivers", [[-3.0, 0.0, 1.0]]), r"agents\.drivers\[0\] = \[-3\.0, 0\.0, 1\.0\] is not a point"),
    (with_(base(), "agents.drivers", [-3.0, 0.0]), r"agents\.drivers = \[-3\.0, 0\.0\] is a single pair"),
    (with_(base(), "agents.driver_velocities", [[0.0, 0.0], [0.0, 0.0]]), r"agents\.driver_velocities.*has 2 pairs; give 1"),
    (with_(base(), "agents.evader_velocities", []), r"agents\.evader_velocities.*empty"),
    (with_(base(), "objective.target", [1.0]), r"objective\.target = \[1\.0\] is not a point"),
    (with_(base(), "horizon.bounds", []), r"horizon\.bounds = \[\] is not an interval"),
    (with_(base(), "model.friction", {"drivers": [2.0, 2.0], "evaders": 2.0}), r"model\.friction\.drivers.*has 2 values; give one number or 1"),
    # non-finite numbers
    (with_(base(), "objective.delta_time", math.nan), r"objective\.delta_time = nan is not finite"),
    (with_(base(), "horizon.bounds", [0.5, math.inf]), r"horizon\.bounds\[1\] = inf is not finite"),
    (with_(base(), "agents.evaders", [[math.nan, 0.0]]), r"agents\.evaders\[0\]\[0\] = nan"),
    # inverted or empty bounds
    (with_(base(), "horizon.bounds", [12.0, 0.5]), r"horizon\.bounds = \[12\.0, 0\.5\] is inverted"),
    (with_(base(), "horizon.bounds", [0.0, 12.0]), r"horizon\.bounds.*lower bound > 0"),
    (with_(base(), "controls.circumvention", [5.0, -5.0]), r"controls\.circumvention.*inverted"),
    (with_(base(), "agents.evaders", {"uniform": [[0.2, -0.2], [-0.2, 0.2]], "count": 4}), r"agents\.evaders\.uniform\[0\].*inverted"),
    (with_(base(), "agents.evaders", {"uniform": [[0.2, 0.2], [-0.2, 0.2]], "count": 4}), r"agents\.evaders\.uniform\[0\].*empty"),
    # t_f bounds that exclude the warm start's final time
    (with_(base(), "warm_start.final_time", 20.0), r"warm_start\.final_time = 20\.0 is outside horizon\.bounds = \[0\.5, 12\.0\]"),
    (with_(base(), "warm_start", {"kind": "piecewise", "times": [0.0, 5.0, 14.0], "kappa_p": [1.0, 1.0], "kappa_c": [1.0, 0.0]}), r"warm_start\.times ends at 14\.0.*outside horizon\.bounds"),
    (with_(base(), "warm_start", {"kind": "feedback", "final_time": 0.2}), r"warm_start\.final_time = 0\.2 is outside"),
    (with_(base(), "warm_start", {"kind": "off-bang-off", "t_on": 12.0}), r"warm_start\.t_on = 12\.0 is not before"),
    (with_(base(), "warm_start", {"kind": "off-bang-off", "t_on": 3.0, "t_off": 2.0}), r"warm_start\.t_off = 2\.0 is before warm_start\.t_on"),
    # coincident agents
    (with_(base(), "agents.drivers", [[0.0, 0.0]]), r"agents\.drivers\[0\] = \[0\.0, 0\.0\] is on evader 1: f_e is singular"),
    (with_(base(), "agents.drivers", [[1e-12, 0.0]]), r"agents\.drivers\[0\] = \[1e-12, 0\.0\] is on evader 1: f_e is singular where they meet, closer than 1e-09 \(1e-12 apart\)"),
    (with_(base(), "agents.drivers", [[-3.0, 0.0], [-3.0, 0.0]]), r"agents\.drivers\[0\] and agents\.drivers\[1\] coincide"),
    (with_(base(), "agents.evaders", [[0.0, 0.0], [0.0, 0.0]]), r"agents\.evaders: evaders 1 and 2 coincide"),
    # negative friction, zero agents, negative weights
    (with_(base(), "model.friction", -1.0), r"model\.friction = -1\.0 is negative"),
    (with_(base(), "model.friction", {"drivers": 2.0, "evaders": [-2.0]}), r"model\.friction\.evaders\[0\] = -2\.0 is negative"),
    (with_(base(), "model.friction", [2.0, 2.0]), r"model\.friction = \[2\.0, 2\.0\] is an array"),
    (with_(base(), "agents.drivers", []), r"agents\.drivers = \[\] is empty: give at least one driver"),
    (with_(base(), "agents.evaders", []), r"agents\.evaders = \[\] is empty: give at least one evader"),
    (with_(base(), "agents.evaders", {"uniform": [[-0.2, 0.2], [-0.2, 0.2]], "count": 0}), r"agents\.evaders\.count = 0 must be an integer >= 1"),
    (with_(base(), "agents.evaders", {"uniform": [[-0.2, 0.2], [-0.2, 0.2]], "count": 4, "seed": -1}), r"agents\.evaders\.seed = -1"),
    (with_(base(), "objective.delta_running", -0.001), r"objective\.delta_running = -0\.001 is negative"),
    (with_(base(), "objective.delta_time", -1), r"objective\.delta_time = -1 is negative"),
    (with_(base(), "objective.reach_tolerance", 0.0), r"objective\.reach_tolerance = 0\.0 must be > 0"),
    (with_(base(), "objective.driver_terms", "summed"), r"objective\.driver_terms = \"summed\" is unknown; did you mean \"sum\"\? use one of \"mean\", \"sum\""),
    (with_(base(), "objective.driver_terms", 1), r"objective\.driver_terms = 1 is a number; give one of \"mean\", \"sum\""),
    (with_(base(), "objective", {"kind": "waypoints", "waypoints": [[1.0, 1.0]], "driver_terms": "sum"}), r"objective\.driver_terms"),
    # unknown names
    (with_(base(), "model.kernels", "ko-zuazua"), r"model\.kernels = \"ko-zuazua\" is unknown; did you mean \"ko-zuazua-2020\""),
    (with_(base(), "objective.kind", "guidence"), r"objective\.kind = \"guidence\" is unknown; did you mean \"guidance\""),
    (with_(base(), "method.transcription", "multiple-shoting"), r"method\.transcription.*did you mean \"multiple-shooting\""),
    (with_(base(), "method.scheme", "gauss"), r"method\.scheme = \"gauss\" is unknown"),
    (with_(base(), "method.integrator", "rk45"), r"method\.integrator"),
    (with_(base(), "warm_start.kind", "constnat"), r"warm_start\.kind.*did you mean \"constant\""),
    (with_(base(), "schedule", dict(SCHEDULE, kind="bang")), r"schedule\.kind = \"bang\" is unknown"),
    # missing pieces
    ({k: v for k, v in base().items() if k not in ("objective", "warm_start", "horizon")}, r"objective and schedule are both missing"),
    (with_(base(), "agents", delete=True), r"\[agents\] is missing"),
    (with_(base(), "agents.drivers", delete=True), r"agents\.drivers is missing"),
    (with_(base(), "objective.target", delete=True), r"objective\.target is missing"),
    (with_(base(), "name", delete=True), r"name is missing"),
    (with_(with_(base(), "objective", {"kind": "stabilisation", "target": [1.0, 1.0]}), "horizon", delete=True), r"horizon\.final_time is missing: stabilization has a fixed horizon"),
    (with_(with_(base(), "objective", {"kind": "stabilization", "target": [1.0, 1.0]}), "horizon", {"final_time": "free"}), r"horizon\.final_time = \"free\" cannot be free for stabilization"),
    (with_(base(), "objective", {"kind": "waypoints"}), r"objective\.waypoints is missing"),
    (with_(base(), "warm_start", {"kind": "solution"}), r"warm_start\.path is missing"),
    # other tables
    (with_(base(), "method.intervals", 0), r"method\.intervals = 0 must be an integer >= 1"),
    (with_(base(), "method.degree", 12), r"method\.degree = 12 must be an integer <= 9"),
    (with_(base(), "solver.tol", 0.0), r"solver\.tol = 0\.0 must be > 0"),
    (with_(base(), "solver.max_iter", -1), r"solver\.max_iter = -1"),
    (with_(base(), "method.form", "second"), r"method\.form = \"second\" is unknown; did you mean \"second-order\""),
    (with_(base(), "method.start_grading", "automatic"), r"method\.start_grading = \"automatic\".*give \"auto\" or an integer"),
    (with_(base(), "method.start_grading", 31), r"method\.start_grading = 31 must be an integer <= 30"),
    (with_(base(), "solver.hessian", "lbfgs"), r"solver\.hessian = \"lbfgs\" is unknown"),
    (with_(base(), "solver.derivatives", "ad"), r"solver\.derivatives = \"ad\" is unknown"),
    (with_(base(), "solver.parallel", 0), r"solver\.parallel = 0 must be an integer >= 1"),
    (with_(base(), "solver.jit", 1), r"solver\.jit = 1 is a number; give true or false"),
    (with_(base(), "warm_start", {"kind": "barycenter", "intervals": 0}), r"warm_start\.intervals = 0 must be an integer >= 1"),
    (with_(base(), "warm_start", {"kind": "barycenter", "representatives": 0}), r"warm_start\.representatives = 0 must be an integer >= 1"),
    (with_(base(), "warm_start", {"kind": "barycenter", "representatives": 2}), r"warm_start\.representatives = 2 is not fewer than the herd's 1 evaders; give fewer"),
    (with_(base(), "warm_start", {"kind": "feedback", "release": [0.27, 0.3]}), r"warm_start\.release = \[0\.27, 0\.3\] must be \[upper, lower\]"),
    (with_(base(), "warm_start", {"kind": "piecewise", "times": [0.0, 5.0], "kappa_p": [1.0, 1.0], "kappa_c": [0.0]}), r"warm_start\.kappa_p = \[1\.0, 1\.0\] has 2 values; give 1"),
    (with_(base(), "warm_start", {"kind": "piecewise", "times": [1.0, 5.0], "kappa_p": [1.0], "kappa_c": [0.0]}), r"warm_start\.times.*must start at 0"),
    (with_(base(), "warm_start", {"kind": "piecewise", "times": [0.0, 5.0, 5.0], "kappa_p": [1.0, 1.0], "kappa_c": [0.0, 0.0]}), r"warm_start\.times.*strictly increasing"),
    (with_(base(), "warm_start.kappa_c", [1.0, 2.0]), r"warm_start\.kappa_c = \[1\.0, 2\.0\] has 2 values; give one number or 1"),
    (with_(base(), "warm_start", {"kind": "constant", "signs": [1, -1]}), r"warm_start\.signs = \[1, -1\] has 2 values; give 1 \(\+1 or -1"),
    (with_(base(), "warm_start", {"kind": "constant", "signs": [0.5]}), r"warm_start\.signs = \[0\.5\] must each be \+1 or -1"),
    (with_(base(), "warm_start", {"kind": "constant", "signs": [1], "kappa_c": 0.5}), r"warm_start\.signs multiply a fitted kappa_c; remove kappa_c"),
    (with_(base(), "schedule", dict(SCHEDULE, t_off=1.0)), r"schedule\.t_off = 1\.0 is before schedule\.t_on"),
    (with_(base(), "schedule", dict(SCHEDULE, t_off=20.0)), r"schedule\.t_off = 20\.0 is after schedule\.final_time"),
    (with_(base(), "schedule", {"kind": "constant"}), r"schedule\.final_time is missing"),
    (with_(base(), "schedule", {"kind": "feedback", "final_time": 10.0, "release": [0.3, 0.3]}), r"schedule\.release"),
    (with_(base(), "schedule", {"kind": "piecewise", "times": [0.0, 1.0], "kappa_p": [[1.0], [1.0]], "kappa_c": [[0.0]]}), r"schedule\.kappa_p.*has 2 rows"),
    (with_(base(), "schedule", {"final_time": 3.0}), r"schedule\.kind is missing"),
    ({k: v for k, v in base().items() if k not in ("objective", "horizon", "warm_start")} | {"schedule": {"kind": "feedback", "final_time": 10.0}},
     r"schedule\.kind = \"feedback\" steers to objective\.target"),
    ({k: v for k, v in base().items() if k not in ("objective", "horizon")} | {"schedule": SCHEDULE}, r"\[warm_start\] needs an \[objective\]"),
]


@pytest.mark.parametrize("doc, match", BAD, ids=[m[:40] for _, m in BAD])
def test_bad_input_is_refused_by_key(doc, match):
    with pytest.raises(ProblemFileError, match=match):
        from_dict(doc)


def test_bad_input_through_toml_text_too():
    # TOML allows nan and inf; the message names the key and the source.
    text = MINIMAL + "delta_time = nan\n"
    with pytest.raises(ProblemFileError, match=r"^case\.toml: objective\.delta_time = nan is not finite"):
        parse(text, source="case.toml")
    with pytest.raises(ProblemFileError, match=r"horizon\.bounds\[0\] = -inf"):
        parse(MINIMAL + "[horizon]\nbounds = [-inf, 3.0]\n")


def test_toml_syntax_error_has_line_info():
    with pytest.raises(ProblemFileError, match=r"not valid TOML: .*line 3"):
        parse('name = "x"\n[agents]\ndrivers = [[1.0, 2.0]] x\n')


def test_errors_are_one_line_value_errors_with_key(tmp_path):
    with pytest.raises(ValueError) as info:
        from_dict(with_(base(), "objective.delta_time", -1.0))
    err = info.value
    assert isinstance(err, ProblemFileError) and err.key == "objective.delta_time"
    assert "\n" not in str(err)
    with pytest.raises(ProblemFileError, match="no such problem file"):
        load(tmp_path / "missing.toml")
    (tmp_path / "latin1.toml").write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(ProblemFileError, match="UTF-8"):
        load(tmp_path / "latin1.toml")


def test_unknown_key_without_close_match_lists_the_accepted_keys():
    with pytest.raises(ProblemFileError, match=r"unknown key controls\.zzz; \[controls\] accepts pursuit, circumvention"):
        from_dict(with_(base(), "controls.zzz", 1))


def test_coincident_evaders_allowed_without_flocking():
    doc = with_(with_(base(), "agents.evaders", [[0.0, 0.0], [0.0, 0.0]]), "model.flocking", False)
    assert from_dict(doc).n_evaders == 2


# --------------------------------------------------------------------------- the stability-bound warning


def test_stability_bound_is_a_warning_not_an_error():
    # nu = 2, kappa_p = 1, gamma_m = 1: the bound is 2.
    at = from_dict(with_(base(), "warm_start.kappa_c", 2.0))
    assert len(at.warnings) == 1 and "stability bound" in at.warnings[0] and "warm_start.kappa_c" in at.warnings[0]
    assert from_dict(with_(base(), "warm_start.kappa_c", -2.5)).warnings  # |kappa_c| counts
    assert from_dict(with_(base(), "warm_start.kappa_c", 1.9)).warnings == []
    # escobedo-2016: gamma_m = 2, the bound is 2 sqrt(2) ~ 2.83
    assert from_dict(with_(with_(base(), "warm_start.kappa_c", 2.5), "model.kernels", "escobedo-2016")).warnings == []
    # the smallest friction sets nu
    low = with_(with_(base(), "warm_start.kappa_c", 1.5), "model.friction", {"drivers": 2.0, "evaders": [1.0]})
    assert from_dict(low).warnings
    # a fitted warm start (no kappa_c) has nothing to warn about
    assert from_dict(with_(base(), "warm_start", {"kind": "constant"})).warnings == []
    # warnings do not enter equality
    assert parse(dumps(at)) == at


# --------------------------------------------------------------------------- defaults and builders


def test_the_driver_terms_of_files_are_those_of_the_problems():
    # objective.driver_terms accepts exactly ocp.problem's values, and each reaches the problem
    for terms in DRIVER_TERMS:
        assert from_dict(with_(base(), "objective.driver_terms", terms)).problem().driver_terms == terms
    with pytest.raises(ProblemFileError, match=r"objective\.driver_terms.*" + ".*".join(f'"{t}"' for t in DRIVER_TERMS)):
        from_dict(with_(base(), "objective.driver_terms", "median"))
    from problems import schema

    assert schema.DRIVER_TERMS is DRIVER_TERMS  # one definition, ocp.problem's


def test_defaults_as_in_the_design():
    spec = parse(MINIMAL)
    assert spec.kind == "guidance" and spec.size == "1x1"
    assert spec["method"] == {"transcription": "collocation", "intervals": 100, "degree": 3, "scheme": "radau", "form": "second-order",
                              "substeps": 4, "integrator": "rk4", "start_grading": "auto"}
    assert spec["solver"] == {"max_iter": 3000, "tol": 1e-8, "hessian": "exact", "derivatives": "structured", "parallel": 1, "jit": False,
                              "verify_tolerance": 1e-3,
                              "options": {}}
    assert spec["controls"] == {"pursuit": [0.0, 1.0], "circumvention": [-5.0, 5.0]}
    assert spec["model"] == {"kernels": "ko-zuazua-2020", "friction": 2.0, "flocking": True}
    assert spec["objective"] == {"kind": "guidance", "target": [-1.0, 1.0], "delta_running": 0.001, "delta_time": 0.01, "driver_terms": "mean",
                                 "reach_tolerance": 0.05}
    assert spec["horizon"] is None and spec["warm_start"] is None and spec["schedule"] is None
    problem = spec.problem()
    assert isinstance(problem, GuidanceProblem) and problem.horizon.free and problem.horizon.bounds == (0.5, 30.0)
    assert problem.delta_running == 0.001 and problem.delta_time == 0.01 and problem.reach_tolerance == 0.05
    assert problem.driver_terms == "mean" and problem.driver_factor == 1.0 and problem.running_weight == 0.001
    assert isinstance(spec.method(), DirectCollocation) and spec.method().intervals == 100
    assert isinstance(spec.warm_start(), ConstantWarmStart)
    solver = spec.solver()
    assert solver.max_iter == 3000 and solver.tol == 1e-8 and not solver.verbose
    with pytest.raises(ProblemFileError, match=r"schedule"):
        spec.schedule()


def test_name_defaults_to_the_file_stem(tmp_path):
    path = tmp_path / "my-case.toml"
    path.write_text(MINIMAL.replace('name = "tiny"', ""))
    spec = load(path)
    assert spec.name == "my-case" and spec.base_dir == tmp_path


def test_stabilisation_spelling_and_problem():
    spec = parse(MINIMAL.replace("[objective]", '[objective]\nkind = "stabilisation"') + "[horizon]\nfinal_time = 60\n")
    assert spec.kind == "stabilization" and spec["objective"]["delta_state"] == 0.1 and spec["horizon"] == {"final_time": 60.0}
    problem = spec.problem()
    assert isinstance(problem, StabilizationProblem) and problem.final_time == 60.0


def test_new_method_and_solver_keys_reach_the_builders():
    doc = with_(with_(with_(base(), "method.form", "first-order"), "method.start_grading", 3), "solver.hessian", "limited-memory")
    doc = with_(with_(doc, "solver.parallel", 2), "warm_start", {"kind": "barycenter", "intervals": 10, "kappa_c": 0.5})
    spec = from_dict(doc)
    m = spec.method()
    assert m.form == "first-order" and m.start_grading == 3
    ms = spec.method(transcription="multiple-shooting")
    assert ms.start_grading == 3
    assert spec.method(form="second-order").form == "second-order"
    s = spec.solver()
    assert s.hessian == "limited-memory" and s.parallel == 2 and s.derivatives == "structured" and s.jit is False
    w = spec.warm_start()
    assert isinstance(w, BarycenterWarmStart) and w.intervals == 10 and w.kappa_c == 0.5 and w.representatives == 1
    assert parse(dumps(spec)) == spec
    herd = from_dict(with_(catalog.get("fig14").to_dict(), "warm_start.representatives", 4))
    assert herd.warm_start().representatives == 4 and parse(dumps(herd)) == herd
    # "auto" is stored as such and means None (chosen from the initial stiffness)
    assert from_dict(base()).method().start_grading is None


def test_method_and_solver_overrides():
    spec = from_dict(base())
    ms = spec.method(transcription="multiple-shooting", intervals=40, substeps=2)
    assert isinstance(ms, MultipleShooting) and (ms.intervals, ms.substeps, ms.integrator) == (40, 2, "rk4")
    dc = spec.method(degree=5, scheme="legendre")
    assert isinstance(dc, DirectCollocation) and (dc.intervals, dc.degree, dc.scheme) == (100, 5, "legendre")
    with pytest.raises(ProblemFileError, match=r"method\.intervals = 0"):
        spec.method(intervals=0)
    with pytest.raises(ProblemFileError, match=r"method\.transcription"):
        spec.method(transcription="shooting-star")
    solver = spec.solver(max_iter=7, verbose=True)
    assert solver.max_iter == 7 and solver.verbose and solver.options == {"mu_strategy": "adaptive"}
    assert spec.solver().max_iter == 100


def test_warm_start_kinds(tmp_path):
    doc = base()
    kinds = {
        "constant": ({"kind": "constant", "kappa_c": [1.0], "final_time": 8.0}, ConstantWarmStart),
        "off-bang-off": ({"kind": "off-bang-off", "t_on": 2.0, "t_off": 9.0, "final_time": 11.0}, OffBangOffWarmStart),
        "piecewise": ({"kind": "piecewise", "times": [0, 4, 10], "kappa_p": [[1, 1]], "kappa_c": [[1, 0]]}, PiecewiseWarmStart),
        "feedback": ({"kind": "feedback", "gain": 2.0, "release": [0.3, 0.27]}, FeedbackWarmStart),
        "none": ({"kind": "none"}, NoWarmStart),
    }
    for table, cls in kinds.values():
        ws = from_dict(with_(doc, "warm_start", table)).warm_start()
        assert isinstance(ws, cls)
    ws = from_dict(with_(doc, "warm_start", {"kind": "constant", "signs": [-1]})).warm_start()
    assert isinstance(ws, ConstantWarmStart) and ws.signs == (-1,) and ws.kappa_c is None
    ws = from_dict(with_(doc, "warm_start", kinds["feedback"][0])).warm_start()
    assert ws.release == (0.3, 0.27) and ws.gain == 2.0
    obo = from_dict(with_(doc, "warm_start", {"kind": "off-bang-off"})).warm_start()
    assert (obo.t_on, obo.kappa_c, obo.t_off, obo.final_time) == (2.0, 1.0, None, None)
    # a solution's path is relative to the problem file's folder
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "trajectory.csv").write_text("t\n0\n")
    problem_file = tmp_path / "case.toml"
    problem_file.write_text(dumps(with_(doc, "warm_start", {"kind": "solution", "path": "runs/trajectory.csv"})))
    ws = load(problem_file).warm_start()
    assert isinstance(ws, SolutionWarmStart) and ws.source == tmp_path / "runs" / "trajectory.csv"
    problem_file.write_text(dumps(with_(doc, "warm_start", {"kind": "solution", "path": "runs/missing.csv"})))
    with pytest.raises(ProblemFileError, match=r"warm_start\.path = \"runs/missing\.csv\": no such file"):
        load(problem_file).warm_start()


def test_schedule_kinds_and_spec_kind():
    sim = {k: v for k, v in base().items() if k not in ("objective", "horizon", "warm_start")}
    cases = [
        ({"kind": "constant", "final_time": 5.0, "kappa_c": 1.0}, ConstantSchedule, "simulation"),
        (SCHEDULE, OffBangOffSchedule, "simulation"),
        ({"kind": "piecewise", "times": [0.0, 10.0, 15.0], "kappa_p": [[1.0, 1.0]], "kappa_c": [[1.0, 0.0]]}, PiecewiseSchedule, "simulation"),
    ]
    for table, cls, kind in cases:
        spec = from_dict(sim | {"schedule": table})
        schedule, tf = spec.schedule()
        assert isinstance(schedule, cls) and spec.kind == kind and tf == table.get("final_time", 15.0)
    fb = from_dict(base() | {"schedule": {"kind": "feedback", "final_time": 12.0, "release": [0.3, 0.27]}})
    schedule, tf = fb.schedule()
    assert fb.kind == "feedback" and isinstance(schedule, FeedbackSchedule) and tf == 12.0
    assert schedule.law.gain == 3.0 and schedule.law.release == (0.3, 0.27) and tuple(schedule.law.target) == (-1.0, 1.0)
    with pytest.raises(ProblemFileError, match=r"objective: this problem \(simulation\) has no \[objective\]"):
        from_dict(sim | {"schedule": SCHEDULE}).problem()
    way_doc = with_(base(), "objective", {"kind": "waypoints", "waypoints": [[3.0, 3.0], [4.5, 5.0]]}) | {"warm_start": {"kind": "none"}}
    # a waypoints problem is transcribed like the others: base()'s collocation is kept; without [method], 30 intervals per
    # waypoint by multiple shooting
    assert from_dict(way_doc).method().name == "collocation"
    del way_doc["method"]
    way = from_dict(way_doc)
    assert way.kind == "waypoints" and way.waypoints.shape == (2, 2) and list(way.target) == [4.5, 5.0]
    assert way["method"]["transcription"] == "multiple-shooting" and way["method"]["intervals"] == 30
    assert from_dict(with_(way_doc, "method", {"intervals": 12}))["method"]["intervals"] == 12
    problem = way.problem()
    assert problem.kind == "waypoints" and problem.waypoints.tolist() == [[3.0, 3.0], [4.5, 5.0]]


def test_friction_per_agent_and_flocking():
    doc = with_(base(), "agents.evaders", [[0.0, 0.0], [0.0, 0.3]])
    doc = with_(doc, "model", {"friction": {"drivers": [3.0], "evaders": [1.0, 2.0]}, "flocking": False})
    model = from_dict(doc).model()
    assert model.driver_friction == (3.0,) and model.evader_friction == (1.0, 2.0) and model.flocking is False
    assert from_dict(doc).model() is not None
    spec = from_dict(doc)
    assert spec.model() is spec.model()  # built once


def test_initial_state_with_velocities_and_uniform_herd():
    doc = with_(base(), "agents.driver_velocities", [[1.0, 2.0]])
    x0 = from_dict(doc).initial_state()
    assert x0.tolist() == [-3.0, 0.0, 1.0, 2.0, 0.0, 0.0, 0.0, 0.0]
    herd = {"uniform": [[-0.2, 0.2], [1.0, 2.0]], "count": 5, "seed": 3}
    spec = from_dict(with_(base(), "agents.evaders", herd))
    u = np.random.default_rng(3).uniform(size=(5, 2))
    expected = np.column_stack([-0.2 + 0.4 * u[:, 0], 1.0 + 1.0 * u[:, 1]])
    np.testing.assert_array_equal(spec.positions()[1], expected)
    np.testing.assert_array_equal(spec.model().layout.evader_positions(spec.initial_state()), expected)
    assert spec["agents"]["evaders"] == herd  # the file keeps the recipe, not the draw


# --------------------------------------------------------------------------- writing


def test_round_trip_of_a_full_spec():
    doc = base() | {"schedule": {"kind": "feedback", "final_time": 12.0, "release": [0.3, 0.27]}}
    doc = with_(doc, "model.friction", {"drivers": [2.0], "evaders": 1.5})
    doc = with_(doc, "agents.evaders", {"uniform": [[-0.2, 0.2], [-0.2, 0.2]], "count": 16, "seed": 0})
    doc["description"] = 'quotes " and \\ backslash, tab\t, newline\n, unicode κ_c, DEL \x7f'
    doc["solver"]["options"] = {"ipopt.mu_strategy": "adaptive", "acceptable_tol": 1e-6, "max_cpu_time": 60, "warm_start_init_point": "yes"}
    spec = from_dict(doc)
    text = dumps(spec)
    assert "[model.friction]" in text and "evaders = { uniform = " in text and '"ipopt.mu_strategy" = "adaptive"' in text
    again = parse(text)
    assert again == spec and again.description == doc["description"]
    assert dumps(again) == text


def test_dumps_then_load_from_a_file(tmp_path):
    spec = parse(MINIMAL)
    (tmp_path / "p.toml").write_text(dumps(spec), encoding="utf-8")
    assert load(tmp_path / "p.toml") == spec


def test_equality_ignores_source():
    assert parse(MINIMAL, source="a.toml") == parse(MINIMAL, source="b.toml")
    assert parse(MINIMAL) != parse(MINIMAL.replace("-1.0, 1.0", "-1.0, 2.0"))


# --------------------------------------------------------------------------- property tests

SCALARS = st.one_of(
    st.integers(-10**6, 10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=6),
    st.booleans(),
)
KEYS = st.text(min_size=1, max_size=8)
VALUES = st.recursive(SCALARS, lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(KEYS, inner, max_size=3)), max_leaves=8)


def _paths(node, prefix=()):
    """Every path (tuple of keys / indices) into a nested dict/list document."""
    out = []
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else []
    for k, v in items:
        out.append(prefix + (k,))
        out += _paths(v, prefix + (k,))
    return out


def _parent(doc, path):
    node = doc
    for k in path[:-1]:
        node = node[k]
    return node


def _typo(key: str, i: int) -> str:
    i = i % (len(key) + 1)
    return key[:i] + "x" + key[i + 1:] if i < len(key) else key + "s"


@st.composite
def mutated_documents(draw):
    alias = draw(st.sampled_from(catalog.aliases()))
    doc = catalog.get(alias).to_dict()
    for _ in range(draw(st.integers(0, 3))):
        paths = _paths(doc)
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent, last = _parent(doc, path), path[-1]
        op = draw(st.sampled_from(["drop", "replace", "typo", "nan", "invert", "negate", "scale"]))
        value = parent[last]
        if op == "drop":
            del parent[last]
        elif op == "replace":
            parent[last] = draw(VALUES)
        elif op == "typo" and isinstance(parent, dict):
            parent[_typo(last, draw(st.integers(0, 10)))] = parent.pop(last)
        elif op == "nan":
            parent[last] = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
        elif op == "invert" and isinstance(value, list):
            parent[last] = value[::-1]
        elif op == "negate" and isinstance(value, (int, float)) and not isinstance(value, bool):
            parent[last] = -value
        elif op == "scale" and isinstance(value, (int, float)) and not isinstance(value, bool):
            parent[last] = value * draw(st.sampled_from([0, 1e-12, 0.5, 2, 1e6]))
    return doc


DOCUMENTS = [base()] + [catalog.get(alias).to_dict() for alias in catalog.aliases()]
TABLE_CHOICES = {key: [doc[key] for doc in DOCUMENTS if key in doc] for key in dict.fromkeys(k for doc in DOCUMENTS for k in doc)}


@st.composite
def composed_documents(draw):
    """A catalogue problem with some of its tables another problem's, and now and then one key left out, one given an
    arbitrary value (VALUES) or one added: documents in the file format's words, of which many parse and some do not."""
    doc = copy.deepcopy(draw(st.sampled_from(DOCUMENTS)))
    for key in draw(st.lists(st.sampled_from(list(TABLE_CHOICES)), unique=True)):
        doc[key] = copy.deepcopy(draw(st.sampled_from(TABLE_CHOICES[key])))  # another problem's (or its own)
    how = draw(st.sampled_from(["none", "none", "drop", "junk", "add"]))
    key = draw(st.sampled_from(sorted(doc)))
    if how == "drop":
        del doc[key]
    elif how == "junk":
        doc[key] = draw(VALUES)
    elif how == "add":
        doc[draw(KEYS)] = draw(VALUES)
    return doc


# (document, composed): arbitrary dictionaries, which almost never parse, and composed documents, of which about 40% do
ARBITRARY_DOCUMENTS = st.one_of(st.dictionaries(KEYS, VALUES, max_size=5).map(lambda d: (d, False)),
                                composed_documents().map(lambda d: (d, True)))


def _within(given, kept) -> bool:
    """Every value of the document ``given`` is in ``kept`` (the spec's document, which adds the defaults)."""
    if isinstance(given, dict):
        return isinstance(kept, dict) and all(k in kept and _within(v, kept[k]) for k, v in given.items())
    return given == kept


def _use(spec: ProblemSpec):
    """Every builder that does not solve or simulate."""
    spec.model(), spec.initial_state(), spec.method(), spec.solver()
    if spec["objective"] is not None and spec["objective"]["kind"] != "waypoints":
        spec.problem()
    if spec["warm_start"] is not None and spec["warm_start"]["kind"] != "solution":
        spec.warm_start()
    if spec["schedule"] is not None:
        spec.schedule()
    assert parse(dumps(spec)) == spec


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_documents(), st.booleans())
def test_mutated_files_raise_only_problem_file_errors(doc, through_text):
    try:
        spec = parse(dumps(doc)) if through_text else from_dict(doc)
    except ProblemFileError as exc:
        assert "\n" not in str(exc)
        return
    _use(spec)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(ARBITRARY_DOCUMENTS)
def test_arbitrary_documents_raise_only_problem_file_errors(drawn):
    doc, composed = drawn
    try:
        spec = parse(dumps(doc))
    except ProblemFileError as exc:
        assert "\n" not in str(exc)
        return
    _use(spec)
    # what the document gave is what the spec has (catalogue values are in their canonical spelling)
    assert not composed or _within(doc, spec.to_dict())
    assert spec.name == doc["name"] and spec.n_drivers == len(doc["agents"]["drivers"])


def test_arbitrary_documents_reach_both_branches():
    """The property test above is only as good as its draws: some of them parse (so that _use runs), some are refused."""
    parsed = []

    @seed(0)
    @settings(max_examples=50, deadline=None, database=None, phases=[Phase.generate])
    @given(ARBITRARY_DOCUMENTS)
    def outcome(drawn):
        try:
            parse(dumps(drawn[0]))
            parsed.append(True)
        except ProblemFileError:
            parsed.append(False)

    outcome()
    assert len(parsed) == 50 and 0 < sum(parsed) < 50


def _no_nan(v):
    if isinstance(v, float):
        return not math.isnan(v)
    if isinstance(v, list):
        return all(_no_nan(x) for x in v)
    if isinstance(v, dict):
        return all(_no_nan(x) for x in v.values())
    return True


@settings(max_examples=100, deadline=None)
@given(st.dictionaries(KEYS, VALUES, max_size=5).filter(_no_nan))
def test_the_toml_writer_round_trips_through_tomllib(doc):
    assert tomllib.loads(dumps(doc)) == doc


# --------------------------------------------------------------------------- the herd draws, the defaults, ocp's parameters as keys


def test_the_herd_draw_order_is_a_contract():
    from problems.herd import evader_positions, uniform_herd

    # the numbers of gbr 1's draws: changing the draw order changes every seeded herd, every result and every sweep key
    plain = uniform_herd({"uniform": [[-1.0, 1.0], [0.0, 2.0]], "count": 3, "seed": 7})
    np.testing.assert_array_equal(plain, [[0.25019093320933394, 1.794427601939151], [0.551371380490387, 0.4504143799811837],
                                          [-0.39966743017754913, 1.7471068907925238]])
    apart = {"uniform": [[-0.2, 0.2], [-0.2, 0.2]], "count": 4, "seed": 3, "min_separation": 0.15}
    np.testing.assert_array_equal(uniform_herd(apart), [[-0.16574033314255027, -0.10527579736156012], [0.12050978608255875, 0.032864814425747124],
                                                        [-0.008379480743666401, -0.1361044341451686], [0.0951351149168641, 0.18250690193443941]])
    np.testing.assert_array_equal(evader_positions({"evaders": apart}), uniform_herd(apart))
    assert evader_positions({"evaders": [[1.0, 2.0]]}).tolist() == [[1.0, 2.0]]


def test_the_defaults_are_the_dataclasses():
    from models import HerdingModel
    from ocp.methods import DirectCollocation, MultipleShooting
    from ocp.mpc import DEFAULT_GUIDANCE_STEP
    from ocp.options import SolverOptions
    from ocp.problem import ControlBounds, Horizon, WaypointsProblem

    spec = parse(MINIMAL)
    m, c, s, o = spec["model"], spec["controls"], spec["solver"], spec["objective"]
    model = HerdingModel(1, 1)
    assert (m["kernels"], m["friction"], m["flocking"]) == (model.kernels.name, model.driver_friction[0], model.flocking)
    assert (tuple(c["pursuit"]), tuple(c["circumvention"])) == (ControlBounds().pursuit, ControlBounds().circumvention)
    assert tuple(spec.bounds) == Horizon().bounds and spec.bounds == (0.5, 30.0)
    problem = spec.problem()
    for key in ("delta_running", "delta_time", "reach_tolerance", "driver_terms"):
        assert o[key] == getattr(GuidanceProblem(problem.model, problem.x0, problem.target), key)
    stab = StabilizationProblem(problem.model, problem.x0, problem.target)
    stab_doc = from_dict(with_(base(), "objective", {"kind": "stabilization", "target": [1.0, 1.0]}) | {"horizon": {"final_time": 40.0}})
    assert (stab_doc["objective"]["delta_running"], stab_doc["objective"]["delta_state"]) == (stab.delta_running, stab.delta_state)
    solver = SolverOptions()
    assert {k: s[k] for k in ("max_iter", "tol", "hessian", "derivatives", "parallel", "jit", "verify_tolerance")} == \
        {k: getattr(solver, k) for k in ("max_iter", "tol", "hessian", "derivatives", "parallel", "jit", "verify_tolerance")}
    method = spec["method"]
    assert (method["intervals"], method["degree"], method["scheme"], method["form"]) == \
        (DirectCollocation().intervals, DirectCollocation().degree, DirectCollocation().scheme, DirectCollocation().form)
    assert (method["substeps"], method["integrator"], method["start_grading"]) == (MultipleShooting().substeps, MultipleShooting().integrator, "auto")
    waypoints = from_dict(with_(base(), "objective", {"kind": "waypoints", "waypoints": [[-1.0, 1.0], [1.0, 1.0]]}))
    assert waypoints["objective"]["delta_time"] == WaypointsProblem.__dataclass_fields__["delta_time"].default
    mpc = from_dict(with_(base(), "mpc", {}))["mpc"]
    assert mpc["step"] == DEFAULT_GUIDANCE_STEP


def test_a_changed_default_reaches_a_problem_file(monkeypatch):
    # the file's defaults are read from the fields when a file is checked: a new default in ocp is a new default in TOML
    from ocp.options import SolverOptions
    from ocp.problem import Horizon

    monkeypatch.setattr(GuidanceProblem.__dataclass_fields__["delta_time"], "default", 0.5)
    monkeypatch.setattr(Horizon.__dataclass_fields__["bounds"], "default", (1.0, 12.0))
    monkeypatch.setattr(SolverOptions.__dataclass_fields__["tol"], "default", 1e-6)
    spec = parse(MINIMAL)
    assert spec["objective"]["delta_time"] == 0.5 and spec["solver"]["tol"] == 1e-6
    assert spec["horizon"] is None and spec.bounds == (1.0, 12.0) and spec.problem().horizon.bounds == (1.0, 12.0)
    assert from_dict(with_(base(), "horizon", {"final_time": "free"}))["horizon"]["bounds"] == [1.0, 12.0]


def test_ocp_parameters_are_reported_on_the_file_keys():
    from ocp.errors import ParameterError
    from problems.spec import PARAMETER_KEYS, PARAMETER_TABLES, file_error, parameter_key

    assert [parameter_key(*p) for p in (("GuidanceProblem", "target"), ("Horizon", "bounds"), ("ControlBounds", "pursuit"),
                                        ("DirectCollocation", "intervals"), ("SolverOptions", "tol"), ("MPCOptions", "step"),
                                        ("StabilizationProblem", "final_time"), ("HerdingModel", "evader_friction"))] == \
        ["objective.target", "horizon.bounds", "controls.pursuit", "method.intervals", "solver.tol", "mpc.step", "horizon.final_time",
         "model.friction"]
    assert parameter_key("SolverOptions", "verbose") is None and parameter_key("Unknown", "target") is None  # no key of the file
    # every class ocp raises a ParameterError for is one a table of the file fills
    import pathlib
    import re

    root = pathlib.Path(__file__).resolve().parents[1]
    owners = {m for path in (root / "ocp").rglob("*.py") for m in re.findall(r'(?:ParameterError|_pair|_check_int|_check_grading)\("(\w+)"', path.read_text())}
    assert owners and owners <= set(PARAMETER_TABLES), owners - set(PARAMETER_TABLES)
    assert all(key.split(".")[0] in PARAMETER_TABLES.values() for key in PARAMETER_KEYS.values())
    # the message: the key where ocp names its parameter, the table first, as the builders always said
    error = file_error(ParameterError("MPCOptions", "step", "step = -1 must be a number > 0"), "mpc", "my.toml")
    assert (error.key, error.detail, str(error)) == ("mpc.step", "mpc: mpc.step = -1 must be a number > 0", "my.toml: mpc: mpc.step = -1 must be a number > 0")
    assert file_error(ValueError("bad"), "model").detail == "model: bad"
    # through a builder: a table changed behind the checks' back
    spec = parse(MINIMAL)
    spec.tables["controls"]["pursuit"] = [1.0, 0.0]
    with pytest.raises(ProblemFileError) as exc:
        spec.problem()
    assert exc.value.key == "controls.pursuit"
    assert exc.value.detail == "controls: controls.pursuit = [1.0, 0.0] is inverted: give [lower, upper] with lower <= upper"


def test_the_checkers_are_public_and_name_the_key():
    from problems import checks

    assert checks.positive(2, "a.b") == 2.0 and checks.integer(3, "a.n", 1) == 3 and checks.choice("zip", "c", ("product", "zip")) == "zip"
    for call, message in ((lambda: checks.positive(0, "solver.tol"), "solver.tol = 0 must be > 0"),
                          (lambda: checks.integer(True, "k"), "k = true is a boolean; give an integer"),
                          (lambda: checks.choice("zipp", "combine", ("product", "zip")),
                           'combine = "zipp" is unknown; did you mean "zip"? use one of "product", "zip"'),
                          (lambda: checks.point([1.0], "objective.target"), "objective.target = [1.0] is not a point; give a pair [x, y]"),
                          (lambda: checks.known_keys({"tol": 1, "tl": 2}, "solver", ("tol",)), "unknown key solver.tl; did you mean solver.tol?")):
        with pytest.raises(checks.Invalid) as exc:
            call()
        assert exc.value.message == message
