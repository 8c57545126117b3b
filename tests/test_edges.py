"""The edges of every command, as an adversarial user tries them (issue 30): nothing of the user's ever lost, no resource
ever exhausted, every OS error and signal one line with its exit status, every flag checked.

Each class of the issue has its cases here, each asserting the exit status, the one line, no traceback, and the user's
files and the previous results byte-identical; then a property-based fuzz over every command's flags, in this process.
Interrupts are raised at a named phase by the test hook of :mod:`problems.app.interrupts` (``GBR_TEST_INTERRUPT``), never
after a sleep; nothing here depends on the machine's speed, and the memory guard's cases run against a stated machine.
"""

from __future__ import annotations

import contextlib
import os
import resource
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from problems.app import staging
from problems.app.cli import run_here

ROOT = Path(__file__).resolve().parent.parent


def gbr(*args, env=None, timeout=300, cwd=None, preexec=None, stdout=subprocess.PIPE):
    """``gbr ARGS`` as a user runs it, in a process of its own: (exit status, stdout, stderr)."""
    done = subprocess.run([sys.executable, "-m", "problems.app.cli", *map(str, args)], cwd=cwd or ROOT, stdout=stdout,
                          stderr=subprocess.PIPE, text=True, timeout=timeout, env={**os.environ, **(env or {})}, preexec_fn=preexec)
    return done.returncode, done.stdout or "", done.stderr


def snapshot(folder) -> dict:
    """Every file under ``folder`` (hidden ones too) with its bytes, every link with its target: what must not change."""
    folder = Path(folder)
    out = {}
    for path in sorted(folder.rglob("*")):
        rel = str(path.relative_to(folder))
        out[rel] = ("link", os.readlink(path)) if path.is_symlink() else ("dir",) if path.is_dir() else path.read_bytes()
    return out


def one_error(err: str, *fragments) -> str:
    """The one line of a refusal: stderr's last line, the only error among the phases and warnings before it, naming each
    fragment; no traceback."""
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    errors = [line for line in lines if line.startswith(("gbr: error:", "gbr: internal error:"))]
    assert len(errors) == 1 and errors[0] == lines[-1] and errors[0].startswith("gbr: error: "), err
    for fragment in fragments:
        assert fragment in errors[0], (fragment, errors[0])
    return errors[0]


def no_scratch(folder) -> list:
    """Scratch left in ``folder`` (hidden names other than gbr's marker)."""
    return [p.name for p in Path(folder).iterdir() if p.name.startswith(".") and p.name != staging.MARKER]


@pytest.fixture
def users_files(tmp_path):
    """A folder of the user's (a project with an index.json, as a web project has) beside the outputs."""
    mine = tmp_path / "w"
    (mine / "src").mkdir(parents=True)
    (mine / "index.json").write_text("{}")
    (mine / "src" / "main.js").write_text("x")
    return mine


@pytest.fixture(scope="module")
def fig3(tmp_path_factory):
    """A simulation's output folder (gbr simulate fig3), to animate and to copy."""
    out = tmp_path_factory.mktemp("fig3") / "fig3"
    assert run_here(["simulate", "fig3", "--out", str(out), "--no-plot", "--quiet"]) == 0
    return out


@pytest.fixture(scope="module")
def fig2_tree(tmp_path_factory):
    """A reproduce tree of fig2 (``gbr reproduce --only fig2``, as a user runs it), written once; each test takes a copy."""
    tree = tmp_path_factory.mktemp("fig2-tree") / "results"
    assert gbr("reproduce", "--only", "fig2", "--out", tree, "--quiet")[0] == 0
    return tree


# --------------------------------------------------------------------------- 1. the user's files


def test_a_folder_holding_an_index_json_is_not_gbrs_and_is_kept(users_files):
    before = snapshot(users_files)
    code, _, err = gbr("solve", "fig7", "--out", users_files, "--no-plot")
    assert code == 2
    one_error(err, f"--out {users_files}", "gbr did not write this folder", "index.json, src/", "--force")
    assert snapshot(users_files) == before


def test_reproduce_into_a_folder_of_the_users_refuses_before_it_runs(tmp_path):
    project = tmp_path / "myproj"
    project.mkdir()
    (project / "README.md").write_text("my project")
    before = snapshot(project)
    code, out, err = gbr("reproduce", "--only", "fig3", "--out", project)
    assert code == 2 and "fig3 ..." not in out  # refused before the experiment ran
    one_error(err, "gbr did not write this folder", "README.md", "--force")
    assert snapshot(project) == before


def test_a_reproduce_tree_is_never_wiped_by_a_solve(tmp_path, fig2_tree):
    tree = shutil.copytree(fig2_tree, tmp_path / "results", symlinks=True)
    assert staging.owner(tree)["kind"] == "reproduce" and (tree / "index.json").is_file()
    before = snapshot(tree)
    for target in (tree, tree / "fig2"):
        code, _, err = gbr("solve", "fig7", "--out", target, "--no-plot")
        assert code == 2
        one_error(err, "reproduce tree", "--force")
    assert snapshot(tree) == before


