"""One parsed ``gbr`` command run with every failure turned into one line and its exit status (docs/outputs.md, Exit
status): the environment checked first (``GBR_BLAS``, standard output), numpy's BLAS activated before a command that
solves, standard output's failures named, and no traceback unless ``--debug``.  :mod:`problems.app.cli` parses the
command line and calls :func:`run_command`."""

from __future__ import annotations

import os
import sys
import traceback

from . import interrupts
from .errors import EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_OK, BadInput, first_line, os_error_line

__all__ = ["run_command", "check_environment", "close_stdout", "activate_blas", "SOLVING_COMMANDS"]

# The commands that run IPOPT: ocp.blas.activate() comes before them (it must precede the first solver).
SOLVING_COMMANDS = ("solve", "compare", "reproduce", "bench", "mpc")
# Of those, the ones that load and check their problem first and then activate it themselves (cmd_solve, cmd_mpc).
CHECK_THEN_ACTIVATE = ("solve", "mpc")


def _notify(text: str) -> None:
    """One line on stderr (ocp.blas says so before it compiles the shim the first time); the phase an interrupt names."""
    interrupts.phase("building the BLAS shim")
    print("gbr: " + " ".join(str(text).split()), file=sys.stderr, flush=True)


def activate_blas(args) -> None:
    """Before a command that solves: MUMPS's BLAS to numpy's OpenBLAS (:func:`ocp.blas.activate`), unless ``--blas casadi``."""
    if args.command in SOLVING_COMMANDS and getattr(args, "blas", "numpy") == "numpy":
        from ocp import blas

        blas.activate(notify=_notify)


# The commands that read GBR_BLAS (the solving ones, and gbr sweep's points, which inherit it).
READ_GBR_BLAS = (*SOLVING_COMMANDS, "sweep")
GBR_BLAS_VALUES = ("", "numpy", "casadi")
# The commands whose product is what they print: with standard output closed, they have nothing to do.
PRINTING = ("list", "show", "analyze")


def close_stdout() -> None:
    """Flush standard output now, so that a failure to (a full disk) is not reported at exit as Python's; after one, the
    rest is dropped."""
    try:
        sys.stdout.flush()
    except (OSError, ValueError, AttributeError):
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError, AttributeError):
            pass


def check_environment(args) -> int | None:
    """GBR_BLAS, when set, must be a value gbr reads (else every solve would quietly run on numpy's); standard output must
    be open for a command whose product is what it prints.  None when all is well, else the exit status."""
    if args.command in READ_GBR_BLAS:
        value = os.environ.get("GBR_BLAS")
        if value is not None and value not in GBR_BLAS_VALUES:
            print(f"gbr: error: GBR_BLAS={value!r} is not a BLAS gbr knows: set it to numpy or casadi, or unset it "
                  "(--blas numpy|casadi says the same on the command line)", file=sys.stderr)
            return EXIT_BAD_INPUT
    if args.command in PRINTING and getattr(sys, "_gbr_closed_stdout", False):
        print(f"gbr: error: standard output is closed, and gbr {args.command} has nothing to do but print: "
              "redirect it to a file (> FILE) instead", file=sys.stderr)
        return EXIT_BAD_INPUT
    return None


def _simulation_error() -> tuple:
    """``(models.SimulationError,)`` once the simulator is loaded (only a run that simulated raises it), else ``()``, which
    catches nothing: so that a command that simulates nothing (gbr list, show) need not load it, and CasADi with it."""
    simulation = sys.modules.get("models.simulation")
    return (simulation.SimulationError,) if simulation is not None else ()


STDOUT = "standard output"


class _Stdout:
    """Standard output as a command writes it, its failures named (a full disk under ``gbr show > FILE``): an OSError of a
    write or a flush carries the file name "standard output", which :func:`_run` reports.  A reader gone (EPIPE) stays a
    BrokenPipeError, which ends the command quietly."""

    def __init__(self, stream):
        self._stream = stream

    def _call(self, method, *args):
        try:
            return getattr(self._stream, method)(*args)
        except BrokenPipeError:
            raise
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror, STDOUT) from None

    def write(self, text):
        return self._call("write", text)

    def flush(self):
        return self._call("flush")

    def __getattr__(self, name):
        return getattr(self._stream, name)


def run_command(args) -> int:
    """The command, with every failure turned into one line and its exit status."""
    from ..checks import ProblemFileError

    interrupts.phase("checking the input")
    stdout = sys.stdout
    sys.stdout = _Stdout(stdout)
    try:
        checked = check_environment(args)
        if checked is not None:
            return checked
        if args.command not in CHECK_THEN_ACTIVATE:
            activate_blas(args)
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # here, so that a failure to write the last lines is this command's (a full disk), not the exit's
        return code
    except (ProblemFileError, BadInput) as exc:
        if args.debug:
            traceback.print_exc()
        print(f"gbr: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(interrupts.interrupted_line(), file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # The reader went away (gbr list | head): nothing more to say, and no complaint at exit.
        _drop(stdout)
        return EXIT_OK
    except ValueError as exc:
        # Raised by the model and OCP constructors for inconsistent input; an ocp parameter is named as a user gives it.
        if args.debug:
            traceback.print_exc()
        print(f"gbr: error: {first_line(exc)}{_where_given(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except _simulation_error() as exc:
        # The integrator could not follow the model (agents met, where a kernel is singular): the input's doing.
        if args.debug:
            traceback.print_exc()
        print(f"gbr: error: the simulation failed ({first_line(exc)}); change the start positions or the controls", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        # The operating system's refusal of the user's setting (a full disk, a name too long, no permission): one line with
        # the path and the fix, exit 2.  Any other OSError is gbr's bug.
        if exc.filename == STDOUT:
            _drop(stdout)  # nothing more can be written there, and nothing should fail for it at exit
        line = os_error_line(exc)
        if line is None:
            return _internal(args, exc)
        if args.debug:
            traceback.print_exc()
        print(f"gbr: error: {line}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except MemoryError:
        if args.debug:
            traceback.print_exc()
        print("gbr: error: out of memory; solve a smaller problem (fewer intervals, evaders or --samples), or set --memory-limit "
              "to what this machine may use", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as exc:  # noqa: BLE001 - no traceback reaches a user: a bug is reported in one line
        return _internal(args, exc)
    finally:
        sys.stdout = stdout


def _drop(stream) -> None:
    """Point ``stream``'s descriptor at /dev/null and drop what it buffers."""
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), stream.fileno())
    except (OSError, ValueError, AttributeError):
        pass


def _internal(args, exc) -> int:
    if args.debug:
        traceback.print_exc()
    print(f"gbr: internal error: {type(exc).__name__}: {first_line(exc)}; rerun with --debug for the traceback and report it", file=sys.stderr)
    return EXIT_INTERNAL


# The command line's flags of the ocp parameters a run can refuse after the file was read (their keys: problems.spec.parameter_key).
_FLAGS = {("SolverOptions", "memory_limit_gb"): "--memory-limit GB"}


def _where_given(exc: BaseException) -> str:
    """`` ([table] key in a problem file, FLAG on the command line)`` for an ocp.ParameterError a user sets in a file or a
    flag, else nothing."""
    owner, parameter = getattr(exc, "owner", None), getattr(exc, "parameter", None)
    flag = _FLAGS.get((owner, parameter))
    if flag is None:
        return ""
    from ..spec import parameter_key

    table, _, key = parameter_key(owner, parameter).partition(".")
    return f" ([{table}] {key} in a problem file, {flag} on the command line)"
