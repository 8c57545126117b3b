"""Ctrl-C, SIGTERM and SIGHUP end a run at once, in any phase, with exit 130, one line, and no scratch left behind.

From the first statement of the ``gbr`` command (:func:`install`, before the heavy imports), the three
signals end it with exit 130 and one line: during the start-up at once (nothing is written yet); in the
commands that run in this process (``list``, ``show``, ``analyze``, ``sweep``, ``animate``) as a
KeyboardInterrupt, which each command's clean-up sees (:func:`in_process`).

The commands that work for long (solve, simulate, compare, mpc, reproduce, bench) run in a forked child
process in a process group of its own (:func:`run_interruptible`); this process only waits, and relays
what the child prints (Python's ``sys.stdout`` and ``sys.stderr`` reach the child's through pipes, so
that whoever replaced them here still sees every line).  A signal here kills the child's whole group
(long C++ phases -- a symbolic build, a factorisation -- cannot delay it), removes the child's scratch
(:mod:`problems.app.scratch`: its staging folders, half-written files, a BLAS build's part), and says
which phase it was in and what the run had written (:func:`note`; by default nothing).  The child
reports both through a shared page.

A test hook: ``GBR_TEST_INTERRUPT="PHASE[#N][:SIGNAL]"`` in the environment sends SIGNAL (default SIGINT)
to the ``gbr`` process when the run enters PHASE (its N-th time, default the first); a child then waits
there to be ended.  So a test interrupts a named phase, whatever the machine's speed.

Standard library only, and nothing happens on import.
"""

from __future__ import annotations

import codecs
import ctypes
import io
import mmap
import os
import signal
import sys
import threading
from pathlib import Path

__all__ = ["install", "in_process", "phase", "current_phase", "note", "current_note", "run_interruptible", "EXIT_INTERRUPTED",
           "NOTHING_WRITTEN", "SIGNALS"]

EXIT_INTERRUPTED = 130
SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
NOTHING_WRITTEN = "nothing was written (the previous results are as they were)"
_PHASE, _NOTE, _SIZE = 256, 3840, 4096
_STATE = {"page": None, "main": None, "counts": {}}


def _page() -> mmap.mmap:
    """The shared page (anonymous and shared: a forked child's writes are seen here), made on first use."""
    if _STATE["page"] is None:
        _STATE["page"] = mmap.mmap(-1, _SIZE)
    return _STATE["page"]


def _put(offset: int, size: int, text: str) -> None:
    data = text.encode(errors="replace")[: size - 1]
    page = _page()
    page[offset:offset + size] = data + b"\0" * (size - len(data))


def _get(offset: int, size: int) -> str:
    return bytes(_page()[offset:offset + size]).split(b"\0", 1)[0].decode(errors="replace")


def phase(name: str) -> None:
    """Record the phase the run is in: what an interrupt reports ("interrupted during <name>")."""
    _put(0, _PHASE, name)
    _test_hook(name)


def current_phase() -> str:
    return _get(0, _PHASE) or "start-up"


def note(text: str | None) -> None:
    """What the run has written so far, in the words an interrupt's line ends with (None: nothing)."""
    _put(_PHASE, _NOTE, text or "")


def current_note() -> str:
    return _get(_PHASE, _NOTE) or NOTHING_WRITTEN


def interrupted_line() -> str:
    return f"gbr: interrupted during {current_phase()}; {current_note()}"


def _test_hook(name: str) -> None:
    spec = os.environ.get("GBR_TEST_INTERRUPT")
    if not spec or _STATE["main"] is None:  # only in a gbr command (or its child), not in the processes it spawns
        return
    what, _, sig = spec.partition(":")
    what, _, nth = what.partition("#")
    if name != what:
        return
    counts = _STATE["counts"]
    counts[name] = counts.get(name, 0) + 1
    if counts[name] != int(nth or 1):
        return
    os.kill(_STATE["main"], getattr(signal, sig or "SIGINT"))
    if os.getpid() != _STATE["main"]:
        while True:  # a child: its parent ends it now; it must not move on to the next phase first
            signal.pause()