def test_the_committed_results_are_a_reproduce_tree_that_reproduce_bench_and_sweeps_accept():
    results = ROOT / "results"
    assert staging.owner(results)["kind"] == "reproduce"
    for sweep in (results / "sweeps").glob("*/sweep.json"):
        assert staging.owner(sweep.parent)["kind"] == "sweep", sweep.parent
    for kind in ("reproduce", "bench"):
        assert staging.prepare(results, kind, kind) == results
    assert staging.prepare(results / "sweeps" / "fig18-seeds", "sweep", "sweep")
    with pytest.raises(staging.OutputError, match="a gbr reproduce tree .* not a run folder"):
        staging.prepare(results, "run", "solve")


def test_a_symlinked_out_is_followed_and_stays_a_link(tmp_path):
    target = tmp_path / "t"
    target.mkdir()
    (tmp_path / "link").symlink_to("t")
    code, _, err = gbr("solve", "fig7", "--out", tmp_path / "link", "--no-plot", "--quiet")
    assert code == 0, err
    assert (tmp_path / "link").is_symlink() and os.readlink(tmp_path / "link") == "t"
    assert (target / "summary.json").is_file() and staging.owner(target)["kind"] == "run"
    assert no_scratch(tmp_path) == []  # no scratch link left beside it


def test_a_symlink_to_nothing_is_refused(tmp_path):
    (tmp_path / "link").symlink_to("nowhere")
    code, _, err = gbr("solve", "fig7", "--out", tmp_path / "link", "--no-plot")
    assert code == 2
    one_error(err, "a symbolic link to", "which does not exist")
    assert os.readlink(tmp_path / "link") == "nowhere" and not (tmp_path / "nowhere").exists()


def test_another_kinds_folder_is_refused(tmp_path):
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "table.csv").write_text("key\n")
    staging.write_marker(sweep, "sweep", "sweep")
    before = snapshot(sweep)
    assert run_here(["solve", "fig7", "--out", str(sweep), "--no-plot"]) == 2
    assert snapshot(sweep) == before


def test_force_replaces_a_foreign_folder_but_never_the_working_folder(users_files, tmp_path, capsys):
    assert run_here(["solve", "fig7", "--out", str(users_files), "--no-plot", "--quiet", "--force"]) == 0
    assert not (users_files / "src").exists() and staging.owner(users_files)["kind"] == "run"  # asked for: replaced
    cwd = tmp_path / "here"
    cwd.mkdir()
    (cwd / "notes.txt").write_text("mine")
    code, _, err = gbr("solve", "fig7", "--out", ".", "--force", "--no-plot", cwd=cwd, env={"PYTHONPATH": str(ROOT)})
    assert code == 2
    one_error(err, "it holds the working folder")
    assert (cwd / "notes.txt").read_text() == "mine"


def test_animate_never_overwrites_a_file_of_the_users(fig3, tmp_path):
    precious = tmp_path / "precious.gif"
    precious.write_bytes(b"my animation")
    code, _, err = gbr("animate", fig3, "--out", precious, "--fps", "5", "--duration", "1")
    assert code == 2
    one_error(err, "the file exists, in a folder gbr did not write", "--force")
    assert precious.read_bytes() == b"my animation"


def test_animate_follows_a_symlinked_file(fig3, tmp_path):
    (tmp_path / "real.gif").write_bytes(b"old")
    staging.write_marker(tmp_path, "run", "solve")  # a folder of gbr's: its file may be written over
    (tmp_path / "link.gif").symlink_to("real.gif")
    assert run_here(["animate", str(fig3), "--out", str(tmp_path / "link.gif"), "--fps", "5", "--duration", "1", "--quiet"]) == 0
    assert (tmp_path / "link.gif").is_symlink() and (tmp_path / "real.gif").read_bytes()[:3] == b"GIF"


# --------------------------------------------------------------------------- 2. resources


def _no_work(what):
    def stub(*args, **kwargs):
        raise RuntimeError(f"{what} before the refusal")

    return stub


