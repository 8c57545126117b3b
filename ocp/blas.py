"""IPOPT's MUMPS on an optimised BLAS: numpy's OpenBLAS under the name of casadi's.

Why
---
casadi's wheel links MUMPS (and IPOPT) against its own OpenBLAS,
``libcasadi-tp-openblas.so.0``, built for the generic ``CORE2`` target: SSE2
kernels only (``openblas_get_corename()`` says so).  Its dgemm runs at about
16 GFlop/s on one core of this machine, numpy's OpenBLAS (runtime-dispatched
Haswell / SkylakeX kernels) at about 60.  Worse, that OpenBLAS's ``dgemmt``
(the triangular matrix product MUMPS uses for every symmetric Schur update) is
a loop of matrix-vector products: on the 4 x 32 herd it took 11.7 s of a 39-s,
three-iteration solve, all of it memory-bound ``dgemv``.

What
----
:func:`activate` compiles (once, into a cache directory) a small shared library
whose *soname* is ``libcasadi-tp-openblas.so.0`` and loads it before IPOPT's
plugin is loaded.  When the plugin's dependencies are resolved, the dynamic
loader finds a library of that soname already loaded and uses it (glibc
matches DT_NEEDED entries against the sonames of loaded objects), so MUMPS's
and IPOPT's BLAS calls land in this library:

* ``dgemm_``, ``dtrsm_``, ``dsyrk_``, ``dgemv_``: 32-bit-integer wrappers over
  numpy's 64-bit-integer ``scipy_*_64_`` routines;
* ``dgemmt_``: computed by blocks of dgemm (one rectangular product per block of
  columns, the diagonal block through a scratch copy);
* every other function of casadi's OpenBLAS (LAPACK's ``dsyev_``, ``dpotrf_`` ...):
  a one-instruction jump to the real library, loaded privately by path.  If
  casadi's libraries import anything else from it (a data symbol), the shim is
  not built.

The cache is ``$XDG_CACHE_HOME/gbr`` (``~/.cache/gbr``), used only when it is
this user's and not writable by others; else ``gbr-<uid>-blas`` in the temporary
directory, on the same terms (one folder, reused by every run: a home folder that
cannot be written does not mean a build each run); else a private temporary folder of
the process, removed once the library is loaded.  The key covers both BLAS files
and this module, and a new build removes the stale ones of its own installation (another
virtual environment's build stays).  The source goes to the compiler on its standard
input, and the build in progress is ``blas-shim-part-<pid>-*.part``: an interrupted build
leaves no source, and its part is removed by the ``gbr`` command that interrupted it
(:func:`remove_leftovers`) or by the next build.

Nothing happens on import: the ``gbr`` command calls :func:`activate` before its
first solve, a library user calls ``ocp.blas.activate()`` before creating any
IPOPT solver.  The gains are measured by ``gbr bench`` (results/README.md).

Threads
-------
MUMPS's fronts here are a few hundred wide, and OpenBLAS's idle threads spin:
two threads were never faster than one.  :func:`solve_threads` limits both
OpenBLAS libraries (numpy's and casadi's) to one thread, or to
``OPENBLAS_NUM_THREADS`` when the user set it, for the duration of a solve only,
and restores what they had after.

When it stays off
-----------------
It needs Linux on x86-64, a C compiler and ``nm`` on the PATH, numpy's bundled
``scipy_openblas64_`` library, and must run before anything loads IPOPT in the
process.  ``GBR_BLAS=casadi`` in the environment turns it off (``numpy`` or unset: on; any other value: off, and
:func:`status` says why; the ``gbr`` command refuses it).  Whatever
happens, :func:`status` says whether it is on and why not; a failure never stops
a solve, it only leaves casadi's BLAS in place.
"""

from __future__ import annotations

import contextlib
import glob
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile

from .resources import alive

__all__ = ["activate", "status", "fast_calls", "threads", "solve_threads", "shim_source", "remove_leftovers"]

SONAME = "libcasadi-tp-openblas.so.0"
_STATE: dict = {}

