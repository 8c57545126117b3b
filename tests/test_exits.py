"""Every exit honest: the destination probed first, results written as a unit, interrupts in any phase,
resource guards, messages from the right layer (docs/outputs.md, Exit status)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from problems.app.cli import main
from problems.app.staging import MARKER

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
    ("foreign", "gbr did not write this folder"),
])
def test_an_output_folder_that_cannot_be_written_is_refused_before_any_work(tmp_path, capsys, monkeypatch, where, reason):
    import problems.app.cli as cli

    # fig14 would take a minute: refused before its BLAS, its build or its solve start (the run is a forked child:
    # a stub called there raises, and the run ends as an internal error with another exit status and message)
    import problems.app.runner as runner

    monkeypatch.setattr(cli, "activate_blas", _no_work("the BLAS shim was activated"))
    monkeypatch.setattr(runner, "run_solve", _no_work("the solve started"))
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
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "summary.json", "trajectory.csv"]  # the older run's files are gone
    second = json.loads((out / "summary.json").read_text())
    assert (first["method"]["intervals"], second["method"]["intervals"]) == (30, 31)
    assert len((out / "trajectory.csv").read_text().splitlines()) == 31 + 2
    mask = os.umask(0o022)
    os.umask(mask)
    for path in (out, out / "summary.json", out / "trajectory.csv", out / MARKER):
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


@pytest.fixture(scope="module")
def previous_fig7(tmp_path_factory):
    """A run's results (gbr solve fig7 --intervals 20), written once: each interrupted run is pointed at a copy."""
    out = tmp_path_factory.mktemp("previous") / "out"
    assert main(["solve", "fig7", "--out", str(out), "--quiet", "--no-plot", "--intervals", "20"]) == 0
    return out


def _interrupt(args, phase, sig, tmp_path, previous=None):
    """``gbr args --out tmp/out`` with the test hook (problems.app.interrupts) sending ``sig`` when the run enters ``phase``;
    (exit status, stderr).  The previous results (a copy of the folder ``previous``), when there are some, must be
    byte-identical after, and no scratch left.

    No sleep and no clock: the hook signals at the phase itself, whatever the machine's speed (the child waits there to be
    killed, so the phase it reports is the one it was in)."""
    out = tmp_path / "out"
    if previous:
        shutil.copytree(previous, out)
        before = {p.name: p.read_bytes() for p in out.iterdir()}
    code, _, err = gbr(*args, "--out", out, env={"GBR_TEST_INTERRUPT": f"{phase}:{sig.name}"})
    if previous:
        assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # the previous results exactly as they were
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging folder, no probe, no half-written file
    return code, err


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_an_interrupt_during_the_solve_ends_the_run_and_writes_nothing(tmp_path, sig, previous_fig7):
    code, err = _interrupt(["solve", "fig7", "--no-plot"], "solve", sig, tmp_path, previous=previous_fig7)
    assert code == 130
    assert err.strip().splitlines()[-1] == "gbr: interrupted during solve; nothing was written (the previous results are as they were)"
    assert "Traceback" not in err


@pytest.mark.parametrize("phase", ["start-up", "imports", "parsing", "checking the input", "build", "warm start", "verification",
                                   "writing", "plots", "replacing the folder"])
def test_an_interrupt_in_each_phase_says_which_and_writes_nothing(tmp_path, phase):
    code, err = _interrupt(["solve", "fig7", "--intervals", "20"], phase, signal.SIGINT, tmp_path)
    assert code == 130
    lines = err.strip().splitlines()
    assert lines[-1].startswith(f"gbr: interrupted during {phase}; nothing was written") and "Traceback" not in err, err
    assert not (tmp_path / "out").exists()  # nothing written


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
    """The staging folder, prepare()'s probe and a half-written file of a killed child, found by the child's pid; another
    process's stay."""
    from problems.app import scratch

    out = tmp_path / "out"
    mine = [tmp_path / f"{scratch.prefix(out, kind, 4242)}x" for kind in scratch.KINDS]
    other = tmp_path / f"{scratch.prefix(out, 'probe', 4243)}x"
    for folder in [*mine, other]:
        folder.mkdir()
    scratch.remove_pid(4242, [tmp_path], temp=False)
    assert not any(f.exists() for f in mine) and other.is_dir()