def _problem(tmp_path, text, name="p.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


FIG7 = '[agents]\ndrivers = [[-3.0, 0.0]]\nevaders = [[0.0, 0.0]]\n[objective]\ntarget = [-1.0, 1.0]\n'


@pytest.mark.parametrize("final_time", ["1e9", "1e5"])
def test_a_long_fixed_horizon_is_refused_before_the_warm_start_rolls_it_out(tmp_path, capsys, monkeypatch, final_time):
    import ocp.warmstart

    # 25 RK4 steps per time unit: 2.5e10 of them grew to 24 GB in 158 s; refused before the first is taken.
    monkeypatch.setattr(ocp.warmstart, "_rollout", _no_work("the warm start rolled out"))
    path = _problem(tmp_path, FIG7 + f"[horizon]\nfinal_time = {final_time}\n")
    assert run_here(["solve", str(path), "--out", str(tmp_path / "o"), "--no-plot"]) == 2
    one_error(capsys.readouterr().err, "RK4 steps", "more than the cap of 1,000,000", "give a shorter final time")
    assert not (tmp_path / "o").exists()


def _limited(megabytes):
    """A child's address space limited to ``megabytes`` (RLIMIT_AS, as ``ulimit -v``)."""
    def apply():
        resource.setrlimit(resource.RLIMIT_AS, (megabytes * 2**20, megabytes * 2**20))

    return apply


@pytest.mark.parametrize("args", [
    ["sweep", "fig7", "--vary", "model.friction=0:1e9:1e-9", "--dry-run"],
    ["sweep", "fig7", "--vary", "agents.evaders.seed=0:1000000000000", "--dry-run"],
])
def test_a_range_is_counted_before_it_is_expanded(args):
    # Under 1.5 GB of address space: a range listed before it is counted fails here at once, not after minutes.
    code, _, err = gbr(*args, preexec=_limited(1500), timeout=120)
    assert code == 2
    one_error(err, "values, more than the 100,000 a sweep may have", "coarser step")


def test_a_sweep_files_axis_is_counted_before_it_is_expanded(tmp_path):
    path = _problem(tmp_path, 'base = "fig7"\n[axes]\n"model.friction" = { linspace = [0.5, 2.0, 1000000000000] }\n', "s.toml")
    code, _, err = gbr("sweep", path, "--dry-run", preexec=_limited(1500), timeout=120)
    assert code == 2
    one_error(err, "linspace", "more than the 100,000")


def _machine(monkeypatch, free_gb=22.0, allocation_gb=25.3):
    """The memory guard on a stated machine (24 GB, no swap, no limits), whatever this one is."""
    from ocp import resources

    rooms = [(0.9 * free_gb * 1e9, f"90 % of the {free_gb:g} GB this machine has free", "resident"),
             (allocation_gb * 1e9, f"the {allocation_gb:g} GB of memory and swap the kernel grants one allocation", "allocation")]
    monkeypatch.setattr(resources, "memory_room", lambda limit_gb=None: rooms if limit_gb is None else
                        [(limit_gb * 1e9, f"the limit of {limit_gb:g} GB", "resident"), *rooms[1:]])


def test_intervals_of_100000_are_refused_before_the_build(tmp_path, capsys, monkeypatch):
    import ocp.entry

    _machine(monkeypatch)
    monkeypatch.setattr(ocp.entry, "_solve", _no_work("the build started"))  # IPOPT's Insufficient_Memory after 136 s
    assert run_here(["solve", "fig7", "--intervals", "100000", "--out", str(tmp_path / "o"), "--no-plot"]) == 2
    one_error(capsys.readouterr().err, "K = 100000", "reserves about", "the kernel grants one allocation")


def test_the_scale_studys_largest_herds_still_pass_the_guard(monkeypatch):
    from ocp import resources
    from problems.app.benchmark import scale_spec
    from problems.tomlfile import from_dict

    _machine(monkeypatch)
    for n, method in ((256, "single-shooting"), (64, "collocation")):  # 4 x 256 reduced space; 4 x 64 collocation took 7.0 GB
        spec = from_dict(scale_spec(n, method))
        resources.check_resources(spec.problem(), spec.method(), None, warm_start=spec.warm_start())


def test_under_ulimit_v_a_solve_is_refused_not_spun(tmp_path):
    # casadi's BLAS: the shim would build first; under 400 MB IPOPT's first allocation fails, and it retried forever.
    code, _, err = gbr("--blas", "casadi", "solve", "fig7", "--no-plot", "--out", tmp_path / "o", preexec=_limited(400), timeout=120)
    assert code == 2
    one_error(err, "ulimit -v", "raise the address-space limit")


def test_the_cgroups_limit_is_read_and_applied(monkeypatch, tmp_path):
    from ocp import resources
    from problems import catalog

    files = {"/proc/self/cgroup": "0::/job\n", "/sys/fs/cgroup/job/memory.max": "1000000000\n", "/sys/fs/cgroup/job/memory.current": "950000000\n",
             "/sys/fs/cgroup/memory.max": "max\n"}
    real_open = open

    def fake_open(path, *args, **kwargs):
        if str(path) in files:
            return contextlib.nullcontext(type("F", (), {"read": lambda self: files[str(path)]})())
        return real_open(path, *args, **kwargs)

    monkeypatch.setattr(resources, "open", fake_open, raising=False)
    assert resources.cgroup_room() == (1e9, 5e7)
    spec = catalog.get("fig7")
    with pytest.raises(resources.ResourceError, match="cgroup limit of 1.00 GB"):
        resources.check_resources(spec.problem(), spec.method(), None, warm_start=spec.warm_start())


def test_a_simulation_of_too_many_rows_is_refused(tmp_path, capsys, monkeypatch):
    from problems.app import runner

    _machine(monkeypatch, free_gb=1.0)
    monkeypatch.setattr(runner, "run_simulate", _no_work("the simulation started"))
    assert run_here(["simulate", "fig19", "--samples", "1000000", "--out", str(tmp_path / "o"), "--no-plot"]) == 2
    one_error(capsys.readouterr().err, "1,000,000 rows", "give fewer rows (--samples)")


def test_a_sweep_whose_points_do_not_fit_is_refused(monkeypatch, capsys):
    _machine(monkeypatch, free_gb=0.05)
    assert run_here(["sweep", "fig7", "--vary", "model.friction=0:1:0.0001", "--dry-run"]) == 2
    one_error(capsys.readouterr().err, "to hold its 10,000 points", "give fewer values")


# --------------------------------------------------------------------------- 3. operating-system errors


@contextlib.contextmanager
def _tmpfs(mount: Path, options: str):
    """A small file system (tmpfs) mounted at ``mount`` for the block.  Root only (mount); the test is skipped otherwise."""
    mount.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(mount)], capture_output=True).returncode != 0:
        pytest.skip("mounting a tmpfs needs root")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], capture_output=True)