# LP64 -> ILP64 wrappers: (Fortran arguments, the call with int64 copies, the int64 routine's prototype).
_WRAPPED = {
    "dgemm_": ("const char*ta,const char*tb,const int*m,const int*n,const int*k,const double*al,const double*a,const int*lda,"
               "const double*b,const int*ldb,const double*be,double*c,const int*ldc",
               "L M=*m,N=*n,K=*k,A=*lda,B=*ldb,C=*ldc; f(ta,tb,&M,&N,&K,al,a,&A,b,&B,be,c,&C,1,1);",
               "const char*,const char*,const L*,const L*,const L*,const double*,const double*,const L*,const double*,const L*,"
               "const double*,double*,const L*,size_t,size_t"),
    "dtrsm_": ("const char*s,const char*u,const char*t,const char*d,const int*m,const int*n,const double*al,const double*a,"
               "const int*lda,double*b,const int*ldb",
               "L M=*m,N=*n,A=*lda,B=*ldb; f(s,u,t,d,&M,&N,al,a,&A,b,&B,1,1,1,1);",
               "const char*,const char*,const char*,const char*,const L*,const L*,const double*,const double*,const L*,double*,"
               "const L*,size_t,size_t,size_t,size_t"),
    "dsyrk_": ("const char*up,const char*t,const int*n,const int*k,const double*al,const double*a,const int*lda,const double*be,"
               "double*c,const int*ldc",
               "L N=*n,K=*k,A=*lda,C=*ldc; f(up,t,&N,&K,al,a,&A,be,c,&C,1,1);",
               "const char*,const char*,const L*,const L*,const double*,const double*,const L*,const double*,double*,const L*,"
               "size_t,size_t"),
    "dgemv_": ("const char*t,const int*m,const int*n,const double*al,const double*a,const int*lda,const double*x,const int*ix,"
               "const double*be,double*y,const int*iy",
               "L M=*m,N=*n,A=*lda,X=*ix,Y=*iy; f(t,&M,&N,al,a,&A,x,&X,be,y,&Y,1);",
               "const char*,const L*,const L*,const double*,const double*,const L*,const double*,const L*,const double*,double*,"
               "const L*,size_t"),
}

_GEMMT_ARGS = ("const char* uplo,const char* ta,const char* tb,const int* n_,const int* k_,const double* alpha,const double* a,"
               "const int* lda_,const double* b,const int* ldb_,const double* beta,double* c,const int* ldc_")

# C = alpha op(A) op(B) + beta C on one triangle, by column blocks of dgemm.
_GEMMT = r"""
#define GBR_NB 96
static __thread double gbr_scratch[GBR_NB * GBR_NB];
static int gbr_is(const char* c, char u) { return *c == u || *c == u + 32; }
static void gbr_fast_dgemmt_(const char* uplo, const char* ta, const char* tb, const int* n_, const int* k_, const double* alpha,
             const double* a, const int* lda_, const double* b, const int* ldb_, const double* beta, double* c, const int* ldc_) {
    L n = *n_, k = *k_, lda = *lda_, ldb = *ldb_, ldc = *ldc_;
    int lower = gbr_is(uplo, 'L'), an = gbr_is(ta, 'N'), bn = gbr_is(tb, 'N');
    const double zero = 0.0;
    for (L c0 = 0; c0 < n; c0 += GBR_NB) {
        L w = n - c0 < GBR_NB ? n - c0 : GBR_NB, c1 = c0 + w, ldt = w;
        const double* bcol = bn ? b + c0 * ldb : b + c0;                 /* op(B)[:, c0:c1] */
#define GBR_AROW(r) (an ? a + (r) : a + (r) * lda)                       /* op(A)[r:, :] */
        fast_dgemm_(ta, tb, &w, &w, &k, alpha, GBR_AROW(c0), &lda, bcol, &ldb, &zero, gbr_scratch, &ldt, 1, 1);
        for (L j = 0; j < w; j++) {                                        /* the diagonal block's triangle only */
            L i0 = lower ? j : 0, i1 = lower ? w : j + 1;
            double* cc = c + c0 + (c0 + j) * ldc;
            const double* tt = gbr_scratch + j * w;
            if (*beta == 0.0) for (L i = i0; i < i1; i++) cc[i] = tt[i];   /* beta = 0: C is not read */
            else for (L i = i0; i < i1; i++) cc[i] = *beta * cc[i] + tt[i];
        }
        if (lower && c1 < n) { L m = n - c1; fast_dgemm_(ta, tb, &m, &w, &k, alpha, GBR_AROW(c1), &lda, bcol, &ldb, beta, c + c1 + c0 * ldc, &ldc, 1, 1); }
        if (!lower && c0 > 0) { L m = c0; fast_dgemm_(ta, tb, &m, &w, &k, alpha, GBR_AROW(0), &lda, bcol, &ldb, beta, c + c0 * ldc, &ldc, 1, 1); }
#undef GBR_AROW
    }
}
"""


