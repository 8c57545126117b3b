"""Figures: every function writes a PNG, has its panels, and puts its markers where the agents are."""

import numpy as np
import pytest

from models import (
    ESCOBEDO_2016, KO_ZUAZUA_2020, FeedbackSchedule, HerdingFeedback, HerdingModel, OffBangOffSchedule,
    PiecewiseSchedule, Trajectory, simulate,
)
from problems.app import plots

T_ON, T_OFF, T_F = 2.0, 9.256, 13.0421
TARGET = (-1.0, 1.0)


@pytest.fixture(scope="module")
def single():
    """simus1: one driver, one evader, off-bang-off."""
    model = HerdingModel(1, 1)
    x0 = model.initial_state([[-3, 0]], [[0, 0]])
    return simulate(model, x0, OffBangOffSchedule(T_ON, T_OFF, 1.0), T_F, samples=601)


@pytest.fixture(scope="module")
def coarse(single):
    """simus1 on 51 nodes, as an optimal control's solution would be: the figures re-simulate it."""
    return single.sample(np.linspace(0.0, T_F, 51))


@pytest.fixture(scope="module")
def herd():
    """feedback3: one driver, 16 evaders, feedback with release."""
    model = HerdingModel(1, 16)
    evaders = np.random.default_rng(0).uniform(-0.2, 0.2, (16, 2))
    x0 = model.initial_state([[-1, 0]], evaders)
    law = HerdingFeedback((4, 4), release=(0.3, 0.27))
    return simulate(model, x0, FeedbackSchedule(law), 4.0, samples=601)


@pytest.fixture(scope="module")
def pair():
    """simus5-like: two drivers, one evader, different controls per driver."""
    model = HerdingModel(2, 1)
    x0 = model.initial_state([[-3, 0.5], [-3, -0.5]], [[0, 0]])
    schedule = PiecewiseSchedule([0, 2, 5, 8], [[1, 1, 1], [1, 0.5, 1]], [[0, 1, 0], [0, -0.5, 0]])
    return simulate(model, x0, schedule, 8.0, samples=201)


def _at(traj, times):
    """The re-simulated state rows of ``traj`` at ``times``."""
    exact = traj.sample(times)
    return exact, [int(np.argmin(np.abs(exact.times - t))) for t in times]


def _png(path):
    if path is None:
        return
    assert path.exists() and path.stat().st_size > 1000
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _path(tmp_path, name):
    """A PNG for the 1x1 and the herd cases; the two-driver case checks the drawing only (saving is slow)."""
    return None if name == "pair" else tmp_path / f"{name}.png"


def _line(ax, gid):
    found = [line for line in ax.lines if line.get_gid() == gid]
    assert len(found) == 1, f"expected one line {gid!r}, found {len(found)}"
    return np.column_stack(found[0].get_data())


def _artist(ax, gid):
    return next(line for line in ax.lines if line.get_gid() == gid)


def _assert_endpoints(ax, traj, start_row=0, end_row=-1, suffix=""):
    """Start squares and end circles of every agent sit on its first and last positions (to 1e-6: a
    resampled or interpolated trajectory differs from the original by the integrator's tolerance)."""
    for role, positions in (("driver", traj.driver_positions()), ("evader", traj.evader_positions())):
        for k in range(positions.shape[1]):
            start = _line(ax, f"start:{role}:{k}{suffix}")
            end = _line(ax, f"end:{role}:{k}{suffix}")
            np.testing.assert_allclose(start, positions[start_row, k][None, :], atol=1e-6)
            np.testing.assert_allclose(end, positions[end_row, k][None, :], atol=1e-6)
            assert next(l for l in ax.lines if l.get_gid() == f"start:{role}:{k}{suffix}").get_marker() == "s"
            assert next(l for l in ax.lines if l.get_gid() == f"end:{role}:{k}{suffix}").get_marker() == "o"