@pytest.fixture
def small_disk(tmp_path):
    """A 2 MB file system, to fill: a run's files do not fit."""
    with _tmpfs(tmp_path / "full", "size=2m") as mount:
        yield mount


def _fill(mount, leave=8192):
    """Fill the file system but ``leave`` bytes."""
    st = os.statvfs(mount)
    with open(mount / "filler", "wb") as fh:
        fh.write(b"\0" * max(0, st.f_bavail * st.f_frsize - leave))


def test_a_full_disk_is_one_line_and_the_previous_results_stay(small_disk):
    previous = small_disk / "fig7"
    assert gbr("solve", "fig7", "--out", previous, "--no-plot", "--quiet", "--intervals", "10")[0] == 0
    before = snapshot(previous)
    _fill(small_disk)
    code, _, err = gbr("solve", "fig7", "--out", previous, "--intervals", "40")
    assert code == 2
    one_error(err, f"--out {previous}: no space left on the device", "free some space", "the previous results are as they were")
    assert snapshot(previous) == before and sorted(p.name for p in small_disk.iterdir()) == ["fig7", "filler"]


def test_a_full_disk_under_animate_leaves_no_scratch(small_disk, fig3):
    _fill(small_disk)
    code, _, err = gbr("animate", fig3, "--out", small_disk / "a.gif", "--fps", "10", "--duration", "2")
    assert code == 2
    one_error(err, "no space left on the device")
    assert sorted(p.name for p in small_disk.iterdir()) == ["filler"]


def test_a_full_disk_under_sweep_is_one_line(small_disk):
    pytest.importorskip("distributed")
    _fill(small_disk, leave=0)
    code, _, err = gbr("sweep", "fig3", "--vary", "schedule.t_off=5,6", "--command", "simulate", "--out", small_disk / "sw")
    assert code == 2
    one_error(err, "no space left on the device")


def test_a_full_standard_output_is_one_line():
    with open("/dev/full", "w") as full:
        code, _, err = gbr("show", "fig7", stdout=full)
    assert code == 2
    one_error(err, "standard output: no space left on the device")


def test_a_read_only_file_system_is_one_line(tmp_path):
    with _tmpfs(tmp_path / "ro", "size=1m,ro") as mount:
        code, _, err = gbr("solve", "fig7", "--out", mount / "x", "--no-plot")
        assert code == 2
        one_error(err, f"--out {mount / 'x'}", "read-only")


def test_a_name_too_long_is_refused_and_a_long_one_works(tmp_path, capsys):
    assert run_here(["solve", "fig7", "--out", str(tmp_path / ("a" * 300)), "--no-plot"]) == 2
    one_error(capsys.readouterr().err, "is 300 bytes, longer than the 255 this file system allows", "give a shorter name")
    long = tmp_path / ("b" * 250)  # fits; its scratch names are shortened to fit too
    assert run_here(["solve", "fig7", "--out", str(long), "--no-plot", "--quiet", "--intervals", "10"]) == 0
    assert (long / "summary.json").is_file() and no_scratch(tmp_path) == []


@pytest.mark.parametrize("args", [["bench", "--only", "fig7"], ["reproduce", "--only", "fig3"],
                                  ["sweep", "fig3", "--vary", "schedule.t_off=5,6", "--command", "simulate"]])
def test_out_naming_a_file_is_refused_before_any_work(tmp_path, capsys, monkeypatch, args):
    from problems.app import benchmark, reproduce, sweep

    for module, name in ((benchmark, "bench_guidance"), (reproduce, "_run_one"), (sweep, "run_sweep")):
        monkeypatch.setattr(module, name, _no_work(f"{name} ran"))
    path = tmp_path / "a-file"
    path.write_text("mine")
    assert run_here([*args, "--out", str(path)]) == 2
    one_error(capsys.readouterr().err, f"--out {path}: it is a file, not a folder")
    assert path.read_text() == "mine"


def test_a_closed_standard_output_is_no_traceback(tmp_path):
    def close_stdout():
        os.close(1)

    code, _, err = gbr("solve", "fig7", "--out", tmp_path / "o", "--no-plot", preexec=close_stdout)
    assert code == 0 and "Traceback" not in err and (tmp_path / "o" / "summary.json").is_file(), err
    code, _, err = gbr("list", preexec=close_stdout)
    assert code == 2
    one_error(err, "standard output is closed")


# --------------------------------------------------------------------------- 4. signals and leftovers


