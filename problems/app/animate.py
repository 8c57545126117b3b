"""``gbr animate RESULT_DIR``: an animation of a solve's, a simulation's or a closed loop's (``gbr mpc``) output folder.

Reads the folder's ``trajectory.csv`` (and ``summary.json`` when there is one) and writes a GIF
(Pillow, through matplotlib's :class:`~matplotlib.animation.PillowWriter`) or, when ``ffmpeg``
is on the PATH, an MP4.  One frame shows the plane, in the colours of the PNG plots
(:mod:`problems.app.drawing`): every agent at its current position (a circle) with a trail of its
recent path, its start (a faint square), the evaders' barycenter for more than two evaders, the
target (a gold star) when ``summary.json`` records one (``objective.target``: solves; a
simulation's summary records none, so none is drawn), and a time stamp.  Below it, the controls
kappa_p and kappa_c of every driver as steps against time, with a cursor at the frame's time.

The run's time [t_0, t_f] is mapped linearly onto ``fps * duration`` frames: the first frame is at
t_0, the last at t_f.  Positions between the CSV's rows are cubic Hermite interpolants of the
positions with the velocities in the state (as the PNG plots fill them in).

Importing this module has no side effects: matplotlib (Agg backend) is loaded by :func:`animate`.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path
from types import SimpleNamespace

from .errors import BadInput

__all__ = ["animate", "configure_parser", "cmd_animate", "DEFAULT_FPS", "DEFAULT_DURATION", "MAX_FRAMES", "FORMATS"]

DEFAULT_FPS = 20
DEFAULT_DURATION = 8.0
MAX_FRAMES = 2000
FORMATS = ("gif", "mp4")
# Frame size: 6.4 x 7.2 inches at 100 dpi, 640 x 720 pixels (even, as H.264's yuv420p needs).
_FIGSIZE = (6.4, 7.2)
_DPI = 100
# A trail shows this fraction of the run (the last 20 % of [t_0, t_f] before the frame's time).
_TRAIL_FRACTION = 0.2
# Interpolated positions per run: at least this many, and at least 4 per frame, for smooth trails.
_MIN_SAMPLES = 1001


# --------------------------------------------------------------------------- input


def _frame_count(fps, duration) -> int:
    try:
        fps, duration = float(fps), float(duration)
    except (TypeError, ValueError):
        raise BadInput(f"--fps and --duration must be numbers, not {fps!r} and {duration!r}") from None
    if not (math.isfinite(fps) and fps > 0):
        raise BadInput(f"--fps must be a number > 0, not {fps:g}: give e.g. --fps {DEFAULT_FPS}")
    if not (math.isfinite(duration) and duration > 0):
        raise BadInput(f"--duration must be a number of seconds > 0, not {duration:g}: give e.g. --duration {DEFAULT_DURATION:g}")
    product = fps * duration
    if not math.isfinite(product):  # each finite, their product not (1e308 x 8): far more than the cap
        raise BadInput(f"--fps {fps:g} x --duration {duration:g} gives more than {MAX_FRAMES} frames: lower --fps or --duration")
    frames = math.floor(product + 0.5)
    if frames > MAX_FRAMES:
        raise BadInput(f"--fps {fps:g} x --duration {duration:g} gives {frames} frames, more than {MAX_FRAMES}: "
                       "lower --fps or --duration")
    if frames < 2:
        raise BadInput(f"--fps {fps:g} x --duration {duration:g} gives {frames} frame(s), fewer than 2: "
                       "raise --fps or --duration")
    return frames


def _format(fmt, path) -> str:
    """The output format: ``fmt`` when given, else from the suffix of ``path`` (``.mp4``), else gif."""
    if fmt is None:
        fmt = "mp4" if path is not None and Path(path).suffix.lower() == ".mp4" else "gif"
    fmt = str(fmt).lower()
    if fmt not in FORMATS:
        raise BadInput(f"unknown --format {fmt!r}: use gif or mp4")
    if path is not None and Path(path).suffix.lower() != f".{fmt}":
        raise BadInput(f"--out {path} does not end in .{fmt}, the --format's suffix: "
                       f"name it {Path(path).with_suffix('.' + fmt).name} or give the --format of its suffix")
    if fmt == "mp4" and shutil.which("ffmpeg") is None:
        raise BadInput("--format mp4 needs ffmpeg, which is not on the PATH: install ffmpeg or use --format gif")
    return fmt


def _read_result(result_dir):
    """(:class:`~problems.app.trajectory_file.TrajectoryFile`, summary) of an output folder; BadInput when it is not one."""
    folder = Path(result_dir)
    fix = "give a folder that gbr solve, gbr simulate or gbr mpc wrote"
    if not folder.exists():
        raise BadInput(f"{folder}: no such folder{_near(folder)}; {fix}")
    if not folder.is_dir():
        raise BadInput(f"{folder}: not a folder; {fix}")
    csv = folder / "trajectory.csv"
    if not csv.is_file():
        raise BadInput(f"{folder}: holds no trajectory.csv; {fix}")
    from .trajectory_file import read_trajectory

    try:
        data = read_trajectory(csv)
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    summary = {}
    summary_path = folder / "summary.json"
    if summary_path.is_file():
        try:
            summary = json.loads(summary_path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise BadInput(f"{summary_path}: not valid JSON ({exc}); rerun the solve or simulation, or delete it") from None
        if not isinstance(summary, dict):
            raise BadInput(f"{summary_path}: not a JSON object; rerun the solve or simulation, or delete it")
    return data, summary


def _near(folder: Path) -> str:
    """``" (did you mean out/fig7-K40-mpc?)"``: the output folders beside a missing one whose names are close to its name."""
    import difflib

    parent = folder.parent
    if not parent.is_dir():
        return ""
    siblings = [p.name for p in parent.iterdir() if (p / "trajectory.csv").is_file()]
    close = difflib.get_close_matches(folder.name, siblings, n=3, cutoff=0.6)
    return f" (did you mean {', '.join(str(parent / name) for name in close)}?)" if close else ""


def _target(summary):
    """The target recorded in ``summary.json`` (``objective.target``), or None: nothing else is inferred."""
    objective = summary.get("objective")
    target = objective.get("target") if isinstance(objective, dict) else None
    try:
        x, y = (float(v) for v in target)
    except (TypeError, ValueError):
        return None
    return (x, y) if math.isfinite(x) and math.isfinite(y) else None


def _equal_aspect(ax):
    """Widen the x or the y limits of ``ax`` about their centre so that one unit is as long on both axes."""
    box = ax.get_window_extent()
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    if box.width <= 0 or box.height <= 0:
        return
    scale = max((x1 - x0) / box.width, (y1 - y0) / box.height)  # data units per pixel
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    ax.set_xlim(cx - scale * box.width / 2, cx + scale * box.width / 2)
    ax.set_ylim(cy - scale * box.height / 2, cy + scale * box.height / 2)


def _time_format(step):
    """A format for the time stamp with enough decimals that consecutive frames differ."""
    decimals = min(6, max(1, math.ceil(-math.log10(step)) + 1)) if step > 0 else 2
    return f"{{:.{decimals}f}}"


# --------------------------------------------------------------------------- drawing


class _Frames:
    """The figure of one animation: drawn once; :meth:`show` moves its artists to a frame."""

    def __init__(self, t, states, kappa_p, kappa_c, M, N, frame_times, summary, title):
        import numpy as np
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import LineCollection
        from matplotlib.figure import Figure
        from matplotlib.lines import Line2D

        from . import drawing

        t0, tf = float(t[0]), float(t[-1])
        span = tf - t0
        grid = np.union1d(np.union1d(t, frame_times), np.linspace(t0, tf, max(_MIN_SAMPLES, 4 * len(frame_times))))
        positions = drawing.hermite_states(SimpleNamespace(times=t, states=states), grid).reshape(len(grid), M + N, 4)[:, :, :2]
        self.grid = grid
        self.trail = _TRAIL_FRACTION * span
        self.frame_rows = np.searchsorted(grid, frame_times)
        self.stamp = _time_format(span / max(len(frame_times) - 1, 1))
        self.tf_text = self.stamp.format(tf)
        target = _target(summary)

        # Groups of agents drawn alike, as drawing.draw_agents draws them: (role, index, colour, (n, g, 2)
        # positions on the grid).  A herd's evaders share one colour: one group, drawn by two artists.
        herd = N > drawing.FEW_EVADERS
        groups = [("driver", j, drawing.driver_color(j), positions[:, j:j + 1]) for j in range(M)]
        if herd:
            groups.append(("evader", 0, drawing.evader_color(0, N), positions[:, M:]))
        else:
            groups += [("evader", i, drawing.evader_color(i, N), positions[:, M + i:M + i + 1]) for i in range(N)]
        if N > 2:
            groups.append(("barycenter", 0, drawing.BARYCENTER_COLOR, positions[:, M:].mean(axis=1, keepdims=True)))
        self.groups = groups

        fig = Figure(figsize=_FIGSIZE, dpi=_DPI, layout="constrained")
        FigureCanvasAgg(fig)  # an Agg canvas of its own (no pyplot): blitting needs its buffer
        spec = fig.add_gridspec(3, 1, height_ratios=[3.4, 0.62, 0.62])
        ax = fig.add_subplot(spec[0])
        ax_p = fig.add_subplot(spec[1])
        ax_c = fig.add_subplot(spec[2], sharex=ax_p)

        # The plane: limits from the whole run (and the target), fixed for every frame.
        points = positions.reshape(-1, 2)
        if target is not None:
            points = np.vstack([points, target])
        lo, hi = points.min(axis=0), points.max(axis=0)
        pad = 0.08 * np.maximum(hi - lo, 1e-9) + 1e-3 * max(float(np.max(np.abs(points))), 1.0)
        ax.set_xlim(lo[0] - pad[0], hi[0] + pad[0])
        ax.set_ylim(lo[1] - pad[1], hi[1] + pad[1])
        ax.set_autoscale_on(False)
        ax.set_xlabel("x")
        ax.set_ylabel("y")
        ax.grid(True, alpha=0.3)

        self.trails, self.heads = [], []
        for role, k, color, p in groups:
            many = p.shape[1] > 1
            count = {"driver": M, "evader": N, "barycenter": 1}[role]
            layer = drawing.LAYER[role]
            width = 0.9 if many else (2.0 if role == "barycenter" else 1.6)
            size = 4 if many else 7
            label = drawing.agent_label(role, k, count)
            ax.plot(p[0, :, 0], p[0, :, 1], marker="s", markersize=size, color=color, markeredgecolor="black",
                    markeredgewidth=0.6, linestyle="none", alpha=0.5, zorder=3 + layer)
            if many:
                trail = LineCollection([], colors=color, linewidths=width, alpha=0.7, label=label, zorder=2 + layer)
                ax.add_collection(trail, autolim=False)
            else:
                trail, = ax.plot([], [], linestyle="-", color=color, linewidth=width, label=label, zorder=2 + layer)
            head, = ax.plot([], [], marker="o", markersize=size, color=color, markeredgecolor="black",
                            markeredgewidth=0.6, linestyle="none", zorder=6 + layer)
            self.trails.append(trail)
            self.heads.append(head)
        drawing.draw_target(ax, target)
        drawing.draw_world(ax, summary.get("world"))  # obstacles, fences and a pen, recorded by the solve
        stars = [a for a in ax.get_lines() if a.get_gid() == "target"]
        # The legend shows lines (a collection's default legend entry is a patch).
        handles = [a if isinstance(a, Line2D) else Line2D([], [], color=a.get_color()[0], linewidth=a.get_linewidth()[0],
                                                          alpha=a.get_alpha(), label=a.get_label())
                   for a in self.trails if a.get_label()]
        handles += stars
        handles += [Line2D([], [], marker="s", color="gray", markeredgecolor="black", alpha=0.5, linestyle="none",
                           label="start"),
                    Line2D([], [], marker="o", color="gray", markeredgecolor="black", linestyle="none", label="now")]
        ax.legend(handles=handles, labels=[h.get_label() for h in handles], loc="upper center",
                  bbox_to_anchor=(0.5, -0.11), ncol=min(4, len(handles)), fontsize=8, frameon=False)
        # The time stamp, above the plane's right corner: it hides nothing.
        self.clock = ax.text(1.0, 1.015, "", transform=ax.transAxes, ha="right", va="bottom", fontsize=10,
                             family="monospace", zorder=10)

        # The controls: the PNGs' steps (drawing.draw_controls), with a cursor at the frame's time.
        controls = SimpleNamespace(times=t, kappa_p=kappa_p, kappa_c=kappa_c, final_time=tf,
                                   model=SimpleNamespace(n_drivers=M))
        drawing.draw_controls(ax_p, controls, "kappa_p", labels=False)
        drawing.draw_controls(ax_c, controls, "kappa_c", labels=False)
        ax_p.tick_params(labelbottom=False)
        ax_p.set_xlabel("")
        low, high = float(np.min(kappa_c)), float(np.max(kappa_c))
        margin = 0.08 * (high - low) if high > low else max(0.1, 0.1 * abs(high))
        ax_c.set_ylim(low - margin, high + margin)
        for a in (ax_p, ax_c):
            a.set_autoscale_on(False)
        self.cursors = [a.axvline(t0, color="black", linewidth=1.0, alpha=0.7, zorder=5) for a in (ax_p, ax_c)]
        fig.suptitle(title, fontsize=11)

        # Lay the figure out once (constrained layout is slow: it measures every label), give the plane an
        # equal aspect by widening its limits to its box, and keep that layout for every frame.
        self.show(len(frame_times) - 1)
        fig.get_layout_engine().execute(fig)
        _equal_aspect(ax)
        fig.set_layout_engine("none")
        self.fig = fig
        # Blitting: everything but the moving artists is drawn once, into a background, and each
        # frame draws only those over it.
        self.moving = sorted([*self.trails, *self.heads, *self.cursors, self.clock, *stars],
                             key=lambda a: a.get_zorder())
        for a in self.moving:
            a.set_visible(False)
        fig.canvas.draw()
        self.background = fig.canvas.copy_from_bbox(fig.bbox)
        for a in self.moving:
            a.set_visible(True)

    def render(self, k):
        """Frame ``k`` as an (height, width, 4) uint8 RGBA array (a view of the canvas: copy it to keep it)."""
        import numpy as np

        self.show(k)
        canvas = self.fig.canvas
        canvas.restore_region(self.background)
        for a in self.moving:
            self.fig.draw_artist(a)
        return np.asarray(canvas.buffer_rgba())

    def show(self, k):
        """Move the artists to frame ``k``."""
        row = int(self.frame_rows[k])
        now = float(self.grid[row])
        first = int(self.grid.searchsorted(now - self.trail))
        for (_, _, _, p), trail, head in zip(self.groups, self.trails, self.heads):
            if p.shape[1] > 1:
                trail.set_segments(p[first:row + 1].transpose(1, 0, 2))
            else:
                trail.set_data(p[first:row + 1, 0, 0], p[first:row + 1, 0, 1])
            head.set_data(p[row, :, 0], p[row, :, 1])
        for cursor in self.cursors:
            cursor.set_xdata([now, now])
        self.clock.set_text(f"t = {self.stamp.format(now)} / {self.tf_text}")


def _writer(fmt, fps):
    """A matplotlib movie writer that takes the frames as RGBA arrays (:meth:`add`).

    gif: matplotlib's PillowWriter, keeping each frame in one palette as it comes (made by
    :meth:`set_palette` from a few frames spread over the run): a palette frame takes a quarter of
    the memory of an RGB one, and one palette keeps the colours from flickering between frames.
    mp4: matplotlib's FFMpegWriter (H.264, yuv420p), the raw frames piped to ffmpeg.
    """
    import numpy as np
    from matplotlib.animation import FFMpegWriter, PillowWriter
    from PIL import Image

    class _Gif(PillowWriter):
        def set_palette(self, samples):
            """The one palette of every frame: 255 colours of ``samples`` (RGBA frames) stacked."""
            montage = Image.fromarray(np.concatenate([s[:, :, :3] for s in samples], axis=0), "RGB")
            self._palette = montage.quantize(colors=255, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)

        def add(self, rgba):
            frame = Image.fromarray(rgba[:, :, :3].copy(), "RGB")
            self._frames.append(frame.quantize(palette=self._palette, dither=Image.Dither.NONE))

    class _Mp4(FFMpegWriter):
        def add(self, rgba):
            self._proc.stdin.write(rgba.tobytes())

    return _Gif(fps=fps) if fmt == "gif" else _Mp4(fps=fps, codec="h264")


# --------------------------------------------------------------------------- library


def _destination(out: Path, force: bool) -> Path:
    """The file to write: a symbolic link followed (the file it names is written; the link stays); an existing file only
    when gbr wrote the folder it is in (:mod:`problems.app.staging`'s marker, its own or its reproduce tree's), or ``force``."""
    from .staging import KINDS, owner

    if out.is_symlink():
        target = out.resolve()
        if not target.parent.is_dir():
            raise BadInput(f"--out {out}: a symbolic link to {target}, whose folder does not exist; give another file name")
        out = target
    if out.exists() and not out.is_dir() and not force:
        folder = out.parent
        mark = owner(folder) or (owner(folder.parent) if (owner(folder.parent) or {}).get("kind") == "reproduce" else None)
        if mark is None:
            raise BadInput(f"--out {out}: the file exists, in a folder gbr did not write; give a new file name, or add --force to "
                           f"replace it ({', '.join(KINDS)} folders of gbr's are written over without asking)")
    return out


def animate(result_dir, path=None, fps=DEFAULT_FPS, duration=DEFAULT_DURATION, fmt="gif", force=False) -> Path:
    """Write an animation of the output folder ``result_dir``; return the file's path.

    Parameters
    ----------
    result_dir : folder written by ``gbr solve``, ``gbr simulate`` or ``gbr mpc`` (``trajectory.csv``, ``summary.json``)
    path : the file to write (default ``result_dir/animation.gif``, or ``.mp4``); written atomically,
        through a temporary file beside it and a rename
    fps : frames per second of the animation
    duration : seconds of animation; ``fps * duration`` frames (rounded) (2 ... 2000), the run's time
        mapped linearly onto them
    fmt : ``"gif"`` (Pillow) or ``"mp4"`` (needs ``ffmpeg`` on the PATH); None: from ``path``'s suffix

    Raises
    ------
    BadInput : no such folder, no or a broken trajectory.csv, fps or duration not > 0, too many
        frames, an unknown format, a path whose suffix is not the format's, mp4 without ffmpeg
    """
    frames = _frame_count(fps, duration)
    if path is not None and Path(path).is_dir():
        raise BadInput(f"--out {path} is a folder: give a file name such as {Path(path) / 'animation.gif'}")
    fmt = _format(fmt, path)
    data, summary = _read_result(result_dir)
    M, N, t, states, kappa_p, kappa_c = data.n_drivers, data.n_evaders, data.times, data.states, data.kappa_p, data.kappa_c
    out = _destination(Path(path) if path is not None else Path(result_dir) / f"animation.{fmt}", force)

    import matplotlib

    matplotlib.use("Agg")
    import numpy as np

    fps = float(fps)
    frame_times = np.linspace(float(t[0]), float(t[-1]), frames)
    name = summary.get("name") or Path(result_dir).resolve().name
    details = ", ".join(str(summary[k]) for k in ("size", "kind") if summary.get(k))
    title = f"{name} ({details})" if details else str(name)
    scene = _Frames(t, states, kappa_p, kappa_c, M, N, frame_times, summary, title)

    from . import interrupts, scratch

    out.parent.mkdir(parents=True, exist_ok=True)
    scratch.remove_stale(out.parent)  # what a killed animation left here
    # The scratch file is named with this pid (its parent, or the next run, removes it if this process is killed), and
    # replaces the animation only once it is whole.
    with scratch.replacing(out, suffix=f".{fmt}") as (fd, tmp):
        os.close(fd)
        writer = _writer(fmt, fps)
        settings = {"savefig.bbox": None}
        if fmt == "mp4":
            settings["animation.ffmpeg_path"] = shutil.which("ffmpeg")
        with matplotlib.rc_context(settings):
            writer.setup(scene.fig, tmp, dpi=_DPI)
            if fmt == "gif":
                writer.set_palette([scene.render(k).copy() for k in np.unique(np.linspace(0, frames - 1, 5).round().astype(int))])
            try:
                interrupts.phase("frames")
                for k in range(frames):
                    writer.add(scene.render(k))
            except BaseException:
                proc = getattr(writer, "_proc", None)
                if proc is not None:  # mp4: stop ffmpeg; the scratch file is removed on the way out
                    proc.kill()
                    proc.wait()
                raise
            interrupts.phase("encoding")
            writer.finish()
    return out


# --------------------------------------------------------------------------- command line


def configure_parser(p) -> None:
    """The arguments of ``gbr animate`` on the sub-parser ``p``; sets ``func`` to :func:`cmd_animate`."""
    p.add_argument("result", metavar="RESULT_DIR", help="an output folder of gbr solve, gbr simulate or gbr mpc (trajectory.csv, summary.json)")
    p.add_argument("--force", action="store_true", help="replace --out even when it is a file in a folder gbr did not write")
    p.add_argument("--fps", type=float, default=DEFAULT_FPS, help=f"frames per second (default {DEFAULT_FPS})")
    p.add_argument("--duration", type=float, default=DEFAULT_DURATION, metavar="S",
                   help=f"seconds of animation, the run's time mapped onto them: fps x S frames, at most {MAX_FRAMES} "
                        f"(default {DEFAULT_DURATION:g})")
    p.add_argument("--out", metavar="FILE", help="the file to write (default RESULT_DIR/animation.gif, or .mp4)")
    p.add_argument("--format", choices=FORMATS, help="gif (default; Pillow) or mp4 (needs ffmpeg); default: from --out's suffix")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=cmd_animate)


def cmd_animate(args) -> int:
    """``gbr animate``: write the animation and say where it went."""
    out = animate(args.result, path=args.out, fps=args.fps, duration=args.duration, fmt=args.format, force=args.force)
    if not getattr(args, "quiet", False):
        frames = _frame_count(args.fps, args.duration)
        print(f"wrote {out} ({frames} frames at {float(args.fps):g} fps)", flush=True)
    return 0