@pytest.mark.parametrize("name", ["single", "herd", "pair"])
def test_plot_trajectory(name, request, tmp_path):
    traj = request.getfixturevalue(name)
    path = _path(tmp_path, name)
    fig = plots.plot_trajectory(traj, target=TARGET, path=path)
    _png(path)
    assert len(fig.axes) == 3
    plane, kp, kc = fig.axes
    assert plane.get_aspect() == 1.0
    _assert_endpoints(plane, traj)
    np.testing.assert_allclose(_line(plane, "target"), [TARGET])
    M = traj.model.n_drivers
    assert [l.get_drawstyle() for l in kc.lines] == ["steps-post"] * M
    np.testing.assert_allclose(kc.lines[-1].get_ydata(), traj.kappa_c[:, M - 1])
    assert plane.get_legend() is not None


def test_integer_marks(coarse, single):
    fig = plots.plot_trajectory(coarse, target=TARGET)
    plane = fig.axes[0]
    marks = _line(plane, "marks:evader:0")
    times = np.append(np.arange(14.0), T_F)
    assert marks.shape == (15, 2)
    path = np.column_stack(next(l for l in fig.axes[0].lines if l.get_gid() == "path:evader:0").get_data())
    assert len(path) >= 600  # the coarse trajectory is drawn from a fine re-simulation
    exact, rows = _at(single, times)
    np.testing.assert_allclose(marks, exact.evader_positions()[rows, 0], atol=1e-6)
    # Explicit times (Figure 3 marks t_1, t_2 and t_f) and none at all.
    fig = plots.plot_trajectory(single, integer_marks=[T_ON, T_OFF, T_F])
    assert _line(fig.axes[0], "marks:driver:0").shape == (3, 2)
    fig = plots.plot_trajectory(single, integer_marks=False)
    assert not [l for l in fig.axes[0].lines if str(l.get_gid()).startswith("marks:")]


def test_time_windows(single, tmp_path):
    windows = [(0.0, 5.0), (5.0, T_F)]
    path = tmp_path / "windows.png"
    fig = plots.plot_trajectory(single, time_windows=windows, path=path, driver_linestyle="--")
    _png(path)
    assert len(fig.axes) == 4
    exact, rows = _at(single, [0.0, 5.0, T_F])
    at = dict(zip((0.0, 5.0, T_F), rows))
    for ax, (a, b) in zip(fig.axes[:2], windows):
        _assert_endpoints(ax, exact, start_row=at[a], end_row=at[b])
        assert next(l for l in ax.lines if l.get_gid() == "path:driver:0").get_linestyle() == "--"


def test_no_resample(single):
    """A trajectory read back from a file (no re-simulation) is interpolated."""
    bare = Trajectory(single.times, single.states, single.kappa_p, single.kappa_c, single.model)
    fig = plots.plot_trajectory(bare, integer_marks=True)
    _assert_endpoints(fig.axes[0], single)


@pytest.mark.parametrize("name", ["herd", "single", "pair"])
def test_plot_herd(name, request, tmp_path):
    traj = request.getfixturevalue(name)
    path = _path(tmp_path, name)
    fig = plots.plot_herd(traj, target=(4, 4), thresholds=(0.3, 0.27), path=path)
    _png(path)
    assert len(fig.axes) == 4
    plane, diameter, distance, controls = fig.axes
    assert plane.get_aspect() == 1.0
    _assert_endpoints(plane, traj)
    if traj.model.n_evaders > 1:
        np.testing.assert_allclose(_line(plane, "end:barycenter:0"), traj.barycenter()[-1:], atol=1e-6)
    d = _line(diameter, "radius")
    np.testing.assert_allclose(d[[0, -1], 1], traj.herd_radius()[[0, -1]], atol=1e-6)
    levels = sorted(l.get_ydata()[0] for l in diameter.lines if l.get_gid() is None)
    assert levels == [0.27, 0.3]
    assert len([l for l in distance.lines if str(l.get_gid()).startswith("distance:")]) == traj.model.n_drivers
    assert len(controls.lines) == 2 * traj.model.n_drivers


def _texts(fig):
    """Every title, axis label and legend entry of a figure."""
    out = [fig._suptitle.get_text()] if fig._suptitle else []
    for ax in fig.axes:
        out += [ax.get_title(), ax.get_xlabel(), ax.get_ylabel()]
        if ax.get_legend():
            out += [t.get_text() for t in ax.get_legend().get_texts()]
    return out


