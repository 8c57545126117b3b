"""One point of a sweep in a process of its own: ``python -m problems.app.sweep_point LIMIT -- gbr-args...``.

Apart from :mod:`problems.app.sweep`, since it runs the ``gbr`` command (which offers ``gbr sweep``).
"""

from __future__ import annotations

import math
import os
import signal
import sys


def point_main(argv) -> int:
    """``python -m problems.app.sweep_point LIMIT -- gbr-args...``: one point's process.

    It dies with its parent (the Dask worker; Linux, ``PR_SET_PDEATHSIG``) and at the latest
    ``LIMIT + 30`` s after its start (``SIGALRM``), so that no point outlives its worker or its
    wall-time limit, then runs ``gbr`` (:func:`problems.app.cli.main`) with the arguments.
    """
    limit = float(argv[0])
    rest = argv[2:] if len(argv) > 1 and argv[1] == "--" else argv[1:]
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG = 1
            if os.getppid() == 1:  # the parent died before prctl
                return 137
        except (OSError, AttributeError):
            pass
    signal.signal(signal.SIGALRM, signal.SIG_DFL)
    signal.alarm(max(1, int(math.ceil(limit)) + 30))
    from .cli import main as gbr_main

    return gbr_main(rest)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(point_main(sys.argv[1:]))