def _paths():
    import casadi
    import numpy

    real = os.path.join(os.path.dirname(casadi.__file__), SONAME)
    fast = sorted(glob.glob(os.path.join(os.path.dirname(numpy.__file__) + ".libs", "libscipy_openblas64_*.so")))
    return real, (fast[0] if fast else None)


def _nm(*args, check: bool = True) -> list[list[str]]:
    out = subprocess.run(["nm", "-D", *args], capture_output=True, text=True, check=check, timeout=60).stdout
    return [line.split() for line in out.splitlines()]


def _exported(defined) -> list[str]:
    """Of ``nm --defined-only`` lines, the functions the shim forwards (text, weak and IFUNC symbols)."""
    return sorted(parts[2] for parts in defined if len(parts) == 3 and parts[1] in "TWi")


def _unprovided(real: str, defined, names) -> list[str]:
    """Symbols casadi's libraries import from ``real`` that the shim would not define (its data symbols, say)."""
    provided, defined = set(names), {parts[2] for parts in defined if len(parts) == 3}
    directory = os.path.dirname(real)
    paths = sorted(p for p in glob.glob(os.path.join(directory, "*.so*")) if os.path.realpath(p) != os.path.realpath(real) and not os.path.islink(p))
    if not paths:
        return []
    # One nm over every library, not one process per library (which made the first build slow): only the union of what
    # they import matters, and nm reads on past a file it cannot read (its status is then not 0, and that file adds nothing).
    needed = {parts[1] for parts in _nm("--undefined-only", *paths, check=False) if len(parts) == 2}
    return sorted((needed & defined) - provided)


def shim_source(real: str, fast: str, names) -> str:
    """C source of the shim: wrappers for the hot routines, jumps to ``real`` for every other name."""
    own = set(_WRAPPED) | {"dgemmt_"}
    src = ["#define _GNU_SOURCE", "#include <dlfcn.h>", "#include <stdint.h>", "#include <stddef.h>", "#include <stdio.h>",
           "typedef int64_t L;"]
    for n in names:
        if n not in own:
            src.append(f'__attribute__((visibility("hidden"))) void* gbr_real_{n};')
            src.append(f'__asm__(".globl {n}\\n.type {n},@function\\n{n}:\\n jmp *gbr_real_{n}(%rip)\\n");')
    src.append("int gbr_shim_ready = 0;")
    src.append("unsigned long gbr_shim_calls = 0;  /* calls that took the fast path: tests read it */")
    for n, (args, body, proto) in _WRAPPED.items():
        src.append(f"static void (*fast_{n})({proto});")
        src += _entry_point(n, args)
        src.append(f"static void gbr_fast_{n}({args}) {{ void (*f)({proto}) = fast_{n}; {body} }}")
    src += _entry_point("dgemmt_", _GEMMT_ARGS)  # its gbr_fast_dgemmt_ is _GEMMT
    src.append(_GEMMT)
    src.append("__attribute__((constructor)) static void gbr_shim_init(void) {")
    src.append(f'  void* r = dlopen("{real}", RTLD_NOW | RTLD_LOCAL); void* q = dlopen("{fast}", RTLD_NOW | RTLD_LOCAL);')
    src.append('  if (!r || !q) { fprintf(stderr, "gbr BLAS shim: %s\\n", dlerror()); return; }')
    src += [f'  gbr_real_{n} = dlsym(r, "{n}");' for n in sorted(set(names) | own)]
    src += [f'  fast_{n} = dlsym(q, "scipy_{n}64_");' for n in _WRAPPED]
    src.append("  gbr_shim_ready = " + " && ".join(f"fast_{n}" for n in _WRAPPED) + ";")
    src.append("}")
    return "\n".join(src) + "\n"


