"""Output folders: whose they are (a marker only gbr writes), probed before any work, written as a unit.

Ownership
---------
Every folder gbr writes carries a marker, :data:`MARKER` (``.gbr-output.json``: ``{"gbr": "output", "kind",
"command", "version", "written"}``), and gbr writes only into a folder that is new, empty, or marked
by a command of the same kind (:data:`KINDS`): a run folder (``gbr solve``, ``simulate``, ``mpc``,
``compare``: replaced whole), a reproduce tree (``gbr reproduce``: each experiment's folder replaced
whole, README.md and index.json rewritten; ``gbr bench`` writes its files there too), a sweep folder
(``gbr sweep``: resumed), a bench folder (``gbr bench``: bench.json, scaling.*, tuning.*).  The
presence of a common file name (``summary.json``, ``index.json``) proves nothing.  Any other folder is
refused with exit 2, naming what is there; ``--force`` writes anyway and the refusal says what it
would delete.  A symbolic link is followed (the folder it names is written; the link stays a link);
one to nothing is refused.  A folder that holds the working folder, or the home folder, is never
replaced, ``--force`` or not.

Writing as a unit
-----------------
A run writes every file into a fresh staging folder beside its destination
(``.NAME.staging-PID-XXXX``, :mod:`problems.app.scratch`); when the run has finished, the staging folder
takes the destination's place in one atomic exchange (Linux ``renameat2(RENAME_EXCHANGE)``; a rename
elsewhere) and the previous folder is removed.  A failed or interrupted run removes its staging folder
and leaves the destination exactly as it was; a write that fails for want of space (or another error of
the operating system) is one line naming the destination, exit 2.  Two runs to one destination never
mix files: the last to finish wins whole.  The scratch of runs that died (their pid gone) is removed by
the next run into the same place.
"""

from __future__ import annotations

import contextlib
import ctypes
import datetime as _dt
import errno
import json
import os
import shutil
from pathlib import Path

from . import scratch
from .errors import BadInput, os_error_line

__all__ = ["prepare", "claim", "staged", "MARKER", "KINDS", "owner", "write_marker", "mark_tree", "OutputError", "entries_text"]

MARKER = ".gbr-output.json"
# The kinds of output folder, in the words of a refusal; and which commands write each.
KINDS = {
    "run": "a run folder (gbr solve, simulate, mpc or compare)",
    "reproduce": "a gbr reproduce tree",
    "sweep": "a gbr sweep folder",
    "bench": "a gbr bench folder",
}
# The marked kinds a command of a kind may write into (gbr bench into a reproduce tree: results/ holds bench.json).
WRITES_INTO = {"run": ("run",), "reproduce": ("reproduce",), "sweep": ("sweep",), "bench": ("bench", "reproduce")}


class OutputError(BadInput):
    """An output that cannot be written (a file in the way, a foreign folder, a full disk): one line, exit 2."""


def _version() -> str:
    try:
        from importlib.metadata import PackageNotFoundError, version

        return version("gbr")
    except (ImportError, PackageNotFoundError):  # run from a source tree that is not installed
        return "unknown"


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def owner(folder) -> dict | None:
    """The marker of ``folder`` (``kind``, ``command``, ``version``, ``written``), or None when gbr did not mark it."""
    path = Path(folder) / MARKER
    try:
        if path.is_symlink() or not path.is_file():
            return None
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not isinstance(data, dict) or data.get("gbr") != "output" or data.get("kind") not in KINDS:
        return None
    return data


def marker_text(kind: str, command: str) -> str:
    return json.dumps({"gbr": "output", "kind": kind, "command": command, "version": _version(), "written": _now()}, indent=2,
                      sort_keys=True) + "\n"


def write_marker(folder, kind: str, command: str) -> None:
    """Mark ``folder`` as ``kind``'s, written by ``gbr command`` (atomically: a marker is whole or absent)."""
    from .output import atomic_write

    atomic_write(Path(folder) / MARKER, marker_text(kind, command))


def mark_tree(root) -> list:
    """Mark a reproduce tree that predates the markers (the committed results/): ``root`` as a reproduce tree and each
    folder of ``root/sweeps`` holding a sweep.json as a sweep folder; returns the markers written."""
    root = Path(root)
    written = []
    if owner(root) is None:
        write_marker(root, "reproduce", "reproduce")
        written.append(root / MARKER)
    for sweep in sorted((root / "sweeps").glob("*/sweep.json")):
        if owner(sweep.parent) is None:
            write_marker(sweep.parent, "sweep", "sweep")
            written.append(sweep.parent / MARKER)
    return written


