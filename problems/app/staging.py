"""Output folders written as a unit: probed before any work, filled in a staging folder, swapped in whole.

A run writes every file into a fresh staging folder beside its destination
(``.NAME.staging-PID-XXXX``); when the run has finished, the staging folder takes the
destination's place in one atomic exchange (Linux ``renameat2(RENAME_EXCHANGE)``; a
rename elsewhere) and the previous folder is removed.  An interrupted or failed run
removes its staging folder and leaves the destination exactly as it was.  Two runs to one
destination never mix files: the last to finish wins whole.

Only a folder that gbr wrote (it holds a ``summary.json`` or ``comparison.json``) or an
empty one is ever replaced: ``--out`` naming any other existing folder is refused.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import shutil
import tempfile
from pathlib import Path

from models.trajectory import current_umask

from .errors import BadInput

__all__ = ["prepare", "staged", "staging_prefix", "GBR_FILES", "SCRATCH_KINDS"]

# What marks a folder as one of gbr's outputs (safe to replace as a whole).
GBR_FILES = ("summary.json", "comparison.json", "index.json")


# The scratch folders a run makes beside its output: the staging folder, and the probe of prepare(). An interrupted
# run's are removed by its parent (problems.app.interrupts), found by these names and the run's pid.
SCRATCH_KINDS = ("staging", "probe")


def staging_prefix(path: Path, pid: int | None = None, kind: str = "staging") -> str:
    """The name prefix of the scratch folders (``kind``) of ``path`` made by process ``pid`` (this one by default)."""
    return f".{path.name}.{kind}-{os.getpid() if pid is None else pid}-"


def prepare(path) -> Path:
    """Check before any work that ``path`` can be written as an output folder; return it (absolute).

    Raises :class:`BadInput` (exit 2) with the path and the reason: a file in the way, a parent
    that cannot be created or written, an existing folder that is not one of gbr's outputs.
    """
    given = str(path)
    path = Path(path).expanduser().absolute()
    if path.name in ("", ".", ".."):
        path = path.resolve()
    if path.exists() and not path.is_dir():
        raise BadInput(f"--out {given}: it is a file, not a folder; give a folder name (it is created)")
    if path.is_dir() and any(path.iterdir()) and not any((path / f).is_file() for f in GBR_FILES):
        raise BadInput(f"--out {given}: the folder exists and is not a gbr output (no summary.json); give a new or empty folder, "
                       "gbr replaces its output folder whole")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        probe = tempfile.mkdtemp(dir=path.parent, prefix=staging_prefix(path, kind="probe"))
        os.rmdir(probe)
    except (NotADirectoryError, FileExistsError):
        raise BadInput(f"--out {given}: a part of the path is a file, not a folder; give another folder") from None
    except PermissionError:
        raise BadInput(f"--out {given}: cannot write in {path.parent} (permission denied); give a folder you can write") from None
    except OSError as exc:
        raise BadInput(f"--out {given}: cannot write in {path.parent} ({exc.strerror or exc}); give another folder") from None
    return path


@contextlib.contextmanager
def staged(path):
    """Yield a new staging folder beside ``path``; when the block ends normally it replaces ``path`` whole.

    On any exception (an interrupt included) the staging folder is removed and ``path`` is untouched.
    """
    path = prepare(path)
    stage = Path(tempfile.mkdtemp(dir=path.parent, prefix=staging_prefix(path)))
    os.chmod(stage, 0o777 & ~current_umask())  # mkdtemp's 0700 is for the scratch name; the result follows the umask
    try:
        yield stage
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    _swap_into_place(stage, path)


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Atomically swap two paths (Linux renameat2); False where the system cannot."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    return fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0


def _swap_into_place(stage: Path, path: Path) -> None:
    for _ in range(3):  # another run may create or replace path meanwhile: the last to finish wins
        if path.exists():
            if _exchange(stage, path):
                shutil.rmtree(stage, ignore_errors=True)  # now the previous folder
                return
            old = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.old-"))
            os.rmdir(old)
            os.rename(path, old)
            os.rename(stage, path)
            shutil.rmtree(old, ignore_errors=True)
            return
        try:
            os.rename(stage, path)
            return
        except OSError:
            continue
    raise BadInput(f"--out {path}: another run keeps replacing it; run one at a time")
