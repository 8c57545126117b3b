"""Herding in a world: a user's own terms (ocp.terms), the world's shapes (ocp.world), their constraints in both
transcriptions, their check on the re-simulation, and [world] in problem files."""

import json
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import ocp
from ocp import outcome
from ocp.terms import PathConstraint, RunningCost, TerminalConstraint
from ocp.warmstart import ConstantWarmStart, DetourWarmStart
from ocp.world import Circle, Fence, Obstacle, Pen, Polygon, World, rectangle
from problems import ProblemFileError, catalog, from_dict
from problems.app.cli import run_here

RESULTS = Path(__file__).resolve().parent.parent / "results"

POND_CENTRE = np.array([-0.25, 0.75])


def _pond(center=POND_CENTRE, radius=0.3):
    return PathConstraint("pond", lambda v: radius - v.distance(v.evader_position(0), ca.DM(center)), curvature_radius=radius)


@pytest.fixture(scope="module")
def fig7():
    return catalog.get("fig7").problem()


@pytest.fixture(scope="module")
def fig7_solution(fig7):
    return ocp.solve(fig7)


@pytest.fixture(scope="module")
def around(fig7):
    """fig7 with the pond in the way, by collocation and by multiple shooting."""
    q = fig7.with_terms(_pond())
    return {m.name: ocp.solve(q, m) for m in (ocp.DirectCollocation(), ocp.MultipleShooting())}


# --------------------------------------------------------------------------- the known answers


def test_a_pond_far_away_changes_nothing(fig7, fig7_solution):
    """The constraint in the problem but never active: J is Figure 7's to 1e-5 relative."""
    far = ocp.solve(fig7.with_terms(_pond(center=[10.0, 10.0])))
    assert far.converged and far.verified
    assert far.cost["total"] == pytest.approx(fig7_solution.cost["total"], rel=1e-5)
    assert far.verification["constraints"]["pond"]["largest"] < -9.0
    assert far.verification["constraints"]["pond"]["multiplier"] < 1e-8  # inactive


def test_the_optimum_goes_round_the_pond(fig7_solution, around):
    """Across Figure 7's optimal path the pond is active: the evader touches its edge (less its back-off), t_f grows, both
    transcriptions find the same optimum, and the re-simulation keeps out of it between the constraint points too."""
    E0 = fig7_solution.layout.evader_positions(fig7_solution.states)[:, 0]
    assert np.min(np.linalg.norm(E0 - POND_CENTRE, axis=1)) < 0.3  # fig7's own path crosses it
    for name, sol in around.items():
        assert sol.converged and sol.verified, (name, sol.status, sol.warnings)
        E = sol.layout.evader_positions(sol.states)[:, 0]
        gap = np.min(np.linalg.norm(E - POND_CENTRE, axis=1)) - 0.3
        margin = sol.raw["margins"]["pond"]
        assert 0 <= gap <= margin + 1e-6, (name, gap, margin)  # active: at the constraint less its back-off
        assert sol.final_time > fig7_solution.final_time + 0.3
        check = sol.verification["constraints"]["pond"]
        assert -margin - 1e-6 <= check["largest"] <= 0  # re-simulated densely: outside, by about the back-off at most
        assert check["multiplier"] > 1e-6  # active: its multiplier is not zero
    a, b = around["collocation"], around["multiple-shooting"]
    assert a.cost["total"] == pytest.approx(b.cost["total"], rel=1e-3)


def test_a_detour_start_finds_the_other_side(fig7):
    """The two sides of the pond are two local optima: the detour starts reach each (the multi-start tries both)."""
    q = fig7.with_terms(*World((Obstacle(Circle(tuple(POND_CENTRE), 0.3), name="pond"),)).terms())
    sides = {}
    for side in (1, -1):
        sol = ocp.solve(q, ocp.DirectCollocation(60), DetourWarmStart(ConstantWarmStart(), side))
        assert sol.converged and sol.verified
        E = sol.layout.evader_positions(sol.states)[:, 0]
        nearest = E[np.argmin(np.linalg.norm(E - POND_CENTRE, axis=1))] - POND_CENTRE
        way = np.array([-1.0, 1.0])  # from the evader's start to the target
        sides[side] = (np.sign(way[0] * nearest[1] - way[1] * nearest[0]), sol.cost["total"])
    assert sides[1][0] == 1 and sides[-1][0] == -1  # left and right of the way
    assert sides[1][1] != pytest.approx(sides[-1][1], rel=1e-3)
    from ocp.multistart import default_starts

    kinds = [s.warm_start.kind for s in default_starts(q)]
    assert kinds.count("detour") == 2