# --------------------------------------------------------------------------- the gbr process's own handlers


def _streams() -> None:
    """A standard stream the caller closed (``gbr solve >&-``) becomes /dev/null: what would be printed there is
    dropped, nothing fails for it, and no pipe or file opened later takes its descriptor."""
    for fd, name, mode in ((0, "stdin", "r"), (1, "stdout", "w"), (2, "stderr", "w")):
        try:
            os.fstat(fd)
        except OSError:
            null = os.open(os.devnull, os.O_RDWR)
            if null != fd:
                os.dup2(null, fd)
                os.close(null)
            setattr(sys, name, io.TextIOWrapper(io.FileIO(fd, mode, closefd=False), encoding="utf-8", errors="replace",
                                                line_buffering=True))
            setattr(sys, f"_gbr_closed_{name}", True)


def _at_start_up(signum, frame):
    """Before the command runs: nothing is written yet, so end now (no traceback of a half-done import)."""
    try:
        os.write(2, f"gbr: interrupted during {current_phase()}; nothing was written\n".encode())
    except OSError:
        pass
    os._exit(EXIT_INTERRUPTED)


def _raise(signum, frame):
    raise KeyboardInterrupt


def install() -> dict:
    """From the first statement of the ``gbr`` command: the three signals end it with exit 130 and one line; returns the
    handlers it replaced (:func:`restore`)."""
    _STATE["main"] = os.getpid()
    previous = {s: signal.signal(s, _at_start_up) for s in SIGNALS}
    _streams()
    phase("start-up")
    return previous


def in_process() -> dict:
    """For a command that runs in this process: the three signals raise KeyboardInterrupt (which its clean-up sees and
    :func:`problems.app.execute.run_command` reports); returns the handlers to restore."""
    if _STATE["main"] is None:  # embedded (problems.app.cli.run_here): this process is the command's
        _STATE["main"] = os.getpid()
    previous = {}
    if threading.current_thread() is not threading.main_thread():  # signals are the main thread's to handle
        return previous
    for s in SIGNALS:
        previous[s] = signal.signal(s, signal.default_int_handler if s == signal.SIGINT else _raise)
    return previous


def restore(previous: dict) -> None:
    for s, handler in previous.items():
        signal.signal(s, handler)


# --------------------------------------------------------------------------- the child