def test_the_scratch_of_dead_runs_is_removed_by_the_next(tmp_path):
    out = tmp_path / "o"
    dead = tmp_path / f".o.staging-{2**22 + 1}-abc"  # above Linux's largest pid: no process has it
    live = tmp_path / f".o.staging-{os.getpid()}-abc"
    for folder in (dead, live):
        folder.mkdir()
        (folder / "trajectory.csv").write_text("half")
    assert run_here(["solve", "fig7", "--out", str(out), "--no-plot", "--quiet", "--intervals", "10"]) == 0
    assert not dead.exists() and live.is_dir()


@pytest.mark.parametrize("command", [["list"], ["show", "fig7"], ["solve", "fig7"], ["simulate", "fig3"], ["compare", "fig8"],
                                     ["mpc", "fig7"], ["analyze"], ["sweep", "--list"], ["animate", "x"], ["bench"], ["reproduce"]])
def test_ctrl_c_during_the_imports_is_one_line_for_every_command(command, tmp_path):
    code, out, err = gbr(*command, cwd=tmp_path, env={"GBR_TEST_INTERRUPT": "imports", "PYTHONPATH": str(ROOT)})
    assert code == 130 and err == "gbr: interrupted during imports; nothing was written\n" and out == ""
    assert list(tmp_path.iterdir()) == []


def test_animate_under_sigterm_exits_130_and_leaves_no_scratch(fig3, tmp_path):
    result = shutil.copytree(fig3, tmp_path / "result")
    before = snapshot(result)
    code, _, err = gbr("animate", result, "--fps", "5", "--duration", "2", env={"GBR_TEST_INTERRUPT": "frames:SIGTERM"})
    assert code == 130 and err == "gbr: interrupted during frames; nothing was written (the previous results are as they were)\n"
    assert snapshot(result) == before


def _sweep_stub(tmp_path):
    """A stand-in for a point's gbr (tests/test_sweep.py's kind): a summary and exit 0, at once."""
    script = tmp_path / "stub-gbr"
    script.write_text(f"#!{sys.executable}\nimport json, os, sys\nout = sys.argv[sys.argv.index('--out') + 1]\nos.makedirs(out)\n"
                      "json.dump({'name': 'p', 'success': True, 'status': 'simulated', 'final_time': 1.0}, open(os.path.join(out, 'summary.json'), 'w'))\n")
    script.chmod(0o755)
    return str(script)


def test_an_interrupted_sweep_names_the_points_it_kept_and_leaves_no_scratch(tmp_path, capsys, monkeypatch):
    import tempfile

    from problems.app import sweep as sw
    from problems.app import sweep_dask

    scratch_dir = tmp_path / "tmp"
    scratch_dir.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch_dir))
    monkeypatch.setattr(sw, "DaskExecutor", lambda *args, **kwargs: sweep_dask.InProcessExecutor())
    monkeypatch.setenv("GBR_TEST_INTERRUPT", "point stored#2:SIGTERM")
    out = tmp_path / "sw"
    code = run_here(["sweep", "fig3", "--vary", "schedule.t_off=5,6,7,8", "--command", "simulate", "--out", str(out), "--quiet",
                     "--no-plot", "--python", _sweep_stub(tmp_path)])
    err = capsys.readouterr().err
    assert code == 130
    assert err.startswith("gbr: interrupted while the points ran; kept the 2 of 4 points that had finished (2 of them in this run: "
                          "schedule.t_off = 5; schedule.t_off = 6), in ") and err.endswith("; the other 2 are pending (a re-run resumes them)\n")
    import csv

    with open(out / "table.csv", newline="") as fh:
        assert [r["status"] for r in csv.DictReader(fh)] == ["done", "done", "pending", "pending"]  # what was said was written
    assert list(scratch_dir.iterdir()) == [] and no_scratch(out / "points") == []


def test_an_interrupted_sweep_on_a_real_cluster_leaves_no_point_folders(tmp_path):
    pytest.importorskip("distributed")
    scratch_dir = tmp_path / "tmp"
    scratch_dir.mkdir()
    code, _, err = gbr("sweep", "fig3", "--vary", "schedule.t_off=5,6,7", "--command", "simulate", "--out", tmp_path / "sw", "--quiet",
                       "--no-plot", "--workers", "1", "--python", _sweep_stub(tmp_path),
                       env={"TMPDIR": str(scratch_dir), "GBR_TEST_INTERRUPT": "point stored#1:SIGTERM"})
    assert code == 130 and "kept the 1 of 3 points" in err and "Traceback" not in err, err
    assert [p.name for p in scratch_dir.iterdir() if p.name.startswith("gbr-")] == []  # no gbr-sweep-*, no gbr-point-*


def test_an_interrupted_first_blas_build_leaves_no_part_and_no_source(tmp_path):
    cache, temp = tmp_path / "cache", tmp_path / "tmp"
    temp.mkdir()
    code, _, err = gbr("solve", "fig7", "--out", tmp_path / "o", "--no-plot",
                       env={"XDG_CACHE_HOME": str(cache), "TMPDIR": str(temp), "GBR_TEST_INTERRUPT": "building the BLAS shim"})
    assert code == 130 and err.strip().splitlines()[-1].startswith("gbr: interrupted during building the BLAS shim; nothing was written")
    assert [p.name for p in (cache / "gbr").iterdir()] == [] and list(temp.iterdir()) == []