def test_a_violation_between_the_points_is_not_verified():
    """The verdict reads the dense check: a re-simulation inside a constraint beyond the tolerance is not verified."""
    v = {"max_position_error": 1e-6, "tolerance": 1e-3, "constraints": {"pond": {"largest": 2e-3, "time": 1.0}}}
    assert not outcome.verified(v)
    v["constraints"]["pond"]["largest"] = 5e-4
    assert outcome.verified(v)


def test_costs_and_terminal_constraints_of_ones_own(fig7, fig7_solution):
    """A running cost joins J under its name; a hard terminal constraint holds at t_f; a soft one is a penalty term."""
    x_end = -1.02
    q = fig7.with_terms(RunningCost("effort", lambda v: ca.sumsqr(v.driver_velocity(0)), weight=1e-3),
                        TerminalConstraint("west", lambda v: v.evader_position(0)[0] - x_end))
    sol = ocp.solve(q)
    assert sol.converged and sol.verified
    assert set(sol.cost) == {"total", "terminal", "running", "time", "effort"}
    assert sol.cost["total"] == pytest.approx(sum(v for k, v in sol.cost.items() if k != "total"), rel=1e-12)
    assert sol.layout.evader_positions(sol.states[-1])[0, 0] <= x_end + 1e-6
    assert sol.verification["constraints"]["west"]["largest"] <= 1e-6
    assert sol.cost["effort"] > 0 and sol.cost["total"] > fig7_solution.cost["total"]
    soft = ocp.solve(fig7.with_terms(TerminalConstraint("west", lambda v: v.evader_position(0)[0] - x_end, weight=10.0)))
    assert "west" in soft.cost and soft.cost["west"] >= 0


def test_terms_are_checked_where_the_problem_is_made(fig7):
    with pytest.raises(ValueError, match="name 'terminal' is taken"):
        fig7.with_terms(RunningCost("terminal", lambda v: 0))
    with pytest.raises(ValueError, match="not an ocp.terms term"):
        fig7.with_terms("pond")
    with pytest.raises(ValueError, match="starts at t = 2, but the final time is free"):
        fig7.with_terms(PathConstraint("late", lambda v: 0, start=2.0))
    with pytest.raises(ValueError, match="single-shooting does not take a problem's own terms"):
        stab = catalog.get("fig13").problem().with_terms(_pond())
        ocp.SingleShooting().check(stab)


# --------------------------------------------------------------------------- the shapes


def test_the_shapes_keep_out_by_their_distance():
    """Each keep-out row, evaluated at points, against the geometry written with numpy: the circle and the fence are the exact
    distances; the polygon's smooth maximum never lets a point closer than the clearance and forbids at most log(n)/kappa more."""
    rng = np.random.default_rng(0)
    P = rng.uniform(-2, 2, size=(400, 2))
    p = ca.SX.sym("p", 2)
    circle, fence = Circle((0.2, -0.1), 0.5), Fence((-1.0, 0.0), (1.0, 0.5), 0.1)
    square = rectangle((0.0, 0.0), 1.0, 0.6, angle=0.4)
    for shape in (circle, fence):
        g = ca.Function("g", [p], [shape.keep_out(p, 0.05)])
        np.testing.assert_allclose([float(g(x)) for x in P], 0.05 - shape.distance(P), atol=1e-12)
    g = ca.Function("g", [p], [square.keep_out(p, 0.05)])
    smooth = np.array([float(g(x)) for x in P])
    exact = 0.05 - square.outside(P)
    assert np.all(smooth >= exact - 1e-12)  # allowed by the smooth form -> outside the exact one by the clearance
    assert np.all(smooth - exact <= np.log(4) / square.sharpness + 1e-12)


def test_degenerate_shapes_are_refused():
    with pytest.raises(ValueError, match="convex"):
        Polygon(((0, 0), (1, 0), (0.5, 0.1), (1, 1), (0, 1)))  # a reflex corner
    with pytest.raises(ValueError, match="at least 3"):
        Polygon(((0, 0), (1, 0)))
    with pytest.raises(ValueError, match="convex"):
        Polygon(((0, 0), (1, 0), (2, 0)))  # collinear
    with pytest.raises(ValueError, match="two different ends"):
        Fence((1, 1), (1, 1))
    with pytest.raises(ValueError, match="agents"):
        Obstacle(Circle((0, 0), 1), agents="sheep")


