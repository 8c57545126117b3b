"""``gbr animate``: a GIF of fps x duration frames of a result folder, written atomically; bad input is BadInput."""

import argparse
import json
import os
import re
import shutil
import stat
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from problems.app import animate as anim
from problems.app.animate import animate, cmd_animate, configure_parser
from problems.app.errors import BadInput
from problems.app.staging import MARKER

FPS, DURATION, FRAMES = 5, 2, 10
SIZE = (640, 720)


@pytest.fixture(scope="module")
def fig3(tmp_path_factory):
    """``gbr simulate fig3``'s output folder: trajectory.csv and summary.json (no target recorded)."""
    from problems.app.cli import main

    out = tmp_path_factory.mktemp("fig3") / "out"
    assert main(["simulate", "fig3", "--out", str(out), "--no-plot", "--quiet"]) == 0
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "summary.json", "trajectory.csv"]
    return out


@pytest.fixture
def result(fig3, tmp_path):
    """A private copy of the fig3 folder, to write into."""
    return shutil.copytree(fig3, tmp_path / "result")


def _parse(*argv):
    p = argparse.ArgumentParser()
    configure_parser(p)
    return p.parse_args([str(a) for a in argv])


def _gold(frame):
    """Pixels of the target's gold star."""
    rgb = np.asarray(frame.convert("RGB")).astype(int)
    return np.count_nonzero((rgb[..., 0] > 230) & (rgb[..., 1] > 185) & (rgb[..., 1] < 235) & (rgb[..., 2] < 70))


def _leftovers(folder):
    """Scratch left in ``folder`` (hidden names; gbr's ownership marker is not scratch)."""
    return [p.name for p in folder.iterdir() if p.name.startswith(".") and p.name != MARKER]


def test_gif_has_fps_times_duration_frames_and_the_target(result, tmp_path):
    summary = json.loads((result / "summary.json").read_text())
    summary["objective"] = {"target": [-1.0, 1.0]}  # as a solve records it
    (result / "summary.json").write_text(json.dumps(summary))
    path = animate(result, tmp_path / "a.gif", fps=FPS, duration=DURATION)
    assert path == tmp_path / "a.gif" and path.is_file()
    with Image.open(path) as im:
        assert im.format == "GIF" and im.size == SIZE
        assert im.n_frames == FRAMES
        assert im.info["duration"] == 1000 // FPS
        assert _gold(im) > 20
        first = np.asarray(im.convert("RGB"))
        im.seek(FRAMES - 1)
        assert not np.array_equal(first, np.asarray(im.convert("RGB")))  # the agents moved
    assert _leftovers(tmp_path) == []
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~_umask()


def _umask():
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def test_command_writes_animation_gif_in_the_folder(result, capsys):
    args = _parse(result, "--fps", FPS, "--duration", DURATION)
    assert args.out is None and args.format is None
    assert cmd_animate(args) == 0
    path = result / "animation.gif"
    assert f"wrote {path} ({FRAMES} frames" in capsys.readouterr().out
    with Image.open(path) as im:
        assert im.n_frames == FRAMES and im.size == SIZE
        assert _gold(im) == 0  # a simulation's summary records no target: none is drawn
    assert _leftovers(result) == []


def test_defaults():
    args = _parse("somewhere")
    assert (args.result, args.fps, args.duration, args.out, args.format) == ("somewhere", 20, 8.0, None, None)
    assert args.func is cmd_animate


@pytest.mark.parametrize("change, message", [
    ({"fps": 0}, r"--fps must be a number > 0"),
    ({"fps": -3}, r"--fps must be a number > 0"),
    ({"fps": float("nan")}, r"--fps must be a number > 0"),
    ({"duration": 0}, r"--duration must be a number of seconds > 0"),
    ({"fps": 100, "duration": 30}, r"3000 frames, more than 2000: lower --fps or --duration"),
    ({"fps": 1, "duration": 1}, r"fewer than 2: raise --fps or --duration"),
    ({"fmt": "avi"}, r"unknown --format 'avi': use gif or mp4"),
])
def test_bad_options(result, change, message):
    options = {"fps": FPS, "duration": DURATION, **change}
    with pytest.raises(BadInput, match=message):
        animate(result, **options)


def test_bad_folders(result, tmp_path):
    with pytest.raises(BadInput, match=r"no such folder; give a folder that gbr solve, gbr simulate or gbr mpc wrote"):
        animate(tmp_path / "missing", fps=FPS, duration=DURATION)
    # a folder missed by a few letters (out/fig7-mpc for gbr mpc's out/fig7-K40-mpc) is pointed at
    written = shutil.copytree(result, tmp_path / "fig7-K40-mpc")
    with pytest.raises(BadInput, match=rf"fig7-mpc: no such folder \(did you mean {re.escape(str(written))}\?\); give a folder that gbr solve"):
        animate(tmp_path / "fig7-mpc", fps=FPS, duration=DURATION)
    with pytest.raises(BadInput, match=r"not a folder"):
        animate(result / "summary.json", fps=FPS, duration=DURATION)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(BadInput, match=r"holds no trajectory.csv; give a folder that gbr solve, gbr simulate or gbr mpc wrote"):
        animate(empty, fps=FPS, duration=DURATION)
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "trajectory.csv").write_text("x,y\n1,2\n3,4\n")
    with pytest.raises(BadInput, match=r"trajectory.csv: not a trajectory.csv .*give a trajectory.csv that gbr wrote"):
        animate(broken, fps=FPS, duration=DURATION)
    (broken / "trajectory.csv").write_text("t,driver1_x,driver1_y\n0,1,2\n1,3,4\n")
    with pytest.raises(BadInput, match=r"has no driver1_x or no evader1_x column"):
        animate(broken, fps=FPS, duration=DURATION)
    (result / "summary.json").write_text("{not json")
    with pytest.raises(BadInput, match=r"summary.json: not valid JSON"):
        animate(result, fps=FPS, duration=DURATION)