def entries_text(folder, limit: int = 4) -> str:
    """``index.json, src/ and 3 more``: what a folder holds, in a few words (folders with a slash)."""
    try:
        names = sorted(e.name + ("/" if e.is_dir() and not e.is_symlink() else "") for e in os.scandir(folder) if e.name != MARKER)
    except OSError:
        return "its files"
    if not names:
        return "nothing"
    shown = ", ".join(names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


def _nonempty(path: Path) -> bool:
    try:
        with os.scandir(path) as it:
            return any(True for _ in it)
    except OSError:
        return False


def _follow(path: Path, given: str, flag: str) -> Path:
    """``path`` with a symbolic link (of its last component) followed; a link to nothing is refused."""
    if not path.is_symlink():
        return path
    target = path.resolve()
    if not target.exists():
        raise OutputError(f"{flag} {given}: a symbolic link to {target}, which does not exist; create that folder or give another")
    return target


def _lexists(path: Path) -> bool:
    """Whether ``path`` exists (a link too), False for a path the system cannot even look up (a name too long)."""
    try:
        os.lstat(path)
    except (OSError, ValueError):
        return False
    return True


def _check_names(path: Path, given: str, flag: str) -> None:
    """Refuse a path the file system cannot hold (a name longer than NAME_MAX, the whole longer than PATH_MAX)."""
    existing = path
    while not _lexists(existing) and existing != existing.parent:
        existing = existing.parent
    try:
        name_max, path_max = os.pathconf(existing, "PC_NAME_MAX"), os.pathconf(existing, "PC_PATH_MAX")
    except (OSError, ValueError):
        name_max, path_max = 255, 4096
    for part in path.parts:
        size = len(os.fsencode(part))
        if size > name_max:
            short = part if len(part) <= 24 else part[:20] + "…"
            raise OutputError(f"{flag} {given}: the name {short!r} is {size} bytes, longer than the {name_max} this file system allows; "
                              "give a shorter name")
    if len(os.fsencode(str(path))) >= path_max:
        raise OutputError(f"{flag} {given}: the path is longer than the {path_max} bytes this system allows; give a shorter one")


def _protected(path: Path) -> str | None:
    """Why ``path`` may never be replaced whole: it holds the working folder, or it is the home folder or the root."""
    real = path.resolve()
    try:
        cwd = Path.cwd().resolve()
    except OSError:
        cwd = None
    if real == Path(real.anchor):
        return "it is the root of the file system"
    if real == Path.home().resolve():
        return "it is your home folder"
    if cwd is not None and (cwd == real or real in cwd.parents):
        return "it holds the working folder"
    return None


def prepare(path, kind: str = "run", command: str = "solve", force: bool = False, flag: str = "--out") -> Path:
    """Check before any work that ``path`` can be written as ``kind``'s output folder by ``gbr command``; return it
    (absolute, a symbolic link followed).

    Raises :class:`OutputError` (exit 2) with the path and the reason: a file in the way, a name too long, a
    parent that cannot be created or written, an existing folder that gbr did not write or that another kind of
    command owns (unless ``force``).  Removes the scratch that dead runs left beside it.
    """
    given = str(path)
    path = Path(path).expanduser().absolute()
    if path.name in ("", ".", ".."):
        path = path.resolve()
    _check_names(path, given, flag)
    try:
        path = _follow(path, given, flag)
        if path.exists() and not path.is_dir():
            raise OutputError(f"{flag} {given}: it is a file, not a folder; give a folder name (it is created)")
        _check_owner(path, given, kind, command, force, flag)
        path.parent.mkdir(parents=True, exist_ok=True)
        probe = scratch.scratch_folder(path, "probe")
        os.rmdir(probe)
    except (NotADirectoryError, FileExistsError):
        raise OutputError(f"{flag} {given}: a part of the path is a file, not a folder; give another folder") from None
    except PermissionError:
        raise OutputError(f"{flag} {given}: cannot write in {path.parent} (permission denied); give a folder you can write") from None
    except OutputError:
        raise
    except OSError as exc:
        line = os_error_line(exc, f"{flag} {given}")
        raise OutputError(line or f"{flag} {given}: cannot write in {path.parent} ({exc.strerror or exc}); give another folder") from None
    scratch.remove_stale(path.parent)
    if kind != "run" and path.is_dir():
        scratch.remove_stale(path)
    return path


def claim(path, kind: str, command: str, force: bool = False, flag: str = "--out") -> Path:
    """For a command that writes files into a folder (not replacing it whole: a reproduce tree, a sweep, a bench): check
    it as :func:`prepare` does, create it, and mark it ``kind``'s when it has no marker yet; return it."""
    path = prepare(path, kind, command, force, flag)
    try:
        path.mkdir(parents=True, exist_ok=True)
        if owner(path) is None:
            write_marker(path, kind, command)
    except OSError as exc:
        raise OutputError(os_error_line(exc, f"{flag} {path}") or f"{flag} {path}: cannot write it ({exc.strerror}); give another folder") from None
    return path


def _check_owner(path: Path, given: str, kind: str, command: str, force: bool, flag: str) -> None:
    replaced = kind == "run"  # a run's folder is replaced whole; the other kinds write into theirs
    if replaced and path.is_dir():
        why = _protected(path)
        if why:
            raise OutputError(f"{flag} {given}: {why}; gbr replaces its output folder whole and never this one: give a folder of its own")
    if not path.is_dir() or not _nonempty(path):
        return
    mark = owner(path)
    if mark is not None and mark["kind"] in WRITES_INTO[kind]:
        return
    if force:
        return
    what = entries_text(path)
    tree = owner(path.parent)
    if mark is not None:
        whose = f"the folder is {KINDS[mark['kind']]} (its {MARKER} says so), not {KINDS[kind]}"
    elif tree is not None and tree["kind"] == "reproduce":
        whose = f"the folder is an experiment of the gbr reproduce tree {path.parent} (gbr reproduce replaces it), not {KINDS[kind]}"
    else:
        whose = f"gbr did not write this folder (it has no {MARKER}; it holds {what})"
    if replaced:
        fix = f"give a new or empty folder, or add --force to replace it, deleting {what}"
    else:
        fix = f"give a new or empty folder, or add --force to write gbr {command}'s files into it beside {what}"
    raise OutputError(f"{flag} {given}: {whose}; {fix}")


@contextlib.contextmanager
def staged(path, kind: str = "run", command: str = "solve", force: bool = False, member: bool = False, flag: str = "--out"):
    """Yield a new staging folder beside ``path``; when the block ends normally it replaces ``path`` whole.

    On any exception (an interrupt included) the staging folder is removed and ``path`` is untouched; an error of
    the operating system while the block writes (a full disk) becomes :class:`OutputError`, naming ``path``.
    ``member``: ``path`` is a folder of a tree the caller has checked (an experiment of a reproduce tree): its
    ownership is the tree's, and it gets no marker of its own.
    """
    from models.trajectory import current_umask

    given = f"{flag} {path}"
    if member:
        path = Path(path).absolute()
        _check_names(path, str(path), flag)
        if path.is_symlink():
            path = _follow(path, str(path), flag)
    else:
        path = prepare(path, kind, command, force, flag)
    try:
        stage = scratch.scratch_folder(path, "staging")
        os.chmod(stage, 0o777 & ~current_umask())  # mkdtemp's 0700 is for the scratch name; the result follows the umask
    except OSError as exc:
        raise OutputError(os_error_line(exc, given) or f"{given}: cannot create a folder beside it ({exc.strerror}); give another folder") from None
    try:
        yield stage
        if not member:
            write_marker(stage, kind, command)
        _swap_into_place(stage, path)
        if not member:
            from . import interrupts

            interrupts.note(f"the run had finished: {path} holds its results, whole")
    except OSError as exc:
        shutil.rmtree(stage, ignore_errors=True)
        # Only an error of the output's own files is the output's: another (a warm start's file) speaks of its own path.
        ours = exc.filename is None or str(stage) in str(exc.filename) or str(path.parent) == str(Path(str(exc.filename)).parent)
        line = os_error_line(exc, given) if ours else None
        if line is None:
            raise
        raise OutputError(f"{line} (nothing was written: the previous results are as they were)") from None
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise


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
    from . import interrupts

    interrupts.phase("replacing the folder")
    for _ in range(3):  # another run may create or replace path meanwhile: the last to finish wins
        if path.exists():
            if _exchange(stage, path):
                shutil.rmtree(stage, ignore_errors=True)  # now the previous folder
                return
            old = scratch.scratch_folder(path, "old")
            os.rmdir(old)
            os.rename(path, old)
            os.rename(stage, path)
            shutil.rmtree(old, ignore_errors=True)
            return
        try:
            os.rename(stage, path)
            return
        except OSError as exc:
            if exc.errno not in (errno.EEXIST, errno.ENOTEMPTY):
                raise
            continue
    raise OutputError(f"--out {path}: another run keeps replacing it; run one at a time")
