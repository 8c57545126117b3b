"""What a run says while it works: each phase with its time, IPOPT's iterations, on stderr.

On a terminal the current phase and IPOPT's iteration share one updating line; elsewhere
(a log file, CI) each phase is one line when it ends and the iterations a line every few
seconds.  ``--quiet`` silences it, ``--verbose`` leaves IPOPT's own log instead.
"""

from __future__ import annotations

import sys
import time

from .interrupts import phase as record_phase

__all__ = ["Progress", "PHASES"]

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
        tail = f", about {_clock(left)} left" if self.done < self.total else ""
        return f"[{self.done}/{self.total}, {_clock(elapsed)} so far{tail}]"


def _clock(seconds: float) -> str:
    m, s = divmod(int(round(seconds)), 60)
    return f"{m // 60}:{m % 60:02d}:{s:02d}" if m >= 60 else f"{m}:{s:02d}"