def run_interruptible(work, destinations=()) -> int:
    """``work()`` (returns an exit status) in a child process; an interrupt ends it (exit 130).

    ``destinations``: the output folders (or files) the work may write; the child's scratch beside them and
    inside them is removed after an interrupt or a crash, as are its scratch folders in the system's temporary
    directory and a BLAS build it had begun.
    """
    if _STATE["main"] is None:
        _STATE["main"] = os.getpid()
    phase("start-up")
    note(None)
    import tempfile

    from . import scratch

    scratch.remove_stale(tempfile.gettempdir(), temp=True)  # the temporary folders of gbr runs that were killed outright
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError, AttributeError):
            pass
    pipes = [os.pipe(), os.pipe()]
    received = []
    pid = None

    def stop(signum, frame):
        received.append(signum)
        if pid:
            try:
                os.killpg(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass

    # The signals wait (blocked) across the fork: the child sets its own handlers, this process its stop, and only then
    # is one delivered, so that none lands in between, in the wrong handler.
    signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)
    pid = os.fork()
    if pid == 0:  # the child
        code = 1
        try:
            for s in SIGNALS:
                signal.signal(s, signal.SIG_DFL)
            signal.pthread_sigmask(signal.SIG_UNBLOCK, SIGNALS)
            os.setpgid(0, 0)
            _die_with_parent()
            for (read, write), name in zip(pipes, ("stdout", "stderr")):
                os.close(read)
                setattr(sys, name, io.TextIOWrapper(os.fdopen(write, "wb", buffering=0), encoding="utf-8", errors="replace",
                                                    line_buffering=True, write_through=True))
            code = int(work() or 0)
        finally:
            for stream in (sys.stdout, sys.stderr):
                try:
                    stream.flush()
                except (OSError, ValueError):
                    pass
            os._exit(code)
    previous = {s: signal.signal(s, stop) for s in SIGNALS}
    try:
        os.setpgid(pid, pid)  # as the child does: whichever runs first, the group exists before a signal can be relayed
    except (ProcessLookupError, PermissionError):
        pass  # the child has set it already, or has exited
    signal.pthread_sigmask(signal.SIG_UNBLOCK, SIGNALS)
    failures = {}
    relays = []
    for (read, write), target, name in zip(pipes, (sys.stdout, sys.stderr), ("stdout", "stderr")):
        os.close(write)
        relays.append(threading.Thread(target=_relay, args=(read, target, name, failures), daemon=True))
        relays[-1].start()
    try:
        _, status = os.waitpid(pid, 0)  # retried across the handler's runs (PEP 475)
        try:
            os.killpg(pid, signal.SIGKILL)  # anything the child left running in its group
        except (ProcessLookupError, PermissionError):
            pass
        for relay in relays:
            relay.join(timeout=2.0)
        if received or not os.WIFEXITED(status):
            _remove_scratch(pid, destinations)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    if received:
        _say(interrupted_line())
        return EXIT_INTERRUPTED
    if os.WIFEXITED(status):
        if "stdout" in failures:
            _say(f"gbr: warning: standard output could not be written ({failures['stdout']}); its lines are lost")
        return os.WEXITSTATUS(status)
    sig = os.WTERMSIG(status)
    name = signal.Signals(sig).name if sig in signal.valid_signals() else str(sig)
    if sig == signal.SIGKILL:
        # Not this process's doing: the kernel's out-of-memory killer, or someone's kill -9.
        _say(f"gbr: the run was killed ({name}: out of memory, or kill -9) during {current_phase()}; {current_note()}")
        return EXIT_INTERRUPTED
    _say(f"gbr: internal error: the run died of {name} during {current_phase()}; {current_note()}; report it")
    return 1


def _say(line: str) -> None:
    try:
        print(line, file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass


def _relay(fd: int, target, name: str, failures: dict) -> None:
    """Copy what the child writes on ``fd`` to ``target`` until the child closes it; when ``target`` fails (a full disk,
    a reader gone), keep reading and drop the rest, so that the child never blocks on a full pipe."""
    decoder = codecs.getincrementaldecoder("utf-8")(errors="replace")
    broken = False
    try:
        while chunk := os.read(fd, 65536):
            if broken:
                continue
            try:
                target.write(decoder.decode(chunk))
                target.flush()
            except (OSError, ValueError) as exc:
                broken = True
                if not isinstance(exc, BrokenPipeError):  # a reader that stopped reading (gbr ... | head) has what it wanted
                    failures[name] = getattr(exc, "strerror", None) or str(exc)
    except OSError:
        pass
    finally:
        os.close(fd)


def _die_with_parent() -> None:
    """Linux: the child gets SIGKILL if this process dies first (no orphaned solve)."""
    try:
        ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _remove_scratch(pid: int, destinations) -> list:
    """The killed child's scratch: beside and inside each destination, in the temporary directory, a BLAS build's part."""
    from . import scratch

    folders = []
    for dest in destinations:
        dest = Path(dest).expanduser().absolute()
        if dest.is_symlink():
            dest = dest.resolve()
        folders += [dest.parent, dest]
    removed = scratch.remove_pid(pid, folders)
    try:
        from ocp import blas

        removed += blas.remove_leftovers(pid)
    except ImportError:
        pass
    return removed