def test_a_pen_is_its_half_planes_at_t_f():
    pen = Pen(rectangle((1.0, 2.0), 0.4, 0.2))
    term = pen.term()
    model = catalog.get("fig7").model()
    x = ca.SX.sym("x", model.n_states)
    g = ca.Function("g", [x], [term.g(ocp.View(model, x))])
    inside, outside = np.zeros(8), np.zeros(8)
    inside[4:6], outside[4:6] = [1.1, 2.05], [1.3, 2.0]
    assert term.kind == "terminal" and np.max(np.asarray(g(inside))) < 0 < np.max(np.asarray(g(outside)))


# --------------------------------------------------------------------------- [world] in problem files


def _doc(world, drivers=None, evaders=None):
    d = catalog.get("fig7").to_dict()
    d["agents"] = {"drivers": drivers or [[-3.0, 0.0]], "evaders": evaders or [[0.0, 0.0]]}
    d["world"] = world
    return d


@pytest.mark.parametrize("world, key, words", [
    ({"obstacles": [{"shape": "circle", "center": [0.0, 0.0], "radius": 0.3}]}, "world.obstacles[0]", "evader 1 starts inside it"),
    ({"obstacles": [{"shape": "circle", "center": [-3.0, 0.0], "radius": 0.3, "agents": "both"}]}, "world.obstacles[0]", "driver 1 starts inside"),
    ({"obstacles": [{"shape": "polygon", "vertices": [[1, 1], [2, 1], [3, 1]]}]}, "world.obstacles[0]", "convex"),
    ({"obstacles": [{"shape": "circle", "center": [1, 1]}]}, "world.obstacles[0].radius", "missing"),
    ({"obstacles": [{"shape": "circle", "center": [1, 1], "radius": 0.2, "vertices": [[0, 0]]}]}, "world.obstacles[0].vertices", "polygon"),
    ({"obstacles": [{"shape": "hexagon"}]}, "world.obstacles[0].shape", "unknown"),
    ({"fences": [{"start": [-3.5, 0.0], "end": [-2.5, 0.0]}]}, "world.fences[0]", "starts on the fence"),
    ({"pen": {"shape": "rectangle", "center": [3, 3], "width": 0.5, "height": 0.5}, "radius": 1}, "world.radius", "unknown key"),
    ({"herd_radius": 0.01}, "world.herd_radius", "the herd starts wider"),
])
def test_a_bad_world_is_refused_on_its_key(world, key, words):
    evaders = [[0.0, 0.0], [0.05, 0.0]] if "herd_radius" in world else None
    with pytest.raises(ProblemFileError) as exc:
        from_dict(_doc(world, evaders=evaders))
    assert exc.value.key == key and words in str(exc.value), str(exc.value)


def test_a_gate_narrower_than_the_herd_keeps_apart_is_refused():
    herd = {"uniform": [[-0.2, 0.2], [-0.2, 0.2]], "count": 8, "seed": 0, "min_separation": 0.04}
    narrow = {"fences": [{"start": [1.5, -3.0], "end": [1.5, -0.02], "thickness": 0.02}, {"start": [1.5, 0.02], "end": [1.5, 3.0], "thickness": 0.02}]}
    with pytest.raises(ProblemFileError, match="leave a gate 0.02 wide, narrower than the herd keeps its evaders apart"):
        from_dict(_doc(narrow, drivers=[[-1.0, 0.0]], evaders=herd))
    small_pen = {"pen": {"shape": "rectangle", "center": [3.0, 0.0], "width": 0.1, "height": 0.1}}
    with pytest.raises(ProblemFileError, match="too small for 8 evaders"):
        from_dict(_doc(small_pen, drivers=[[-1.0, 0.0]], evaders=herd))
    joined = {"fences": [{"start": [1.0, -1.0], "end": [1.0, 1.0]}, {"start": [1.0, 1.0], "end": [2.0, 1.0]}]}
    assert from_dict(_doc(joined, drivers=[[-1.0, 0.0]], evaders=herd)).world().fences  # walls that meet are no gate


