"""Ctrl-C and SIGTERM end a run at once, in any phase, with exit 130, and nothing is written.

The run works in a forked child process in a process group of its own; this process only
waits, and relays what the child prints (Python's ``sys.stdout`` and ``sys.stderr`` reach the
child's through pipes, so that whoever replaced them here still sees every line).  A SIGINT or SIGTERM here kills the child's whole group (long C++ phases -- a
symbolic build, a factorisation -- cannot delay it), removes its staging folders
(:mod:`problems.app.staging`), and says which phase it was in.  The child reports its
phase through a shared page (:func:`phase`).
"""

from __future__ import annotations

import codecs
import ctypes
import io
import mmap
import os
import shutil
import signal
import sys
import threading
from pathlib import Path

from .staging import SCRATCH_KINDS


__all__ = ["phase", "current_phase", "run_interruptible", "EXIT_INTERRUPTED"]

EXIT_INTERRUPTED = 130
_PAGE = mmap.mmap(-1, 256)  # anonymous and shared: a forked child's writes are seen here


def phase(name: str) -> None:
    """Record the phase the run is in: what an interrupt reports ("interrupted during <name>")."""
    data = name.encode()[:255]
    _PAGE.seek(0)
    _PAGE.write(data + b"\0" * (256 - len(data)))


def current_phase() -> str:
    _PAGE.seek(0)
    return _PAGE.read(256).split(b"\0", 1)[0].decode(errors="replace") or "start-up"


def run_interruptible(work, destinations=()) -> int:
    """``work()`` (returns an exit status) in a child process; an interrupt ends it (exit 130).

    ``destinations``: the output folders the work may stage into; the child's staging folders
    beside them (and inside them, for a run that stages per experiment) are removed after an
    interrupt or a crash.
    """
    phase("start-up")
    sys.stdout.flush()
    sys.stderr.flush()
    pipes = [os.pipe(), os.pipe()]
    pid = os.fork()
    if pid == 0:  # the child
        code = 1
        try:
            os.setpgid(0, 0)
            _die_with_parent()
            signal.signal(signal.SIGINT, signal.SIG_DFL)
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            for (read, write), name in zip(pipes, ("stdout", "stderr")):
                os.close(read)
                setattr(sys, name, io.TextIOWrapper(os.fdopen(write, "wb", buffering=0), encoding="utf-8", errors="replace",
                                                    line_buffering=True, write_through=True))
            code = int(work() or 0)
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
    relays = []
    for (read, write), target in zip(pipes, (sys.stdout, sys.stderr)):
        os.close(write)
        relays.append(threading.Thread(target=_relay, args=(read, target), daemon=True))
        relays[-1].start()
    received = []

    def stop(signum, frame):
        received.append(signum)
        try:
            os.killpg(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass

    previous = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        _, status = os.waitpid(pid, 0)  # retried across the handler's runs (PEP 475)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    try:
        os.killpg(pid, signal.SIGKILL)  # anything the child left running in its group
    except (ProcessLookupError, PermissionError):
        pass
    for relay in relays:
        relay.join(timeout=2.0)
    if received:
        _remove_staging(pid, destinations)
        print(f"gbr: interrupted during {current_phase()}; nothing was written (the previous results are as they were)", file=sys.stderr)
        return EXIT_INTERRUPTED
    if os.WIFEXITED(status):
        return os.WEXITSTATUS(status)
    _remove_staging(pid, destinations)
    sig = os.WTERMSIG(status)
    why = " (out of memory? see the resource guard: --memory-limit)" if sig == signal.SIGKILL else ""
    print(f"gbr: the run was killed by signal {sig} during {current_phase()}{why}; nothing was written", file=sys.stderr)
    return 1


def _relay(fd: int, target) -> None:
    """Copy what the child writes on ``fd`` to ``target`` until the child closes it."""
    decoder = codecs.getincrementaldecoder("utf-8")(errors="replace")
    try:
        while chunk := os.read(fd, 65536):
            target.write(decoder.decode(chunk))
            target.flush()
    except (OSError, ValueError):
        pass
    finally:
        os.close(fd)


def _die_with_parent() -> None:
    """Linux: the child gets SIGKILL if this process dies first (no orphaned solve)."""
    try:
        ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _remove_staging(pid: int, destinations) -> None:
    for dest in destinations:
        dest = Path(dest).expanduser().absolute()
        for folder in (dest.parent, dest):
            if folder.is_dir():
                for kind in SCRATCH_KINDS:
                    for leftover in folder.glob(f".*.{kind}-{pid}-*"):
                        shutil.rmtree(leftover, ignore_errors=True)