def _entry_point(n: str, args: str) -> list[str]:
    """The exported routine ``n``: casadi's own unless every fast routine was found, else ``gbr_fast_n`` (counted)."""
    names = ", ".join(a.split("*")[-1].strip() for a in args.split(","))
    return [f'__attribute__((visibility("hidden"))) void* gbr_real_{n};',
            f"static void gbr_fast_{n}({args});",
            f"void {n}({args}) {{ if (!gbr_shim_ready) {{ ((void (*)({args}))gbr_real_{n})({names}); return; }} "
            f"__atomic_fetch_add(&gbr_shim_calls, 1, __ATOMIC_RELAXED); gbr_fast_{n}({names}); }}"]


def _cache_path() -> str:
    """``$XDG_CACHE_HOME/gbr`` (or ``~/.cache/gbr``), whether it exists or not."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "gbr")


def _private(path: str, create: bool = True) -> bool:
    """Whether ``path`` is a folder of this user's that nobody else may write (created, mode 0700, when missing)."""
    try:
        if create:
            os.makedirs(path, mode=0o700, exist_ok=True)
        st = os.lstat(path)
    except OSError:
        return False
    import stat

    return stat.S_ISDIR(st.st_mode) and st.st_uid == os.getuid() and not st.st_mode & 0o022 and os.access(path, os.W_OK)


def _cache_dir() -> str | None:
    """``$XDG_CACHE_HOME/gbr`` (or ``~/.cache/gbr``), owned by this user and not writable by others; else None."""
    path = _cache_path()
    return path if _private(path) else None


def _fallback_path() -> str:
    """Where the shim is cached when the home folder cannot hold it: one folder of this user's in the temporary directory
    (not a new one each run)."""
    return os.path.join(tempfile.gettempdir(), f"gbr-{os.getuid()}-blas")


def _directory() -> tuple[str, bool]:
    """``(folder, scratch)``: where the shim is built and kept -- the cache, else this user's folder in the temporary
    directory -- or, when neither is safe (another user's folder of that name), a scratch folder of this process's that is
    removed once the shim is loaded (``scratch`` true)."""
    cache = _cache_dir()
    if cache is not None:
        return cache, False
    fallback = _fallback_path()
    if _private(fallback):
        return fallback, False
    # Named as gbr's scratch (problems.app.scratch): an interrupted run's is removed by its parent or the next run.
    return tempfile.mkdtemp(prefix=f"gbr-blas-{os.getpid()}-"), True


def _part_prefix(pid: int | None = None) -> str:
    """The name prefix of a build in progress of process ``pid`` (this one): never a name a reader loads."""
    return f"blas-shim-part-{os.getpid() if pid is None else pid}-"


def _install(real: str, fast: str) -> str:
    """Which installation a build is for (the paths of both BLAS files): two virtual environments keep a build each."""
    return hashlib.sha256(f"{real}\0{fast}".encode()).hexdigest()[:8]


def _key(real: str, fast: str) -> str:
    """What the cached library depends on: both BLAS files and this module's own text."""
    parts = [real, str(os.stat(real).st_mtime_ns), fast, str(os.stat(fast).st_mtime_ns)]
    with open(__file__, "rb") as fh:
        parts.append(hashlib.sha256(fh.read()).hexdigest())
    return hashlib.sha256("\0".join(parts).encode()).hexdigest()[:16]


