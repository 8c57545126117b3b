"""Every exit honest: the destination probed first, results written as a unit, interrupts in any phase,
resource guards, messages from the right layer (docs/outputs.md, Exit status)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from problems.app.cli import main

ROOT = Path(__file__).resolve().parent.parent


def gbr(*args, cwd=None, timeout=300, env=None):
    """The command as a user runs it: a separate process, its exit status and its stderr."""
    done = subprocess.run([sys.executable, "-m", "problems.app.cli", *map(str, args)], cwd=cwd or ROOT, capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, **(env or {})})
    return done.returncode, done.stdout, done.stderr


# --------------------------------------------------------------------------- the destination first


def _no_work(what):
    def stub(*args, **kwargs):
        raise RuntimeError(f"{what} before the refusal")

    return stub


@pytest.mark.parametrize("where, reason", [
    ("file", "it is a file, not a folder"),
    ("file/below", "a part of the path is a file"),
    ("/proc/x", "cannot write in /proc"),
    ("foreign", "the folder exists and is not a gbr output"),
])
def test_an_output_folder_that_cannot_be_written_is_refused_before_any_work(tmp_path, capsys, monkeypatch, where, reason):
    import problems.app.cli as cli

    # fig14 would take a minute: refused before its BLAS, its build or its solve start (the run is a forked child:
    # a stub called there raises, and the run ends as an internal error with another exit status and message)
    monkeypatch.setattr(cli, "activate_blas", _no_work("the BLAS shim was activated"))
    monkeypatch.setattr(cli, "run_solve", _no_work("the solve started"))
    (tmp_path / "file").write_text("x")
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "thesis.tex").write_text("precious")
    out = where if where.startswith("/") else tmp_path / where
    assert main(["solve", "fig14", "--out", str(out), "--no-plot"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gbr: error: --out") and reason in err[0]
    assert (tmp_path / "foreign" / "thesis.tex").read_text() == "precious"


def test_a_read_only_folder_is_refused(tmp_path, capsys):
    if os.geteuid() == 0:
        pytest.skip("root writes anywhere")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    assert main(["solve", "fig7", "--out", str(ro / "x"), "--no-plot"]) == 2
    assert "permission denied" in capsys.readouterr().err


# --------------------------------------------------------------------------- results as a unit


def test_a_run_replaces_its_folder_whole_and_files_follow_the_umask(tmp_path):
    out = tmp_path / "fig7"
    assert main(["solve", "fig7", "--out", str(out), "--quiet", "--intervals", "30"]) == 0
    first = json.loads((out / "summary.json").read_text())
    (out / "stale.txt").write_text("from an older run")
    assert main(["solve", "fig7", "--out", str(out), "--quiet", "--intervals", "31", "--no-plot"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["summary.json", "trajectory.csv"]  # the older run's files are gone
    second = json.loads((out / "summary.json").read_text())
    assert (first["method"]["intervals"], second["method"]["intervals"]) == (30, 31)
    assert len((out / "trajectory.csv").read_text().splitlines()) == 31 + 2
    mask = os.umask(0o022)
    os.umask(mask)
    for path in (out, out / "summary.json", out / "trajectory.csv"):
        assert path.stat().st_mode & 0o777 == (0o777 if path.is_dir() else 0o666) & ~mask
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging folder left


def test_two_runs_to_one_folder_never_mix_their_files(tmp_path):
    out = tmp_path / "both"
    runs = [subprocess.Popen([sys.executable, "-m", "problems.app.cli", "solve", "fig7", "--out", str(out), "--quiet", "--no-plot",
                              "--intervals", str(k)], cwd=ROOT, stderr=subprocess.PIPE) for k in (40, 41)]
    assert [r.wait(timeout=300) for r in runs] == [0, 0]
    K = json.loads((out / "summary.json").read_text())["method"]["intervals"]
    assert len((out / "trajectory.csv").read_text().splitlines()) == K + 2  # the csv of the run whose summary is there


# --------------------------------------------------------------------------- interrupts


def _interrupt(args, when, sig, tmp_path, previous=True, wait=0.0):
    """Start ``gbr args``, wait until its output has a line starting with ``when`` (then ``wait`` seconds more), send ``sig``;
    (exit status, output, seconds to exit)."""
    out = tmp_path / "out"
    if previous:
        assert main(["solve", "fig7", "--out", str(out), "--quiet", "--no-plot", "--intervals", "20"]) == 0
        before = {p.name: p.read_bytes() for p in out.iterdir()}
    proc = subprocess.Popen([sys.executable, "-m", "problems.app.cli", *args, "--out", str(out)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    seen = []
    for line in proc.stdout:
        seen.append(line)
        if line.startswith(when):
            break
    time.sleep(wait)
    t0 = time.perf_counter()
    proc.send_signal(sig)
    rest = proc.stdout.read()
    code = proc.wait(timeout=30)
    took = time.perf_counter() - t0
    if previous:
        assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # the previous results exactly as they were
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    return code, "".join(seen) + rest, took


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupt_during_the_solve_ends_the_run_at_once_and_writes_nothing(tmp_path, sig):
    code, err, took = _interrupt(["solve", "fig14", "--no-plot"], "solving", sig, tmp_path)
    assert code == 130 and took < 2.0
    assert "gbr: interrupted during" in err


@pytest.mark.parametrize("args, after, wait, phase", [
    (["solve", "fig14", "--no-plot"], "solving", 0.5, "build"),            # a long symbolic build (C++)
    (["solve", "fig14", "--no-plot"], "build ", 0.0, "warm start"),        # the barycenter's own solve
    (["solve", "fig12", "--no-plot"], "solve ", 0.0, "verification"),      # CVODES over 60 time units
])
def test_an_interrupt_in_each_phase_says_which_and_writes_nothing(tmp_path, args, after, wait, phase):
    code, err, took = _interrupt(args, after, signal.SIGINT, tmp_path, previous=False, wait=wait)
    assert code == 130 and took < 2.0
    assert f"interrupted during {phase};" in err, err
    assert not (tmp_path / "out").exists()  # nothing written


def test_an_interrupt_while_plotting_writes_nothing(tmp_path):
    code, err, took = _interrupt(["solve", "fig7", "--intervals", "20"], "writing", signal.SIGINT, tmp_path)
    assert code == 130 and took < 2.0
    assert "interrupted during plots" in err or "interrupted during writing" in err


# --------------------------------------------------------------------------- resource guards and caps


def test_a_problem_too_large_for_the_machine_is_refused_before_the_build(tmp_path, capsys, monkeypatch):
    import importlib

    # the build, the warm start and the solve all start in ocp.entry._solve (called there, the run is an internal error)
    monkeypatch.setattr(importlib.import_module("ocp.entry"), "_solve", _no_work("the build started"))
    path = tmp_path / "big.toml"
    path.write_text('name = "big"\n[agents]\ndrivers = [[1.0, 0.0]]\nevaders = { uniform = [[-0.2, 0.2], [-0.2, 0.2]], count = 1000 }\n'
                    '[objective]\nkind = "stabilization"\ntarget = [1.0, 1.0]\n[horizon]\nfinal_time = 10.0\n')
    assert main(["solve", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "this problem needs about" in err and "GB" in err and "memory_limit_gb" in err and "--memory-limit" in err
    # a limit given by hand is the one applied
    assert main(["solve", "fig7", "--out", str(tmp_path / "o7"), "--memory-limit", "0.01", "--no-plot"]) == 2
    assert "more than the limit of 0.01 GB" in capsys.readouterr().err


@pytest.mark.parametrize("args, message", [
    (["simulate", "fig3", "--samples", "0"], "--samples 0: give between 2 and 1,000,000"),
    (["simulate", "fig3", "--samples", "-3"], "--samples -3: give between 2"),
    (["simulate", "fig3", "--samples", str(10**9)], "give between 2 and 1,000,000"),
    (["solve", "fig7", "--intervals", str(10**9)], "method.intervals = 1000000000 must be an integer <= 100000"),
])
def test_stated_caps(args, message, tmp_path, capsys):
    assert main([*args, "--out", str(tmp_path / "o")]) == 2
    assert message in capsys.readouterr().err


# --------------------------------------------------------------------------- messages from the right layer


def _file(tmp_path, text, name="p.toml", encoding="utf-8"):
    path = tmp_path / name
    path.write_bytes(text.encode(encoding))
    return path


FIG7 = '[agents]\ndrivers = [[-3.0, 0.0]]\nevaders = [[0.0, 0.0]]\n[objective]\ntarget = [-1.0, 1.0]\n'


def test_a_byte_order_mark_is_accepted(tmp_path, capsys):
    path = _file(tmp_path, FIG7, encoding="utf-8-sig")
    assert main(["show", str(path)]) == 0
    assert "target = [-1.0, 1.0]" in capsys.readouterr().out


def test_messages_name_the_file_or_key_and_the_fix(tmp_path, capsys):
    garbage = tmp_path / "garbage.csv"
    garbage.write_text("t,a,b\n1,2\n3,4,5,6\n")
    cases = [
        (["solve", str(tmp_path)], "is a folder, not a problem file"),
        (["solve", str(_file(tmp_path, FIG7 + '[warm_start]\nkind = "solution"\npath = "garbage.csv"\n', "ws.toml"))],
         "garbage.csv: row 2 has 2 fields, the header 3; give a trajectory.csv that gbr wrote"),
        (["solve", str(_file(tmp_path, FIG7.replace("[-1.0, 1.0]", "[1e300, 1.0]"), "far.toml"))],
         "objective.target = [1e+300, 1.0] is too far out; give coordinates within +-1e+06"),
        (["solve", str(_file(tmp_path, FIG7.replace("[-3.0, 0.0]", "[1e-12, 0.0]"), "close.toml"))],
         "is on evader 1: f_e is singular where they meet, closer than 1e-09 (1e-12 apart)"),
    ]
    for args, message in cases:
        assert main([*args, "--out", str(tmp_path / "o"), "--no-plot"]) == 2, args
        err = capsys.readouterr().err
        errors = [line for line in err.splitlines() if line.startswith("gbr: error:")]  # beside the phases done so far
        assert len(errors) == 1 and message in errors[0] and "Traceback" not in err, (args, err)


def test_an_interrupted_runs_scratch_folders_are_removed_by_its_parent(tmp_path):
    """The staging folder and prepare()'s probe of a killed child, found by the child's pid; another process's stay."""
    from problems.app.interrupts import _remove_staging
    from problems.app.staging import SCRATCH_KINDS, staging_prefix

    out = tmp_path / "out"
    mine = [tmp_path / f"{staging_prefix(out, 4242, kind)}x" for kind in SCRATCH_KINDS]
    other = tmp_path / f"{staging_prefix(out, 4243, 'probe')}x"
    for folder in [*mine, other]:
        folder.mkdir()
    _remove_staging(4242, [out])
    assert not any(f.exists() for f in mine) and other.is_dir()