def test_herd_plots_say_radius_with_its_formula(herd):
    """The panel is the herd radius max_i |u_ei - u_ec| (the release law's quantity), not a diameter: said so, with the formula."""
    fig = plots.plot_herd(herd, thresholds=(0.3, 0.27))
    radius = fig.axes[1]
    assert "herd radius" in radius.get_title() and r"\max_i" in radius.get_title() and "u_{ei} - u_{ec}" in radius.get_title()
    assert [t.get_text() for t in radius.get_legend().get_texts()][0] == "herd radius"
    assert not [text for text in _texts(fig) if "diameter" in text]


def test_herd_controls_key_is_off_the_curves_and_says_each_style_once():
    """Four drivers: the controls panel's key (a colour per driver, solid kappa_c, dotted kappa_p) lies outside the panel,
    where it covers no curve, and every driver draws kappa_c solid and kappa_p dotted, as the title and the key say."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    model = HerdingModel(4, 5)
    x0 = model.initial_state([[1, 0], [0, 1], [-1, 0], [0, -1]], np.random.default_rng(1).uniform(-0.2, 0.2, (5, 2)))
    traj = simulate(model, x0, PiecewiseSchedule([0, 1, 2], [[1, 0]] * 4, [[0.5, -0.5], [1, 0], [-1, 0], [0.2, 0.1]]), 2.0, samples=41)
    fig = plots.plot_herd(traj)
    controls = fig.axes[3]
    legend = controls.get_legend()
    assert [t.get_text() for t in legend.get_texts()] == ["driver 1", "driver 2", "driver 3", "driver 4", r"$\kappa^c$", r"$\kappa^p$"]
    FigureCanvasAgg(fig).draw()
    assert not legend.get_window_extent().overlaps(controls.get_window_extent())
    for j in range(4):
        assert _artist(controls, f"kappa_c:{j}").get_linestyle() == "-" and _artist(controls, f"kappa_p:{j}").get_linestyle() == ":"


def test_herd_release_shading(herd):
    """feedback2 releases the herd (kappa_p = 0) at least once in this run; the herd-radius panel shades it."""
    fig = plots.plot_herd(herd, thresholds=0.3)
    assert np.any(herd.kappa_p == 0)
    assert len(fig.axes[1].patches) >= 1


@pytest.mark.parametrize("kernels, panels", [(KO_ZUAZUA_2020, 1), ([KO_ZUAZUA_2020, ESCOBEDO_2016], 2)])
def test_plot_kernels(kernels, panels, tmp_path):
    path = tmp_path / "kernels.png" if panels == 1 else None
    fig = plots.plot_kernels(kernels, path=path)
    _png(path)
    assert len(fig.axes) == panels
    ax = fig.axes[0]
    assert ax.get_xlim() == (0.0, 3.0) and ax.get_ylim() == (-10.0, 10.0)
    f_d, f_e, f = (np.column_stack(l.get_data()) for l in ax.lines[:3])
    np.testing.assert_allclose(f_d[:, 1], 1.0)
    np.testing.assert_allclose(f[:, 1], np.where(np.abs(1 - 1 / f[:, 0] ** 2) <= 50, 1 - 1 / f[:, 0] ** 2, np.nan))
    rp = [l for l in ax.lines if l.get_marker() == "o"]
    np.testing.assert_allclose(rp[0].get_xdata(), [1.0], atol=1e-3)  # r_p = 1 for the paper's kernels


@pytest.mark.parametrize("name", ["single", "herd", "pair"])
def test_plot_comparison(name, request, tmp_path):
    traj = request.getfixturevalue(name)
    shorter = traj.sample(np.linspace(0, traj.final_time * 0.7, 101))
    shorter = Trajectory(shorter.times, shorter.states, shorter.kappa_p, shorter.kappa_c, shorter.model)
    path = _path(tmp_path, name)
    fig = plots.plot_comparison({"running cost": traj, "minimum time": shorter}, target=TARGET, path=path)
    _png(path)
    assert len(fig.axes) == 3
    plane, kp, kc = fig.axes
    _assert_endpoints(plane, traj, suffix=":0")
    _assert_endpoints(plane, shorter, suffix=":1")
    assert kp.get_xlim()[1] == pytest.approx(traj.final_time)


def _look(line):
    return line.get_linestyle(), line.get_linewidth(), line.get_alpha() or 1.0


def test_a_comparisons_key_holds_in_every_panel(pair):
    """The key under the plane gives each variant a look; every line of that variant, paths and both drivers' controls
    alike, has that look (the controls do not add dashes of their own per driver), and the two variants' looks differ
    (an open-loop plan and its closed loop, which coincide for a while, are told apart though they share the agents' colours)."""
    later = Trajectory(pair.times, pair.states + 0.05, pair.kappa_p, pair.kappa_c, pair.model)
    fig = plots.plot_comparison({"open loop": pair, "MPC": later}, target=TARGET)
    plane, kp, kc = fig.axes
    legend = plane.get_legend()
    drawn = dict(zip((t.get_text().split(" (")[0] for t in legend.get_texts()), legend.legend_handles))
    key = {f"variant:{k}": _look(drawn[name]) for k, name in enumerate(("open loop", "MPC"))}
    assert key["variant:0"] != key["variant:1"]
    for k in (0, 1):
        paths = [l for l in plane.lines if str(l.get_gid()).startswith("path:") and l.get_gid().endswith(f":{k}")]
        name = ("open loop", "MPC")[k]
        controls = [l for ax in (kp, kc) for l in ax.lines if l.get_gid() in {f"{c}:{j}{name}" for c in ("kappa_p", "kappa_c") for j in (0, 1)}]
        assert len(paths) == 3 and len(controls) == 4
        style, width, alpha = key[f"variant:{k}"]
        assert {(l.get_linestyle(), l.get_alpha() or 1.0) for l in paths + controls} == {(style, alpha)}
    wide = [l.get_linewidth() for l in plane.lines if l.get_gid() == "path:evader:0:1"]
    assert wide == [key["variant:1"][1]]  # the band is as wide as its key says


def test_plot_waypoints(single, herd, tmp_path):
    waypoints = [(3, 3), (4.5, 5), (6, 1), (9, 3), (7.5, 5), (6, 7)]
    path = tmp_path / "waypoints.png"
    fig = plots.plot_waypoints(single, waypoints, path=path)
    _png(path)
    assert len(fig.axes) == 2
    plane = fig.axes[0]
    np.testing.assert_allclose(_line(plane, "waypoints"), waypoints)
    _assert_endpoints(plane, single)
    # Circles at the switching times found in the controls: t_on and t_off.
    exact, rows = _at(single, [T_ON, T_OFF])
    np.testing.assert_allclose(_line(plane, "marks:evader:0"), exact.evader_positions()[rows, 0], atol=1e-6)
    assert [t.get_text() for t in plane.texts] == [str(k) for k in range(1, 7)]
    fig = plots.plot_waypoints(herd, waypoints[:2], switch_times=[1.0, 2.0], path=tmp_path / "w2.png")
    _png(tmp_path / "w2.png")


def test_plot_all(herd, single, tmp_path):
    paths = plots.plot_all(herd, "guidance", (4, 4), tmp_path / "run", thresholds=(0.3, 0.27))
    assert set(paths) == {"trajectory", "herd"}
    assert paths["herd"] == tmp_path / "run_herd.png"
    for p in paths.values():
        _png(p)
    paths = plots.plot_all(single, "stabilization", (1, 1), str(tmp_path) + "/")
    assert set(paths) == {"trajectory"} and paths["trajectory"] == tmp_path / "trajectory.png"
    _png(paths["trajectory"])


def test_closest_approach_marked(single):
    """The first pass within the tolerance is marked where the evader is then, above the paths."""
    fig = plots.plot_trajectory(single, target=TARGET, reach_tolerance=0.05)
    approach = single.closest_approach(TARGET, 0.05)
    mark = _line(fig.axes[0], "closest")
    # Where the barycenter is at that time: as far from the target as the rule says, near the sampled path.
    assert np.linalg.norm(mark[0] - np.asarray(TARGET)) == pytest.approx(approach["distance"], abs=1e-9)
    assert np.min(np.linalg.norm(single.barycenter() - mark[0], axis=1)) < 0.02
    assert f"t = {approach['time']:.4g}" in _artist(fig.axes[0], "closest").get_label()
    # The target stays on top of every marker (end circles and the closest approach included).
    ax = fig.axes[0]
    assert _artist(ax, "target").get_zorder() > max(l.get_zorder() for l in ax.lines if l.get_gid() != "target")
    # A window that ends before the approach has no mark.
    early = plots.plot_trajectory(single, target=TARGET, reach_tolerance=0.05, time_windows=[(0.0, approach["time"] / 2)])
    assert not [l for l in early.axes[0].lines if l.get_gid() == "closest"]


def test_equal_controls_told_apart():
    """Two drivers with the same controls: their lines differ in dash pattern and width, and in colour."""
    model = HerdingModel(2, 1)
    x0 = model.initial_state([[-3, 0.5], [-3, -0.5]], [[0, 0]])
    same = simulate(model, x0, PiecewiseSchedule([0, 4], [[1.0], [1.0]], [[0.5], [0.5]]), 4.0, samples=41)
    fig = plots.plot_trajectory(same)
    a, b = (_artist(fig.axes[1], f"kappa_p:{j}") for j in (0, 1))
    assert a.get_color() != b.get_color() and a.get_linestyle() != b.get_linestyle() and a.get_linewidth() > b.get_linewidth()


def test_stabilization_windows_follow_the_captions():
    from problems import catalog

    assert plots.stabilization_windows(60.0, catalog.caption_split("fig11", 60.0)) == [(0.0, 10.0), (10.0, 60.0)]
    assert plots.stabilization_windows(60.0, catalog.caption_split("fig12", 60.0)) == [(0.0, 25.0), (25.0, 60.0)]
    assert plots.stabilization_windows(40.0, catalog.caption_split("fig15", 40.0)) == [(0.0, 20.0), (20.0, 40.0)]
    # No caption (a user's problem), or a horizon shorter than the caption's cut: a quarter of the horizon.
    assert plots.stabilization_windows(40.0, catalog.caption_split("mine", 40.0)) == [(0.0, 10.0), (10.0, 40.0)]
    assert plots.stabilization_windows(8.0, catalog.caption_split("fig11", 8.0)) == [(0.0, 2.0), (2.0, 8.0)]
    with pytest.raises(ValueError, match="inside"):
        plots.stabilization_windows(8.0, 9.0)


def test_scaling_draws_unconverged_rows_as_bounds(tmp_path):
    rows = [{"N": 4, "success": True, "total_s": 2.0, "peak_gb": 0.1}, {"N": 8, "success": True, "total_s": 8.0, "peak_gb": 0.2},
            {"N": 16, "success": False, "total_s": 900.0, "peak_gb": 3.0}]
    study = {"rows": rows, "time_exponent": 2.0, "memory_exponent": 1.0, "target": {"N": 64, "seconds": 600.0, "peak_gb": 8.0}}
    fig = plots.plot_scaling(study, path=tmp_path / "scaling.png")
    _png(tmp_path / "scaling.png")
    for ax, key in zip(fig.axes, ("total_s", "peak_gb")):
        measured = next(l for l in ax.lines if l.get_label() == "converged")
        assert list(measured.get_xdata()) == [4, 8]  # the unconverged N = 16 is not drawn as a measurement
        assert _line(ax, "bound").tolist() == [[16, rows[2][key]]]
        assert len(ax.texts) == 1  # its arrow: at least this much
    assert "Radau" in fig._suptitle.get_text()  # rows without a transcription are collocation's
    rows = [r | {"transcription": "single-shooting"} for r in rows]
    assert "single shooting" in plots.plot_scaling(study | {"rows": rows})._suptitle.get_text()