def _build(real: str, fast: str, notify=None, directory: str | None = None) -> str:
    directory = directory or _directory()[0]
    install = _install(real, fast)
    library = os.path.join(directory, f"blas-shim-{install}-{_key(real, fast)}.so")
    if os.path.exists(library):
        return library
    _remove_dead_parts(directory)
    fd, part = tempfile.mkstemp(dir=directory, prefix=_part_prefix(), suffix=".part")  # unique per process
    os.close(fd)
    try:
        _compile(real, fast, part, directory, notify)
        os.replace(part, library)  # atomic: a concurrent build sees all of one library or none
        _remove_stale(directory, install, library)
    finally:
        if os.path.exists(part):
            os.remove(part)
    return library


def _compile(real: str, fast: str, output: str, directory: str, notify=None) -> None:
    """Check casadi's libraries against the forwarded names, then compile the shim into ``output``.

    The source goes to the compiler on its standard input: no source file is left anywhere if the build is interrupted."""
    defined = _nm("--defined-only", real)
    names = _exported(defined)
    missing = _unprovided(real, defined, names)
    if missing:
        raise RuntimeError(f"casadi's libraries import {', '.join(missing[:5])} from {SONAME}, which the shim does not forward")
    compiler = next((c for c in ("gcc", "cc") if shutil.which(c)), None)
    if compiler is None:
        raise RuntimeError("no C compiler (gcc or cc) on the PATH")
    if notify is not None:
        notify(f"building the BLAS shim for MUMPS once, into {directory} (a few seconds; GBR_BLAS=casadi skips it)")
    subprocess.run([compiler, "-O2", "-shared", "-fPIC", "-x", "c", "-", "-o", output, f"-Wl,-soname,{SONAME}", "-ldl"],
                   input=shim_source(real, fast, names).encode(), check=True, capture_output=True, timeout=300)


def _remove_dead_parts(directory: str) -> None:
    """Remove the builds in progress of processes that are gone (an interrupted first build)."""
    for part in glob.glob(os.path.join(directory, "blas-shim-part-*-*.part")):
        pid = os.path.basename(part)[len("blas-shim-part-"):].split("-", 1)[0]
        if pid.isdigit() and not alive(int(pid)):
            with contextlib.suppress(OSError):
                os.remove(part)


def remove_leftovers(pid: int) -> list:
    """Remove the build in progress of process ``pid`` (killed while it built the shim) from the cache and the fallback
    folder; return what was removed.  For the ``gbr`` command, whose parent cleans up after a killed child."""
    removed = []
    for directory in (_cache_path(), _fallback_path()):
        for part in glob.glob(os.path.join(directory, _part_prefix(pid) + "*.part")):
            with contextlib.suppress(OSError):
                os.remove(part)
                removed.append(part)
    return removed


def _remove_stale(directory: str, install: str, library: str) -> None:
    """Remove ``install``'s other builds from ``directory`` (for an older casadi, numpy or gbr); other installations' stay.

    A process using a removed build keeps its mapping; a concurrent build's ``.part`` file is not a build.
    """
    for stale in glob.glob(os.path.join(directory, f"blas-shim-{install}-*.so")):
        if stale != library:
            os.remove(stale)


def _loaded(path: str) -> bool:
    try:
        with open("/proc/self/maps") as fh:
            target = os.path.realpath(path)
            return any(line.rstrip().endswith((path, target)) for line in fh)
    except OSError:
        return False