def test_with_the_home_folder_unwritable_the_shim_is_built_once_into_one_folder(tmp_path):
    temp = tmp_path / "tmp"
    temp.mkdir()
    code = "from ocp import blas; s = blas.activate(); print(s['active'], s.get('library'))"
    env = {**os.environ, "XDG_CACHE_HOME": "/proc/gbr-cache", "TMPDIR": str(temp), "PYTHONPATH": str(ROOT)}
    runs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300) for _ in range(2)]
    libraries = [r.stdout.split()[-1] for r in runs]
    assert all(r.stdout.startswith("True") for r in runs), [r.stdout + r.stderr for r in runs]
    assert libraries[0] == libraries[1] and Path(libraries[0]).parent == temp / f"gbr-{os.getuid()}-blas"
    assert [p.name for p in temp.iterdir()] == [f"gbr-{os.getuid()}-blas"] and len(list((temp / f"gbr-{os.getuid()}-blas").iterdir())) == 1


# --------------------------------------------------------------------------- 5. messages that say what happened


def test_an_interrupted_reproduce_names_what_it_replaced_and_what_it_left(tmp_path, fig2_tree):
    tree = shutil.copytree(fig2_tree, tmp_path / "results", symlinks=True)
    readme, index = (tree / "README.md").read_bytes(), (tree / "index.json").read_bytes()
    code, _, err = gbr("reproduce", "--only", "fig2,fig3,fig7", "--out", tree, "--quiet", env={"GBR_TEST_INTERRUPT": "fig7:SIGTERM"})
    assert code == 130
    assert err == ("gbr: interrupted during fig7; replaced fig2/, fig3/ (finished before the interrupt); the other experiments' folders, "
                   "README.md and index.json are as they were\n")
    assert (tree / "fig3" / "summary.json").is_file() and not (tree / "fig7").exists()
    assert (tree / "README.md").read_bytes() == readme and (tree / "index.json").read_bytes() == index
    assert no_scratch(tree) == []


# --------------------------------------------------------------------------- 6. every flag and environment value checked


MA27 = FIG7 + '[solver]\noptions = { linear_solver = "ma27" }\n'


@pytest.mark.parametrize("args, env, fragments", [
    (["solve", "{ma27}"], {}, ["linear_solver = 'ma27'", "IPOPT cannot use it here", "leave linear_solver out"]),
    (["sweep", "fig3", "--vary", "schedule.t_off=5,6", "--command", "simulate", "--python", "/nonexistent"], {},
     ["--python /nonexistent: no such program"]),
    (["analyze", "--nu", "0"], {}, ["argument --nu: 0: a friction must be > 0"]),
    (["analyze", "--kappa-c", "inf"], {}, ["argument --kappa-c: inf is not a finite number"]),
    (["analyze", "--kappa-c", "nan"], {}, ["argument --kappa-c: nan is not a finite number"]),
    (["analyze", "{fig7file}", "--nu", "3"], {}, ["--nu does not apply with a problem file"]),
    (["sweep", "fig7", "--vary", "model.friction=1,2", "--vary", "model.friction=3", "--dry-run"], {}, ["given twice"]),
    (["sweep", "fig7", "--vary", "model.friction=1,2", "--set", "model.friction=3", "--dry-run"], {}, ["both in --set and in --vary"]),
    (["solve", "fig7"], {"GBR_BLAS": "mkl"}, ["GBR_BLAS='mkl' is not a BLAS gbr knows", "numpy or casadi"]),
    (["solve", "fig7"], {"GBR_BLAS": "casadi "}, ["GBR_BLAS='casadi '"]),
    (["solve", "fig7"], {"GBR_BLAS": "0"}, ["GBR_BLAS='0'"]),
    (["solve", "fig7", "--method", "multiple-shooting", "--scheme", "legendre"], {}, ["--scheme does not apply to multiple-shooting"]),
    (["solve", "fig7", "--substeps", "3"], {}, ["--substeps does not apply to collocation"]),
    (["solve", "fig3", "--intervals", "50"], {}, ["--intervals does not apply: fig3 is a simulation"]),
    (["solve", "fig7", "--samples", "50"], {}, ["--samples does not apply"]),
    (["solve", "fig7", "--memory-limit", "-1"], {}, ["a memory limit in GB must be > 0"]),
    (["sweep", "fig3", "--vary", "schedule.t_off=5,6", "--workers", "0"], {}, ["a number of worker processes must be >= 1"]),
    (["sweep", "fig3", "--vary", "schedule.t_off=5,6", "--scheduler", "tcp://127.0.0.1:9", "--workers", "2"], {},
     ["--workers does not apply with --scheduler"]),
    (["sweep", "fig3", "--vary", "schedule.t_off=5,6", "--command", "simulate", "--scheduler", "tcp://127.0.0.1:9"], {},
     ["--scheduler tcp://127.0.0.1:9: cannot connect", "drop --scheduler for a LocalCluster"]),
    (["sweep", "fig3", "--vary", "schedule.t_off=5,6", "--memory-limit", "lots"], {}, ["--memory-limit 'lots': expected a size"]),
    (["sweep", "fig3", "--vary", "schedule.t_off=5,6", "--memory-limit", "1kB"], {}, ["a point's process needs"]),
    (["compare", "fig12-mpc", "--feedback"], {}, ["--feedback does not apply to fig12-mpc"]),
    (["compare", "fig16a-mpc", "--delta-time", "0.1"], {}, ["--delta-time does not apply to fig16a-mpc"]),
    (["mpc", "fig7", "--step", "0"], {}, ["argument --step: 0: a step in seconds must be > 0"]),
    (["bench", "--sizes", "4"], {}, ["--sizes does not apply to gbr bench's timings"]),
    (["bench", "--scale", "--all"], {}, ["--all does not apply to gbr bench --scale"]),
    (["bench", "--repeats", "0"], {}, ["a number of runs must be >= 1"]),
    (["bench", "--wall-limit", "inf"], {}, ["not a finite number"]),
    (["reproduce", "--only", ""], {}, ["--only: unknown experiment(s) ''"]),
    (["solve", "fig7", "--intervals", "many"], {}, ["argument --intervals: invalid int value: 'many'"]),
])
def test_a_value_that_cannot_apply_is_refused_in_one_line(tmp_path, capsys, monkeypatch, args, env, fragments):
    from problems.app import benchmark, compare, mpc, reproduce, runner, sweep

    if any(a.startswith(("--python", "--workers", "--scheduler", "--memory-limit")) for a in args) and args[0] == "sweep":
        distributed = pytest.importorskip("distributed")
        if "--scheduler" in args and "--workers" not in args:
            # Nothing listens at the address: the real connection is refused however long gbr's 10 s timeout waits, so it
            # waits 1 s here (the message, not the timeout's length, is what this case checks).
            real_client = distributed.Client
            monkeypatch.setattr(distributed, "Client", lambda address, **kwargs: real_client(address, **{**kwargs, "timeout": "1s"}))
    # Refused before any work: a run, a bench or a sweep that starts is this test's failure, at once.
    for module, name in ((runner, "run_solve"), (runner, "run_simulate"), (runner, "run_fit"), (mpc, "run_mpc_spec"), (compare, "compare"),
                         (reproduce, "reproduce"), (benchmark, "bench_guidance"), (benchmark, "run_scale"), (sweep, "run_sweep")):
        monkeypatch.setattr(module, name, _no_work(f"{name} ran"))
    files = {"{ma27}": str(_problem(tmp_path, MA27, "ma27.toml")), "{fig7file}": str(_problem(tmp_path, FIG7, "fig7.toml"))}
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    out = tmp_path / "o"
    assert run_here([files.get(a, a) for a in args] + (["--out", str(out)] if args[0] != "analyze" else [])) == 2
    one_error(capsys.readouterr().err, *fragments)
    assert not out.exists()  # refused before anything was written


