"""The names of gbr's scratch files and folders, and their removal: one convention for every command.

Every temporary file or folder a run makes beside (or inside) its output is named
``.<name>.<kind>-<pid>-<random>``: the output's name (shortened when long, so that the scratch name
fits where the output's name fits), what it is (:data:`KINDS`), and the id of the process that made it.
So an interrupted run's scratch is found by its pid (the waiting parent of :mod:`problems.app.interrupts`
removes its killed child's), and a later run removes the scratch of processes that are no longer alive
(:func:`remove_stale`): a run killed outright (``kill -9``, a power cut) leaves nothing for good.
Temporary folders in the system's temporary directory are ``gbr-<what>-<pid>-<random>``, alike.

The standard library's and :mod:`ocp.resources` only: :mod:`problems.app.interrupts` imports it after a kill, and that
must be quick.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import shutil
import tempfile
from pathlib import Path

from ocp.resources import alive

__all__ = ["KINDS", "prefix", "scratch_file", "scratch_folder", "temp_root", "replacing", "remove_pid", "remove_stale", "alive", "SHORT_NAME"]

# staging: a run's output being written; probe: prepare()'s test that the parent is writable; old: the previous
# output during the swap; tmp: a file being written atomically.
KINDS = ("staging", "probe", "old", "tmp")
# An output name longer than this is shortened in its scratch names (its start and a hash), so that a name the file
# system accepts always has scratch names it accepts too (NAME_MAX is 255 bytes on Linux).
SHORT_NAME = 80
_NAME = re.compile(r"^\.(?P<name>.*)\.(?P<kind>" + "|".join(KINDS) + r")-(?P<pid>\d+)-[^/]*$")
_TEMP = re.compile(r"^gbr-[a-z]+-(?P<pid>\d+)-[^/]*$")


def _short(name: str) -> str:
    data = name.encode("utf-8", "surrogateescape")
    if len(data) <= SHORT_NAME:
        return name
    digest = hashlib.sha256(data).hexdigest()[:10]
    return data[:40].decode("utf-8", "ignore") + "~" + digest


def prefix(path, kind: str, pid: int | None = None) -> str:
    """The name prefix of ``path``'s scratch of ``kind`` made by process ``pid`` (this one by default)."""
    if kind not in KINDS:
        raise ValueError(f"scratch kind {kind!r}: one of {KINDS}")
    return f".{_short(Path(path).name)}.{kind}-{os.getpid() if pid is None else pid}-"


def scratch_file(path, kind: str = "tmp", suffix: str = "") -> tuple[int, str]:
    """``(fd, name)`` of a new scratch file beside ``path`` (as :func:`tempfile.mkstemp`)."""
    return tempfile.mkstemp(dir=Path(path).parent, prefix=prefix(path, kind), suffix=suffix)


def scratch_folder(path, kind: str = "staging") -> Path:
    """A new scratch folder beside ``path`` (as :func:`tempfile.mkdtemp`, mode 0700)."""
    return Path(tempfile.mkdtemp(dir=Path(path).parent, prefix=prefix(path, kind)))


def temp_root(what: str) -> Path:
    """A new folder ``gbr-<what>-<pid>-XXXX`` in the system's temporary directory, for a run's scratch there."""
    return Path(tempfile.mkdtemp(prefix=f"gbr-{what}-{os.getpid()}-"))


@contextlib.contextmanager
def replacing(path, suffix: str = ""):
    """``(fd, name)`` of a scratch file beside ``path`` (mode as the umask makes files), which replaces ``path`` in one rename
    when the block ends, and is removed when it fails (an interrupt included): ``path`` is whole and old or whole and new."""
    from models.trajectory import current_umask

    fd, tmp = scratch_file(path, "tmp", suffix)
    try:
        os.fchmod(fd, 0o666 & ~current_umask())  # mkstemp's 0600 is for the scratch file; the result follows the umask
        yield fd, tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _remove(path: Path) -> None:
    try:
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink()
    except OSError:
        pass  # another process removed it first, or it is not ours to remove: nothing to report


def _entries(folder: Path):
    try:
        with os.scandir(folder) as it:
            return [Path(e.path) for e in it]
    except OSError:
        return []


def _scratch_pid(path: Path) -> int | None:
    m = _NAME.match(path.name)
    return int(m.group("pid")) if m else None


def remove_pid(pid: int, folders, depth: int = 3, temp: bool = True) -> list:
    """Remove the scratch of process ``pid`` in ``folders`` and their subfolders ``depth`` levels down (and, with ``temp``,
    its ``gbr-*-<pid>-*`` folders in the system's temporary directory); return what was removed."""
    removed = []

    def visit(folder: Path, level: int):
        for entry in _entries(folder):
            if _scratch_pid(entry) == pid:
                _remove(entry)
                removed.append(entry)
            elif level < depth and entry.name[:1] != "." and entry.is_dir() and not entry.is_symlink():
                visit(entry, level + 1)

    for folder in dict.fromkeys(Path(f) for f in folders):
        if folder.is_dir():
            visit(folder, 0)
    if temp:
        for entry in _entries(Path(tempfile.gettempdir())):
            m = _TEMP.match(entry.name)
            if m and int(m.group("pid")) == pid:
                _remove(entry)
                removed.append(entry)
    return removed


def remove_stale(folder, temp: bool = False) -> list:
    """Remove the scratch in ``folder`` (not below it) of processes that are no longer alive, and with ``temp`` their
    ``gbr-*-<pid>-*`` folders in the system's temporary directory; return what was removed."""
    removed = []
    entries = _entries(Path(folder))
    if temp:
        entries += [e for e in _entries(Path(tempfile.gettempdir())) if _TEMP.match(e.name)]
    for entry in entries:
        m = _NAME.match(entry.name) or (_TEMP.match(entry.name) if temp else None)
        if m and int(m.group("pid")) != os.getpid() and not alive(int(m.group("pid"))):
            _remove(entry)
            removed.append(entry)
    return removed
