"""The application's user errors and exit statuses, written once for ``gbr`` and the points of ``gbr sweep``.

Exit status (docs/outputs.md): 0 success; 2 bad input (one line naming the key and the fix);
3 the solver did not converge; 4 converged but not verified; 130 interrupted; 1 an internal
error (a bug).  An error of the operating system that the user's setting causes (a full disk, a
name too long, a folder without write permission) is bad input too: :func:`os_error_line` says
which path and what to do.
"""

import errno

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


# The errors of the operating system that come from the user's setting, not from gbr: (what happened, the fix).
OS_ERRORS = {
    errno.ENOSPC: ("no space left on the device", "free some space, or give a folder on another device"),
    errno.EDQUOT: ("the disk quota is exceeded", "free some space, or give a folder on another device"),
    errno.EFBIG: ("a file would exceed the size limit (ulimit -f)", "raise the limit, or write less (fewer --samples or intervals)"),
    errno.EROFS: ("the file system is read-only", "give a folder on a writable file system"),
    errno.EACCES: ("permission denied", "give a path you may write (or read)"),
    errno.EPERM: ("operation not permitted", "give a path you may write (or read)"),
    errno.ENAMETOOLONG: ("a name in the path is too long for the file system", "give a shorter name"),
    errno.ENOTDIR: ("a part of the path is a file, not a folder", "give another path"),
    errno.EISDIR: ("it is a folder where a file is wanted", "give the path of a file"),
    errno.ELOOP: ("too many levels of symbolic links", "give a path without a loop of links"),
    errno.EIO: ("an input/output error of the device", "check the device, or give a folder on another one"),
    errno.EMFILE: ("too many open files", "raise the limit (ulimit -n)"),
    errno.ENFILE: ("too many open files on the system", "close other programs' files, or try again later"),
    errno.ENOMEM: ("out of memory", "free memory, or solve a smaller problem (fewer intervals or evaders)"),
    errno.ENXIO: ("no such device", "give another path"),
    errno.ENODEV: ("no such device", "give another path"),
}


def os_error_line(exc: OSError, path=None) -> str | None:
    """One line for an OS error the user's setting causes (:data:`OS_ERRORS`): the path, what happened, the fix; None for
    any other (a bug of gbr's)."""
    if exc.errno not in OS_ERRORS:
        return None
    what, fix = OS_ERRORS[exc.errno]
    where = path if path is not None else exc.filename
    return f"{where}: {what}; {fix}" if where else f"{what}; {fix}"