# --------------------------------------------------------------------------- the fuzz over every command's flags


class _Reached(BaseException):
    """The work of a command began: its input was accepted.  A BaseException, so that no handler of gbr's takes it for a bug."""


def _reached(*args, **kwargs):
    raise _Reached


def _parsers():
    """Each command's parser, from gbr's own (so that a flag added to gbr is fuzzed with the others)."""
    import argparse

    from problems.app.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return {name: p for name, p in sub.choices.items()}


# Flags the fuzz leaves out: --out (it draws the destination itself), --force (which deletes, as asked), --help, --debug.
_LEFT_OUT = {"--out", "--force", "-h", "--help", "--debug"}


def _flags(parser):
    return [a for a in parser._actions if a.option_strings and not set(a.option_strings) & _LEFT_OUT]


@pytest.fixture(scope="module")
def fuzz_world(tmp_path_factory, fig3):
    """The places a fuzzed run may be pointed at: the user's files, a previous run's folder, a file, and a result to animate."""
    root = tmp_path_factory.mktemp("fuzz")
    mine = root / "mine"
    (mine / "src").mkdir(parents=True)
    (mine / "index.json").write_text("{}")
    (mine / "src" / "main.js").write_text("x")
    (root / "notes.txt").write_text("mine")
    previous = root / "previous"
    assert run_here(["solve", "fig7", "--out", str(previous), "--no-plot", "--quiet", "--intervals", "10"]) == 0
    junk = root / "junk.toml"
    junk.write_text("[agents\nthis is = not toml")
    return {"root": root, "mine": mine, "previous": previous, "junk": junk, "fig3": fig3}


