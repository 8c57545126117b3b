"""The BLAS shim (ocp/blas.py): its routines against casadi's own, and that MUMPS really calls it."""

from __future__ import annotations

import ctypes
import os
import platform
import shutil
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ocp import blas

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# Where the shim can be built it must be on: a failure to build is a failure, not a skip.
CAN_BUILD = (sys.platform.startswith("linux") and platform.machine() == "x86_64" and shutil.which("nm")
             and (shutil.which("gcc") or shutil.which("cc")) and os.environ.get("GBR_BLAS", "").lower() != "casadi"
             and blas._paths()[1] is not None)
needs_shim = pytest.mark.skipif(not CAN_BUILD, reason="the shim needs Linux x86-64, a C compiler and nm")


@needs_shim
def test_the_shim_is_active_where_it_can_be_built():
    assert blas.status()["active"], blas.status()


def _libs():
    real, _ = blas._paths()
    return ctypes.CDLL(blas.status()["library"]), ctypes.CDLL(real)


def _p(a):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def _i(v):
    return ctypes.byref(ctypes.c_int(v))


def _d(v):
    return ctypes.byref(ctypes.c_double(v))


def _s(c):
    return ctypes.c_char_p(c.encode())


@needs_shim
@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 230), k=st.integers(0, 140), uplo=st.sampled_from("LUlu"), ta=st.sampled_from("NTCnt"),
       tb=st.sampled_from("NTCnt"), beta=st.sampled_from([0.0, 1.0, -0.5]), seed=st.integers(0, 2**16))
def test_dgemmt_by_blocks_matches_casadis_and_leaves_the_other_triangle(n, k, uplo, ta, tb, beta, seed):
    shim, real = _libs()
    rng = np.random.default_rng(seed)
    # 'C' (conjugate transpose) is 'T' for real matrices
    lda = (n if ta in "Nn" else k) + 2
    ldb = (k if tb in "Nn" else n) + 1
    ldc = n + 3
    A = np.asfortranarray(rng.standard_normal((max(lda, 1), max(k if ta in "Nn" else n, 1))))
    B = np.asfortranarray(rng.standard_normal((max(ldb, 1), max(n if tb in "Nn" else k, 1))))
    C0 = np.asfortranarray(rng.standard_normal((ldc, n)))
    tri = np.tril_indices(n) if uplo in "Ll" else np.triu_indices(n)
    if beta == 0.0:
        C0[tri] = np.nan  # beta = 0: C must not be read
    out = []
    for lib in (shim, real):
        C = C0.copy(order="F")
        lib.dgemmt_(_s(uplo), _s(ta), _s(tb), _i(n), _i(k), _d(1.3), _p(A), _i(lda), _p(B), _i(ldb), _d(beta), _p(C), _i(ldc))
        out.append(C)
    opA = A[: (n if ta in "Nn" else k), : (k if ta in "Nn" else n)]
    opA = opA if ta in "Nn" else opA.T
    opB = B[: (k if tb in "Nn" else n), : (n if tb in "Nn" else k)]
    opB = opB if tb in "Nn" else opB.T
    expect = C0.copy()
    full = 1.3 * (opA @ opB) + (0.0 if beta == 0.0 else beta * np.nan_to_num(C0[:n, :n]))
    expect[tri] = full[tri]
    np.testing.assert_allclose(out[0], out[1], rtol=1e-12, atol=1e-12, equal_nan=True)
    np.testing.assert_allclose(out[0], expect, rtol=1e-10, atol=1e-10, equal_nan=True)


