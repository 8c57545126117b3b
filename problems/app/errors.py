"""The application's user errors and exit statuses, written once for ``gbr`` and the points of ``gbr sweep``.

Exit status (docs/outputs.md): 0 success; 2 bad input (one line naming the key and the fix);
3 the solver did not converge; 4 converged but not verified; 130 interrupted; 1 an internal
error (a bug).
"""

EXIT_OK, EXIT_INTERNAL, EXIT_BAD_INPUT, EXIT_NOT_CONVERGED, EXIT_NOT_VERIFIED, EXIT_INTERRUPTED = 0, 1, 2, 3, 4, 130
# A run's exit status in the words of a sweep's table (the status of a point); any other is "error".
EXIT_STATUS = {EXIT_OK: "done", EXIT_BAD_INPUT: "bad input", EXIT_NOT_CONVERGED: "not converged", EXIT_NOT_VERIFIED: "not verified",
               EXIT_INTERRUPTED: "interrupted"}


class BadInput(Exception):
    """A user error: printed as one line, exit 2."""


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message (its type's name when it has none): what one line of output says of it."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