def test_fuzz_every_flag_of_every_command(fuzz_world, monkeypatch, capsys):
    """Draws a command, its positional argument (good, bad, a junk file), up to four of its flags with values of every kind
    (choices and not, integers from -5 to 10**13, floats with 0, -0, inf, nan, 1e308, text with commas, colons, equals,
    spaces, unicode) and a destination (new, the previous run's folder, the user's folder, a file); runs it in this process
    with the work itself stubbed (a solve, a simulation, a sweep's points, a bench, frames: reaching one means the input
    was accepted).  Each run: exit 0, 2, 3, 4 or 130, never 1; a refusal is one line; no traceback; the user's files and
    the previous results byte-identical.  400 examples, derandomized: the same draws every run."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    import problems.app.cli as cli
    from problems import sweepfile
    from problems.app import animate, benchmark, compare, mpc, reproduce, runner, sweep, sweep_benchmark, tuning_study

    for module, name in ((runner, "run_solve"), (runner, "run_simulate"), (runner, "run_fit"), (mpc, "run_mpc_spec"),
                         (compare, "compare"), (reproduce, "_run_one"), (reproduce, "_kernels_figure"), (benchmark, "bench_guidance"),
                         (benchmark, "bench_stabilization"), (benchmark, "run_scale"), (tuning_study, "run_tuning"),
                         (sweep, "run_sweep"), (sweep_benchmark, "benchmark_sweep"), (animate, "_Frames")):
        monkeypatch.setattr(module, name, _reached)
    monkeypatch.setattr(cli, "activate_blas", lambda args: None)  # the BLAS shim is ocp.blas's test's, not this one's
    monkeypatch.setattr(runner, "check_linear_solver", lambda options: None)  # a child process each: tested on its own above
    try:
        import distributed

        def no_scheduler(*args, **kwargs):
            raise OSError("no scheduler in the fuzz")

        monkeypatch.setattr(distributed, "Client", no_scheduler)  # a drawn --scheduler is refused at once, not after a timeout
    except ImportError:
        pass
    monkeypatch.setattr(sweepfile, "MAX_POINTS", 60)  # a drawn range is refused or listed at once
    monkeypatch.chdir(fuzz_world["root"])  # the commands' default folders (out/..., results) are made here, not in the repository
    parsers = _parsers()
    world = fuzz_world
    protected = {key: snapshot(world[key]) for key in ("mine", "previous")}
    notes = (world["root"] / "notes.txt").read_bytes()

    numbers = st.one_of(st.integers(-5, 10**13).map(str), st.sampled_from(["0", "-0", "0.0", "-1", "1e308", "1e-308", "inf", "-inf", "nan",
                                                                          "1.5", "2", "100000", "1e9"]),
                        st.floats(allow_nan=True, allow_infinity=True).map(repr))
    texts = st.one_of(st.text(alphabet=st.characters(blacklist_categories=("Cs",), blacklist_characters="\0"), max_size=12),
                      st.sampled_from(["", " ", "fig7", "collocation", "model.friction=1,2", "model.friction=0:1e9:1e-9",
                                       "schedule.t_off=5:7:0.5", "solver.max_iter=0", "a=b=c", "x", "4GB", "0B", "tcp://", "1,2,3",
                                       "fig3,fig7", "4,8", "single-shooting", "numpy"]))

    def value_for(action):
        if action.nargs == 0:
            return st.just([])
        if action.choices:
            return st.one_of(st.sampled_from(list(action.choices)), texts).map(lambda v: [v])
        return st.one_of(numbers, texts).map(lambda v: [v])

    positionals = {
        "show": st.sampled_from(["fig7", "fig3", "fig8", "nope", str(world["junk"]), str(world["root"])]),
        "solve": st.sampled_from(["fig7", "fig3", "fig12", "fig8", "nope", str(world["junk"])]),
        "simulate": st.sampled_from(["fig3", "fig19", "fig7", "nope", str(world["junk"])]),
        "mpc": st.sampled_from(["fig7", "fig3", "nope"]),
        "compare": st.sampled_from(["fig8", "fig12-mpc", "fig7", "nope"]),
        "analyze": st.sampled_from(["", str(world["junk"])]),
        "sweep": st.sampled_from(["fig7", "fig3", "fig18-seeds", "nope", str(world["junk"])]),
        "animate": st.sampled_from([str(world["fig3"]), str(world["mine"]), str(world["root"] / "nowhere")]),
    }
    destinations = st.sampled_from(["new", "previous", "mine", "notes.txt", None])

    @st.composite
    def command_lines(draw):
        name = draw(st.sampled_from(sorted(parsers)))
        argv = draw(st.sampled_from([[]] * 6 + [["--blas", "casadi"], ["--blas", "numpy"], ["--blas", "mkl"]])) + [name]
        if name in positionals:
            p = draw(positionals[name])
            if p:
                argv.append(p)
        for action in draw(st.lists(st.sampled_from(_flags(parsers[name])), max_size=4, unique_by=id)) if _flags(parsers[name]) else []:
            argv += [action.option_strings[-1], *draw(value_for(action))]
        where = draw(destinations)
        if where is not None and any("--out" in a.option_strings for a in parsers[name]._actions):
            target = world["root"] / where if where == "notes.txt" else world.get(where, world["root"] / f"new-{draw(st.integers(0, 10**6))}")
            argv += ["--out", str(target)]
        return argv

    @settings(max_examples=400, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
    @given(command_lines())
    def run(argv):
        capsys.readouterr()
        try:
            code = run_here(argv)
        except _Reached:
            code = "reached"
        out, err = capsys.readouterr()
        assert "Traceback" not in out + err, (argv, err)
        assert code in ("reached", 0, 2, 3, 4, 130), (argv, code, err)
        if code == 2:
            one_error(err)
        for key, before in protected.items():
            assert snapshot(world[key]) == before, (argv, key)
        assert (world["root"] / "notes.txt").read_bytes() == notes, argv

    run()