@needs_shim
def test_the_wrapped_level_2_and_3_routines_match_numpy():
    shim, _ = _libs()
    calls = blas.fast_calls()
    rng = np.random.default_rng(1)
    m, n, k = 37, 29, 41
    A = np.asfortranarray(rng.standard_normal((m, k)))
    B = np.asfortranarray(rng.standard_normal((k, n)))
    C = np.asfortranarray(rng.standard_normal((m, n)))
    expect = 0.7 * A @ B - 2.0 * C
    shim.dgemm_(_s("N"), _s("N"), _i(m), _i(n), _i(k), _d(0.7), _p(A), _i(m), _p(B), _i(k), _d(-2.0), _p(C), _i(m))
    np.testing.assert_allclose(C, expect, rtol=1e-12)

    T = np.asfortranarray(np.triu(rng.standard_normal((m, m))) + 5 * np.eye(m))
    X = np.asfortranarray(rng.standard_normal((m, n)))
    expect = np.linalg.solve(T, 2.0 * X)
    shim.dtrsm_(_s("L"), _s("U"), _s("N"), _s("N"), _i(m), _i(n), _d(2.0), _p(T), _i(m), _p(X), _i(m))
    np.testing.assert_allclose(X, expect, rtol=1e-10)

    x, y = rng.standard_normal(k), rng.standard_normal(m)
    expect = 1.5 * A @ x + 0.5 * y
    shim.dgemv_(_s("N"), _i(m), _i(k), _d(1.5), _p(A), _i(m), _p(x), _i(1), _d(0.5), _p(y), _i(1))
    np.testing.assert_allclose(y, expect, rtol=1e-12)

    S = np.asfortranarray(rng.standard_normal((m, m)))
    expect = np.tril(0.3 * A @ A.T + S)
    shim.dsyrk_(_s("L"), _s("N"), _i(m), _i(k), _d(0.3), _p(A), _i(m), _d(1.0), _p(S), _i(m))
    np.testing.assert_allclose(np.tril(S), expect, rtol=1e-12)
    assert blas.fast_calls() == calls + 4  # each went through numpy's routines, not the fallback

    # a right-side, transposed, unit-diagonal solve and a strided matrix-vector product
    T = np.asfortranarray(np.tril(rng.standard_normal((n, n)), -1) + np.eye(n))
    X = np.asfortranarray(rng.standard_normal((m, n)))
    expect = X @ np.linalg.inv(T.T)
    shim.dtrsm_(_s("R"), _s("L"), _s("T"), _s("U"), _i(m), _i(n), _d(1.0), _p(T), _i(n), _p(X), _i(m))
    np.testing.assert_allclose(X, expect, rtol=1e-9, atol=1e-12)
    xs, ys = rng.standard_normal(2 * m), rng.standard_normal(3 * k)
    expect = ys.copy()
    expect[::3] = A.T @ xs[::2] + ys[::3]
    shim.dgemv_(_s("T"), _i(m), _i(k), _d(1.0), _p(A), _i(m), _p(xs), _i(2), _d(1.0), _p(ys), _i(3))
    np.testing.assert_allclose(ys, expect, rtol=1e-12)


def _run(code: str, **env) -> str:
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300,
                          env={**os.environ, **env})
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout.strip()


SOLVE_FIG13 = """
import ocp
ocp.blas.activate()
from problems import catalog
spec = catalog.get("fig13")
sol = ocp.solve(spec.problem(), spec.method(intervals=40), spec.warm_start(), spec.solver())
print(ocp.blas.status()["active"], ocp.blas.fast_calls(), sol.status, sol.iterations, repr(sol.cost["total"]))
"""


@needs_shim
def test_mumps_calls_the_shim_and_solves_as_with_casadis_blas():
    fast = _run(SOLVE_FIG13).split()
    plain = _run(SOLVE_FIG13, GBR_BLAS="casadi").split()
    assert fast[0] == "True" and int(fast[1]) > 0  # MUMPS's BLAS calls took the fast path
    assert plain[0] == "False" and int(plain[1]) == 0
    assert fast[2] == plain[2] == "Solve_Succeeded"
    assert abs(float(fast[4]) - float(plain[4])) <= 1e-6 * abs(float(plain[4]))


@needs_shim
def test_mumps_products_run_on_one_thread_during_a_solve_only():
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    code = ("import numpy, ocp\nocp.blas.activate()\nbefore = ocp.blas.threads()\n"
            "with ocp.blas.solve_threads():\n    inside = ocp.blas.threads()\nprint(before, inside, ocp.blas.threads())")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    before, inside, after = map(int, done.stdout.split())
    assert inside == 1 and before == after >= 1  # limited inside the solve, numpy's own count outside
    assert _run(code, OPENBLAS_NUM_THREADS="2").split()[1] == "2"  # the user's value is kept