def activate(notify=None) -> dict:
    """Load the shim if it can be used here; return :func:`status`.  Idempotent, never raises.

    ``notify(message)`` is called once, before the library is compiled for the first time
    (a few seconds; later processes load the cached build).
    """
    if _STATE:
        return status()
    _STATE.update(active=False, reason="", library=None)
    try:
        choice = os.environ.get("GBR_BLAS", "")
        if choice == "casadi":
            _STATE["reason"] = "GBR_BLAS=casadi"
        elif choice not in ("", "numpy"):
            # A value that is neither (a typo, 'casadi ' with a space) changes nothing: casadi's own BLAS, and the reason says so.
            _STATE["reason"] = f"GBR_BLAS={choice!r} is neither numpy nor casadi (unset it, or give one of them)"
        elif not (sys.platform.startswith("linux") and platform.machine() == "x86_64"):
            _STATE["reason"] = f"needs Linux on x86-64 (this is {sys.platform} on {platform.machine()})"
        else:
            real, fast = _paths()
            if not os.path.exists(real):
                _STATE["reason"] = f"casadi has no {SONAME}"
            elif fast is None:
                _STATE["reason"] = "numpy has no bundled scipy_openblas64_ library"
            elif _loaded(real):
                _STATE["reason"] = "IPOPT was loaded before the shim (call ocp.blas.activate() before the first solve)"
            elif shutil.which("nm") is None:
                _STATE["reason"] = "no nm on the PATH (binutils)"
            else:
                import ctypes

                directory, scratch = _directory()
                try:
                    library = _build(real, fast, notify, directory)
                    handle = ctypes.CDLL(library, mode=ctypes.RTLD_GLOBAL)
                finally:
                    if scratch:  # loaded (a mapping outlives its file), or failed: either way the folder goes
                        shutil.rmtree(directory, ignore_errors=True)
                if ctypes.c_int.in_dll(handle, "gbr_shim_ready").value:
                    _STATE.update(active=True, library=library, fast=fast, reason="numpy's OpenBLAS for dgemm, dgemmt, dtrsm, dsyrk, dgemv")
                else:
                    # Unloaded before IPOPT can bind to it (its jumps may not be filled in).
                    import _ctypes

                    _ctypes.dlclose(handle._handle)
                    _STATE["reason"] = "the shim loaded but did not find numpy's routines"
    except Exception as exc:  # noqa: BLE001 - any failure leaves casadi's BLAS in place, and says why
        _STATE.update(active=False, library=None, reason=f"not built: {_failure(exc)}")
    return status()


def _failure(exc: Exception) -> str:
    if isinstance(exc, subprocess.TimeoutExpired):
        return f"{os.path.basename(str(exc.cmd[0]))} did not finish in {exc.timeout:g} s"
    if isinstance(exc, subprocess.CalledProcessError) and exc.stderr:
        err = exc.stderr.decode(errors="replace") if isinstance(exc.stderr, bytes) else exc.stderr
        return " ".join(err.strip().splitlines()[-1:])
    return str(exc) or type(exc).__name__


def _openblas_threads():
    """``(get, set)`` of each OpenBLAS loaded in this process: numpy's and, once IPOPT is loaded, casadi's."""
    import ctypes

    real, fast = _paths()
    found = []
    for path, get, put in ((fast, "scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
                           (real, "openblas_get_num_threads", "openblas_set_num_threads")):
        if not path or not os.path.exists(path):
            continue
        try:
            lib = ctypes.CDLL(path, mode=os.RTLD_NOLOAD)  # only a library already loaded: never load casadi's early
        except OSError:
            continue
        found.append((getattr(lib, get), getattr(lib, put)))
    return found


@contextlib.contextmanager
def solve_threads():
    """Within the block, every loaded OpenBLAS runs on one thread (``OPENBLAS_NUM_THREADS`` when set); restored after."""
    try:
        wanted = max(1, int(os.environ.get("OPENBLAS_NUM_THREADS", "1")))
    except ValueError:
        wanted = 1
    try:
        libs = _openblas_threads()
        before = [get() for get, _ in libs]
        for _, put in libs:
            put(wanted)
    except (OSError, AttributeError):
        libs, before = [], []
    try:
        yield
    finally:
        for (_, put), n in zip(libs, before):
            put(n)


def threads() -> int:
    """Threads of the OpenBLAS that runs MUMPS's products (numpy's when the shim is on; 0 when off)."""
    if not _STATE.get("active"):
        return 0
    import ctypes

    return int(ctypes.CDLL(_STATE["fast"]).scipy_openblas_get_num_threads64_())


def fast_calls() -> int:
    """How many BLAS calls took the shim's fast path in this process (0 when it is off)."""
    if not _STATE.get("active"):
        return 0
    import ctypes

    return ctypes.c_ulong.in_dll(ctypes.CDLL(_STATE["library"]), "gbr_shim_calls").value


def status() -> dict:
    """``{"active": bool, "reason": str}`` (and the shim's path when active)."""
    return {k: v for k, v in _STATE.items() if v is not None} if _STATE else {"active": False, "reason": "not activated"}