def test_a_world_file_solves_round_its_obstacle_and_records_it(tmp_path):
    """gbr solve of a [world] file: the pond in the problem, summary.json's world and constraints, the figure drawing it."""
    out = tmp_path / "o"
    assert run_here(["solve", "obstacle", "--intervals", "60", "--quiet", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["world"]["obstacles"][0] | {} == {"shape": "circle", "center": [-0.25, 0.75], "radius": 0.3, "agents": "evaders",
                                                      "clearance": 0.0, "name": "pond"}
    assert summary["verified"] and summary["verification"]["constraints"]["pond"]["largest"] <= 0
    assert (out / "trajectory.png").stat().st_size > 0


def test_a_herd_radius_holds_the_herd_together():
    """[world] herd_radius: fig10b's two evaders, 1.0 apart at the start, spread to about 0.84 from their barycenter on their
    optimum; with the radius held at 0.6 the solve is verified, the constraint is active (its multiplier), the re-simulated
    herd keeps within 0.6 at every sample, and J is above the unconstrained optimum's on the same grid."""
    doc = catalog.get("fig10b").to_dict() | {"warm_start": {"kind": "constant"}, "method": {"transcription": "collocation", "intervals": 40}}
    doc.pop("world", None)
    free_spec, held_spec = from_dict(doc), from_dict(doc | {"world": {"herd_radius": 0.6}})
    free = ocp.solve(free_spec.problem(), free_spec.method(), free_spec.warm_start(), free_spec.solver())
    held = ocp.solve(held_spec.problem(), held_spec.method(), held_spec.warm_start(), held_spec.solver())
    spread = lambda sol: sol.sample(np.linspace(0.0, sol.final_time, 801)).herd_radius()  # noqa: E731
    assert free.verified and np.max(spread(free)) > 0.8
    assert held.verified and held.status == "Solve_Succeeded"
    radius = held.verification["constraints"]["herd-radius"]
    assert radius["multiplier"] > 1e-3 and radius["largest"] <= 0
    assert np.max(spread(held)) <= 0.6 + 1e-6
    assert held.cost["total"] > free.cost["total"]


def test_the_closed_loop_honours_the_world(fig7):
    """MPC plans with the world's constraints in every step's NLP: on a plant with 1 % more evader friction than the model,
    the plant's own run keeps out of the pond (summary's constraints: the largest value along the run)."""
    from models import Plant
    from ocp.mpc import MPCOptions, run_mpc

    q = fig7.with_terms(*World((Obstacle(Circle(tuple(POND_CENTRE), 0.3), name="pond"),)).terms())
    plant = Plant.from_model(q.model, evader_friction=2.0 * 1.01)
    result = run_mpc(q, plant, MPCOptions(step=0.5), ocp.DirectCollocation(30), open_loop=False)
    E = result.trajectory.evader_positions()[:, 0]
    assert result.accepted and result.summary["reached"]
    assert np.min(np.linalg.norm(E - POND_CENTRE, axis=1)) >= 0.3 - 1e-3
    assert result.summary["constraints"]["pond"]["largest"] <= 1e-3


# --------------------------------------------------------------------------- the corridor's walls


def _corridor_inside(points):
    """How far each point (n, 2) is outside the catalogue corridor's free space (0 inside)."""
    P = np.asarray(points, float)

    def box(x0, x1, y0, y1):
        return np.hypot(np.maximum(np.maximum(x0 - P[:, 0], P[:, 0] - x1), 0), np.maximum(np.maximum(y0 - P[:, 1], P[:, 1] - y1), 0))

    return np.minimum(box(-1.5, 2.45, -0.45, 0.45), box(1.55, 2.45, -0.45, 2.5))


def test_a_corridor_wall_pushes_a_straying_agent_back_which_a_thin_fence_does_not():
    """Why the corridor's walls are blocks: an agent 0.1 past the south wall violates the block, and the block's gradient
    points back into the corridor; a thin fence along the same line is satisfied there (it keeps out of the fence's line only),
    so a warm start that crossed it leaves IPOPT nothing to pull back."""
    walls = {o.name: o for o in catalog.get("corridor").world().keep_outs}
    assert set(walls) == {"south-wall", "east-wall", "north-wall", "west-wall"} and all(o.agents == "both" for o in walls.values())
    p = ca.MX.sym("p", 2)
    stray = np.array([0.5, -0.55])
    block = ca.Function("g", [p], [walls["south-wall"].shape.keep_out(p, 0.0), ca.gradient(walls["south-wall"].shape.keep_out(p, 0.0), p)])
    value, grad = (np.asarray(v).ravel() for v in block(stray))
    assert value[0] == pytest.approx(0.1 + np.log(4) / walls["south-wall"].shape.sharpness, abs=1e-3)  # violated by how far it strayed (plus the smooth maximum's margin)
    assert grad[1] < -0.99  # keep_out <= 0 is restored by moving north, back in
    fence = Fence((-1.5, -0.45), (2.45, -0.45), 0.02)
    assert float(Obstacle(fence, "both").violations(np.zeros((0, 2)), stray[None, :])[0]) < 0  # the fence: satisfied out there
    # every corner of the free space is outside every block, every point 0.05 into a wall is inside its block
    inside = np.array([[-1.4, 0.44], [-1.4, -0.44], [1.54, 0.44], [2.44, -0.44], [2.44, 2.49], [1.56, 2.49]])
    assert all(np.all(o.violations(np.zeros((0, 2)), inside) < 0) for o in walls.values())
    into = np.array([[0.0, -0.5], [2.5, 1.0], [0.0, 0.5], [1.5, 1.5]])
    assert np.all(_corridor_inside(into) > 0.04)
    for name, q in zip(("south-wall", "east-wall", "north-wall", "west-wall"), into):
        assert walls[name].violations(np.zeros((0, 2)), q[None, :])[0] == pytest.approx(0.05, abs=1e-6), name


def test_three_drivers_side_by_side_are_pushed_through_the_corridors_walls():
    """Why the catalogue corridor has one driver: three drivers 0.15 apart across it repel each other (psi_d) through its walls
    within 1.5 s whatever their controls (kappa_c = -5, 0, 5: the most inward)."""
    from models import ConstantSchedule, simulate
    from problems import from_dict

    def driver_excursion(spec, kc):
        problem = spec.problem()
        traj = simulate(problem.model, problem.x0, ConstantSchedule(np.ones(len(kc)), np.array(kc, float)), 1.5, samples=151)
        return max(float(np.max(_corridor_inside(problem.model.layout.driver_positions(x)))) for x in traj.states)

    spec = catalog.get("corridor")
    assert spec.size == "1x8"
    doc = spec.to_dict()
    crowded = doc | {"agents": doc["agents"] | {"drivers": [[-0.8, -0.15], [-0.8, 0.0], [-0.8, 0.15]]}}
    assert driver_excursion(from_dict(crowded), [-5.0, 0.0, 5.0]) > 0.1


@pytest.mark.parametrize("alias", ["obstacle", "obstacle-both", "gate", "gate-16", "corridor"])
def test_every_obstacle_and_fence_of_a_scenario_is_active_on_its_committed_optimum(alias):
    """results/<scenario>: verified, and every obstacle and fence has a positive multiplier on the optimum (removing it
    changes the optimum); each is the catalogue's, by name."""
    summary = json.loads((RESULTS / alias / "summary.json").read_text())
    assert summary["verified"] and summary["status"] == "Solve_Succeeded"
    world = catalog.get(alias).world()
    names = {o.name for o in world.keep_outs}
    constraints = summary["verification"]["constraints"]
    assert names and names <= set(constraints)
    for name in names:
        assert constraints[name]["largest"] <= summary["verify_tolerance"], name  # kept out on the re-simulation
        assert constraints[name]["multiplier"] > 1e-4, (alias, name, constraints[name])


def test_fig19s_optimum_holds_the_herd_within_the_release_threshold():
    """fig19-optimal has no radius constraint (problems/notes/fig19-optimal.md): its re-simulated herd stays within fig19's
    release threshold 0.3 at every row, so it is also an optimum with that bound imposed; the law's herd does not."""
    comparison = json.loads((RESULTS / "fig19-optimal-vs-fig19" / "comparison.json").read_text())
    rows = {v["variant"]: v for v in comparison["variants"]}
    threshold = catalog.get("fig19")["schedule"]["release"][0]
    assert rows["optimal"]["success"] and rows["optimal"]["max_herd_radius"] < threshold < rows["feedback"]["max_herd_radius"]