def test_status_says_why_it_is_off():
    out = _run("import ocp; s = ocp.blas.activate(); print(s['active'], s['reason'])", GBR_BLAS="casadi")
    assert out == "False GBR_BLAS=casadi"
    assert _run("import ocp; print(ocp.blas.status()['reason'])") == "not activated"


# Python's audit events for starting a process (subprocess, os.system, fork, exec, spawn, posix_spawn).
SPAWN_EVENTS = ("subprocess.Popen", "os.system", "os.fork", "os.forkpty", "os.exec", "os.spawn", "os.posix_spawn")


def test_the_audit_hook_sees_a_started_process():
    """The check below can fail: the same hook counts a compiler (or any program) run by subprocess."""
    code = (f"import sys, subprocess\nSPAWN = {SPAWN_EVENTS!r}\nstarted = []\n"
            "sys.addaudithook(lambda event, args: started.append(event) if event in SPAWN else None)\n"
            "subprocess.run([sys.executable, '-c', 'pass'], check=True)\nprint(started)")
    assert _run(code) == "['subprocess.Popen']"


@pytest.mark.parametrize("package", ["models", "ocp", "problems"])
def test_importing_a_package_compiles_nothing_writes_nothing_and_keeps_the_environment(package, tmp_path):
    cache = tmp_path / "cache"
    code = (
        f"import os, sys, ctypes, glob\nSPAWN = {SPAWN_EVENTS!r}\n"
        "import numpy\n"
        "lib = glob.glob(os.path.join(os.path.dirname(numpy.__file__) + '.libs', 'libscipy_openblas64_*.so'))\n"
        "get = ctypes.CDLL(lib[0]).scipy_openblas_get_num_threads64_ if lib else (lambda: -1)\n"
        "before, env = get(), dict(os.environ)\n"
        "started = []  # every process the import starts (a compiler, nm), as Python's audit events name them\n"
        "sys.addaudithook(lambda event, args: started.append(event) if event in SPAWN else None)\n"
        f"import {package}\n"
        "maps = open('/proc/self/maps').read()\n"
        "print(len(started), get() == before, dict(os.environ) == env, 'blas-shim' in maps, 'libcasadi-tp-openblas' in maps)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                          env={**os.environ, "XDG_CACHE_HOME": str(cache), "PYTHONPATH": ROOT})
    assert done.returncode == 0, done.stderr[-2000:]
    started, threads_kept, env_kept, shim_loaded, ipopt_blas_loaded = done.stdout.split()
    assert (started, threads_kept, env_kept, shim_loaded, ipopt_blas_loaded) == ("0", "True", "True", "False", "False")
    assert not cache.exists() and os.listdir(tmp_path) == []  # no cache, no file in the working directory


def test_a_build_removes_its_own_installations_stale_builds_only(tmp_path, monkeypatch):
    """Two virtual environments share ~/.cache/gbr: each keeps its build (they used to delete each other's).

    The build's bookkeeping with the compile replaced by a file write (the real compile is the suite's own, see conftest,
    and test_mumps_calls_the_shim_and_solves_as_with_casadis_blas runs on it)."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    real, fast = "/opt/casadi/libcasadi-tp-openblas.so.0", "/opt/numpy.libs/libscipy_openblas64_-abc.so"
    monkeypatch.setattr(blas, "_key", lambda r, f: "0123456789abcdef" if (r, f) == (real, fast) else pytest.fail("another installation"))
    compiled = []

    def compile_(r, f, output, directory, notify=None):
        assert (r, f) == (real, fast) and os.path.dirname(output) == directory == str(tmp_path / "gbr")
        assert os.path.basename(output).startswith("blas-shim-") and output.endswith(".part")  # never a name a reader loads
        compiled.append(output)
        with open(output, "wb") as fh:
            fh.write(b"new build")

    monkeypatch.setattr(blas, "_compile", compile_)
    cache = tmp_path / "gbr"
    cache.mkdir(mode=0o700)
    install = blas._install(real, fast)
    assert install == blas._install(real, fast) not in ("ffffffff", blas._install(real, fast + "x"))  # one name per pair of BLAS files
    older = cache / f"blas-shim-{install}-0000000000000000.so"  # this installation, an older casadi, numpy or gbr
    also_older = cache / f"blas-shim-{install}-ffffffffffffffff.so"
    other = cache / "blas-shim-ffffffff-1111111111111111.so"  # another virtual environment's
    building = cache / f"blas-shim-{install}-x1y2z3.part"  # a concurrent process's build in progress
    unrelated = cache / f"notes-{install}.so"
    for path in (older, also_older, other, building, unrelated):
        path.write_bytes(path.name.encode())
    library = blas._build(real, fast)
    assert library == str(cache / f"blas-shim-{install}-0123456789abcdef.so") and open(library, "rb").read() == b"new build"
    assert not older.exists() and not also_older.exists()
    assert all(p.read_bytes() == p.name.encode() for p in (other, building, unrelated))  # everything not this installation's build
    assert len(compiled) == 1 and not os.path.exists(compiled[0])  # the part file became the library
    assert blas._build(real, fast) == library and len(compiled) == 1  # built once: the second call finds it
    assert sorted(os.listdir(cache)) == sorted([os.path.basename(library), other.name, building.name, unrelated.name])


def test_a_failed_compile_leaves_no_part_file_and_removes_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    real, fast = "/opt/casadi/libcasadi-tp-openblas.so.0", "/opt/numpy.libs/libscipy_openblas64_-abc.so"
    monkeypatch.setattr(blas, "_key", lambda r, f: "0123456789abcdef")

    def compile_(r, f, output, directory, notify=None):
        with open(output, "wb") as fh:
            fh.write(b"half a build")
        raise subprocess.CalledProcessError(1, ["gcc"], stderr=b"shim.c:1: error: no")

    monkeypatch.setattr(blas, "_compile", compile_)
    (tmp_path / "gbr").mkdir(mode=0o700)
    older = tmp_path / "gbr" / f"blas-shim-{blas._install(real, fast)}-0000000000000000.so"
    older.write_bytes(b"old")
    with pytest.raises(subprocess.CalledProcessError):
        blas._build(real, fast)
    assert os.listdir(tmp_path / "gbr") == [older.name] and older.read_bytes() == b"old"  # the working older build stays


@needs_shim
def test_the_symbols_a_library_imports_that_the_shim_does_not_forward_are_found(tmp_path):
    """_unprovided, with one nm over the folder: a library that imports a BLAS's data symbol (which the shim does not
    forward, only functions) is found, beside a file nm cannot read (skipped, as one nm per file skipped it)."""
    cc = shutil.which("gcc") or shutil.which("cc")
    (tmp_path / "real.c").write_text("int blas_flag_ = 1;\nvoid ddot_(void) {}\n")
    (tmp_path / "user.c").write_text("extern int blas_flag_;\nvoid ddot_(void);\nint use(void) { ddot_(); return blas_flag_; }\n")
    real = tmp_path / "libreal.so"
    subprocess.run([cc, "-shared", "-fPIC", "-o", str(real), str(tmp_path / "real.c")], check=True)
    subprocess.run([cc, "-shared", "-fPIC", "-o", str(tmp_path / "libuser.so"), str(tmp_path / "user.c"), "-L", str(tmp_path), "-lreal"],
                   check=True)
    (tmp_path / "libbroken.so").write_text("not a library")
    defined = blas._nm("--defined-only", str(real))
    names = blas._exported(defined)
    assert "ddot_" in names and "blas_flag_" not in names
    assert blas._unprovided(str(real), defined, names) == ["blas_flag_"]
    assert blas._unprovided(str(real), defined, names + ["blas_flag_"]) == []
