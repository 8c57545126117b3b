"""What a run says while it works: each phase with its time, IPOPT's iterations, on stderr.

On a terminal the current phase and IPOPT's iteration share one updating line; elsewhere
(a log file, CI) each phase is one line when it ends and the iterations a line every few
seconds.  ``--quiet`` silences it, ``--verbose`` leaves IPOPT's own log instead.
"""

from __future__ import annotations

import math
import sys
import time

from .interrupts import phase as record_phase

__all__ = ["Progress", "Items", "PointProgress", "PHASES", "clock"]

# The phases of a solve, in the words the closing line and the README use.
PHASES = ("build", "warm start", "solve", "verification", "plots", "writing")
_EVERY = 5.0  # seconds between iteration lines when the output is not a terminal


def _stderr_is_a_terminal() -> bool:
    import os

    try:
        return os.isatty(2)
    except OSError:
        return False


class Progress:
    """Phase and iteration reports of one run; ``progress(event, **info)`` is what :func:`ocp.solve` calls."""

    def __init__(self, quiet: bool = False, verbose: bool = False, stream=None):
        self.stream = stream or sys.stderr
        self.quiet, self.verbose = quiet, verbose
        # The terminal is judged by file descriptor 2: in the child of problems.app.interrupts,
        # sys.stderr is a pipe to the parent, whose stderr may well be a terminal.
        self.tty = _stderr_is_a_terminal() if stream is None else bool(getattr(stream, "isatty", lambda: False)())
        self.name, self.t0, self.last_line = None, 0.0, 0.0
        self.seconds: dict[str, float] = {}
        # Whose phases these are, when one command runs several solves (gbr compare): each line says so.
        self.label: str | None = None

    def __call__(self, event: str, **info) -> None:
        if event == "phase":
            self.start(info["name"])
        elif event == "iteration":
            self.iteration(**info)

    def start(self, name: str) -> None:
        """A new phase begins (the previous one ends)."""
        record_phase(name)  # first: an interrupt from now on is this phase's, even while the last one's line is printed
        self.end()
        self.name, self.t0 = name, time.perf_counter()
        if self.tty and not self.quiet:
            self._write(f"\r\033[K{self._whose(name)} ...")

    def end(self) -> None:
        if self.name is None:
            return
        took = time.perf_counter() - self.t0
        self.seconds[self.name] = self.seconds.get(self.name, 0.0) + took
        if not self.quiet:
            line = f"{self._whose(self.name)} {took:.2f} s\n"
            self._write(f"\r\033[K{line}" if self.tty else line)
        self.name = None

    def iteration(self, iteration: int, objective: float, infeasibility: float, elapsed: float) -> None:
        if self.quiet or self.verbose:
            return
        text = f"IPOPT iteration {iteration}: objective {objective:.6g}, constraint violation {infeasibility:.2g}, {elapsed:.1f} s"
        if self.tty:
            self._write(f"\r\033[K{self._whose(self.name or 'solve')}: {text}")
        elif elapsed - self.last_line >= _EVERY:
            self.last_line = elapsed
            self._write(f"  {text}\n")

    def _whose(self, phase: str) -> str:
        return phase if self.label is None else f"{self.label}: {phase}"

    def _write(self, text: str) -> None:
        self.stream.write(text)
        self.stream.flush()


class Items:
    """Progress over a list of items (experiments, benchmark rows): ``[k/n, 1:23 so far, about 2:10 left]``."""

    def __init__(self, total: int):
        self.total, self.t0, self.done = int(total), time.perf_counter(), 0

    def finished(self) -> str:
        """One more item is done: the bracket to print with it."""
        self.done += 1
        elapsed = time.perf_counter() - self.t0
        left = elapsed / self.done * (self.total - self.done)
        tail = f", about {clock(left)} left" if self.done < self.total else ""
        return f"[{self.done}/{self.total}, {clock(elapsed)} so far{tail}]"


class PointProgress:
    """The points of a sweep: done / failed / running / queued, elapsed and estimated time left; one updating line on a
    terminal, else a line every ``every`` s."""

    def __init__(self, label: str, total: int, finished_before: int, quiet=False, stream=None, every=10.0):
        self.label, self.total, self.before = label, total, finished_before
        self.quiet, self.stream = quiet, stream or sys.stdout
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.t0, self.every, self.last = time.monotonic(), every, 0.0
        self.done = self.failed = self.running = 0
        self._width = 0

    def line(self) -> str:
        elapsed = time.monotonic() - self.t0
        ran = self.done + self.failed
        left = self.total - ran
        eta = elapsed / ran * left if ran else None
        return (f"{self.label}: {self.before + self.done}/{self.before + self.total} done, {self.failed} failed, {self.running} running, "
                f"{left - self.running if left > self.running else 0} queued; {clock(elapsed, True)} elapsed, "
                f"~{clock(eta, True) if left else '0:00:00'} left")

    def update(self, done, failed, running, force=False):
        self.done, self.failed, self.running = done, failed, running
        if self.quiet:
            return
        now = time.monotonic()
        if self.tty:
            if force or now - self.last >= 0.5:
                text = self.line()
                self.stream.write("\r" + text + " " * max(0, self._width - len(text)))
                self.stream.flush()
                self._width, self.last = len(text), now
        elif force or now - self.last >= self.every:
            self.stream.write(self.line() + "\n")
            self.stream.flush()
            self.last = now

    def close(self):
        if not self.quiet and self.tty:
            self.stream.write("\n")
            self.stream.flush()


def clock(seconds, hours: bool = False) -> str:
    """``m:ss``, or ``h:mm:ss`` past an hour (always with ``hours``); "?" for a time not known."""
    if seconds is None or not math.isfinite(seconds):
        return "?"
    m, s = divmod(int(round(seconds)), 60)
    return f"{m // 60}:{m % 60:02d}:{s:02d}" if m >= 60 or hours else f"{m}:{s:02d}"