def test_bad_out(result, tmp_path):
    with pytest.raises(BadInput, match=r"does not end in .gif.* name it a.gif"):
        animate(result, tmp_path / "a.png", fps=FPS, duration=DURATION)
    with pytest.raises(BadInput, match=r"is a folder: give a file name"):
        animate(result, tmp_path, fps=FPS, duration=DURATION, fmt=None)


def test_mp4_is_refused_without_ffmpeg(result, monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda name, *a, **k: None)
    with pytest.raises(BadInput, match=r"--format mp4 needs ffmpeg, which is not on the PATH: install ffmpeg or use --format gif"):
        animate(result, fps=FPS, duration=DURATION, fmt="mp4")
    with pytest.raises(BadInput, match=r"needs ffmpeg"):  # the suffix of --out chooses mp4
        cmd_animate(_parse(result, "--out", result / "a.mp4", "--fps", FPS, "--duration", DURATION))
    assert not (result / "a.mp4").exists()


@pytest.fixture
def fake_ffmpeg(tmp_path, monkeypatch):
    """A stand-in ffmpeg on the PATH that stores the raw frames it is sent in its last argument."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    fake = bin_dir / "ffmpeg"
    fake.write_text('#!/bin/sh\nfor last; do :; done\ncat > "$last"\n')
    fake.chmod(0o755)
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    return fake


def test_mp4_frames_are_piped_to_ffmpeg(result, tmp_path, fake_ffmpeg):
    """One RGBA frame of the figure's size each (the size ffmpeg is told)."""
    path = animate(result, tmp_path / "a.mp4", fps=FPS, duration=DURATION, fmt=None)
    assert path.stat().st_size == FRAMES * SIZE[0] * SIZE[1] * 4
    assert _leftovers(tmp_path) == []


class _Scene:
    """A stand-in for the animation's figure that is quick to make; frame 3 is interrupted."""

    def __init__(self, *args, **kwargs):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.fig = Figure(figsize=(1, 1), dpi=100)
        FigureCanvasAgg(self.fig)

    def render(self, k):
        if k == 3:
            raise KeyboardInterrupt
        return np.full((100, 100, 4), 255, np.uint8)


def test_a_failure_keeps_the_old_file(result, monkeypatch):
    old = result / "animation.gif"
    old.write_bytes(b"old")
    monkeypatch.setattr(anim, "_Frames", _Scene)
    with pytest.raises(KeyboardInterrupt):
        animate(result, fps=FPS, duration=DURATION)
    assert old.read_bytes() == b"old"
    assert _leftovers(result) == []
    monkeypatch.setattr(_Scene, "render", lambda self, k: np.full((100, 100, 4), 255, np.uint8))
    animate(result, fps=FPS, duration=DURATION)  # and a run that ends replaces it
    with Image.open(old) as im:
        assert im.n_frames >= 1 and im.size == (100, 100)


def test_an_interrupted_mp4_leaves_nothing(result, tmp_path, fake_ffmpeg, monkeypatch):
    monkeypatch.setattr(anim, "_Frames", _Scene)
    with pytest.raises(KeyboardInterrupt):
        animate(result, tmp_path / "a.mp4", fps=FPS, duration=DURATION, fmt="mp4")
    assert not (tmp_path / "a.mp4").exists() and _leftovers(tmp_path) == []


def test_import_has_no_side_effects():
    code = "import sys, problems.app.animate; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    assert out.stdout.strip() == "False"


def test_target_only_when_recorded():
    assert anim._target({"objective": {"target": [1, 2]}}) == (1.0, 2.0)
    assert anim._target({"miss": 1.4, "closest_approach": {"distance": 0.01}}) is None
    assert anim._target({"objective": {"kind": "guidance"}}) is None


def test_the_one_reader_of_trajectory_csv_reads_back_what_gbr_wrote(tmp_path):
    """problems.app.trajectory_file: the arrays and the layout of a trajectory.csv, as Trajectory.write_csv wrote them."""
    from models import HerdingModel, PiecewiseSchedule, simulate
    from problems.app.trajectory_file import read_trajectory

    model = HerdingModel(2, 3)
    x0 = model.initial_state([[-3, 0.5], [-3, -0.5]], [[0, 0], [0.1, 0], [0, 0.1]])
    traj = simulate(model, x0, PiecewiseSchedule([0, 1, 2], [[1, 0.5], [1, 1]], [[0.5, 0], [-0.5, 0]]), 2.0, samples=21)
    traj.write_csv(tmp_path / "trajectory.csv")
    data = read_trajectory(tmp_path / "trajectory.csv")
    assert (data.n_drivers, data.n_evaders) == (2, 3)
    for name in ("times", "states", "kappa_p", "kappa_c"):
        np.testing.assert_allclose(getattr(data, name), getattr(traj, name), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(data.trajectory().herd_radius(), traj.herd_radius(), rtol=1e-12)
    (tmp_path / "trajectory.csv").write_text("t,driver1_x,driver1_y,driver1_vx,driver1_vy,evader1_x\n0,1,2,0,0,1\n1,3,4,0,0,1\n")
    with pytest.raises(ValueError, match=r"has no column evader1_y; give a trajectory.csv that gbr wrote"):
        read_trajectory(tmp_path / "trajectory.csv")
