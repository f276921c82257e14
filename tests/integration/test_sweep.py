"""Sweeps end to end: CLI refusals, recorded errors, resume after SIGKILL, Dask = local."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path

import pyarrow.dataset as pads
import pytest
from click.testing import CliRunner

from tubefly.experiments import sweeps as sw
from tubefly.experiments.sweeps.commands import sweep, sweep_report
from tubefly.sim import loop
from tubefly.sim.loop import ExitStatus

pytestmark = pytest.mark.integration

SMOKE = Path(__file__).parents[2] / "sweeps" / "smoke.toml"
BIN = Path(sys.executable).parent
# Fields measured in wall-clock time, and the process that flew: they differ between runs.
RUN_FIELDS = {"wall_time_s", "realtime_factor", "plan_ms_median", "plan_ms_p99", "flown_by"}


def write_spec(tmp_path: Path, text: str, name: str = "spec.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def rows_by_key(out: Path) -> dict[str, dict]:
    table = pads.dataset(out / "flights", format="parquet").to_table()
    rows = table.to_pylist()
    keys = [r["key"] for r in rows]
    assert len(keys) == len(set(keys)), "a flight appears twice"
    return {r["key"]: r for r in rows}


def manifest_keys(out: Path) -> set[str]:
    return {t["key"] for t in json.loads((out / "sweep.json").read_text())["tasks"]}


def sweep_cmd(*args: str) -> list[str]:
    code = "from tubefly.experiments.sweeps.commands import standalone; standalone()"
    return [sys.executable, "-c", code, "sweep", *args]


# ---------------------------------------------------------------- refusals


@pytest.mark.parametrize(
    ("axes", "named"),
    [
        ("gust_speed = [1.0]", "sweep.axes.gust_speed: unknown axis"),
        ("seeds = { start = 0, count = 0 }", "sweep.axes.seeds: empty range"),
        ("controller = []", "sweep.axes.controller: empty range"),
        ("controller = ['casc', 'pidd']", "scenario.controller.kind"),
    ],
)
def test_cli_refuses_a_bad_spec_in_one_line(tmp_path: Path, axes: str, named: str) -> None:
    spec = write_spec(tmp_path, f"base = 'hover'\n[axes]\n{axes}\n")
    res = CliRunner().invoke(sweep, [str(spec), "--out", str(tmp_path / "out")])
    assert res.exit_code == 2
    assert named in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert res.stderr.startswith("error: ")
    assert not (tmp_path / "out").exists()  # refused before anything ran


def test_cli_refuses_bad_options_and_missing_dirs(tmp_path: Path) -> None:
    res = CliRunner().invoke(sweep, [str(SMOKE), "--out", str(tmp_path), "--workers", "0"])
    assert res.exit_code == 2 and "--workers: must be >= 1" in res.stderr
    res = CliRunner().invoke(sweep_report, [str(tmp_path / "nothing")])
    assert res.exit_code == 2 and len(res.stderr.strip().splitlines()) == 1


# ---------------------------------------------------------------- a flight that raises


class FakeResult:
    def __init__(self, seed: int) -> None:
        self.status = ExitStatus.COMPLETED
        self.summary = {"status": "COMPLETED", "seed": seed, "sim_time_s": 1.0 + seed}


def test_a_flight_that_raises_is_recorded_and_the_sweep_goes_on(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def fake_fly(scenario, **_):
        if scenario.seed == 1 and scenario.controller.kind.value == "pid":
            raise RuntimeError("the rotor fell off")
        return FakeResult(scenario.seed)

    monkeypatch.setattr(loop, "fly", fake_fly)
    spec = sw.load_spec(SMOKE)
    out = tmp_path / "out"
    with ThreadPoolExecutor(max_workers=1) as pool:
        outcome = sw.run_sweep(spec, out, executor=pool, progress=False)
    assert (outcome.total, outcome.flown, outcome.errors) == (4, 4, 1)
    rows = rows_by_key(out)
    assert set(rows) == manifest_keys(out)
    failed = [r for r in rows.values() if r["error"] is not None]
    assert len(failed) == 1
    (bad,) = failed
    assert bad["error"] == "RuntimeError: the rotor fell off"
    assert "fake_fly" in bad["traceback"] and bad["status"] is None
    assert (bad["controller"], bad["seed"]) == ("pid", 1)
    assert sorted(r["sim_time_s"] for r in rows.values() if r["error"] is None) == [1, 1, 2]

    # A rerun skips every recorded flight, the failed one included ...
    with ThreadPoolExecutor(max_workers=1) as pool:
        again = sw.run_sweep(spec, out, executor=pool, progress=False)
    assert (again.skipped, again.flown) == (4, 0)
    # ... unless asked to retry the failed ones, which replaces their rows.
    monkeypatch.setattr(loop, "fly", lambda sc, **_: FakeResult(sc.seed))
    with ThreadPoolExecutor(max_workers=1) as pool:
        retry = sw.run_sweep(spec, out, executor=pool, progress=False, retry_failed=True)
    assert (retry.skipped, retry.flown, retry.errors) == (3, 1, 0)
    rows = rows_by_key(out)
    assert len(rows) == 4 and all(r["error"] is None for r in rows.values())


# ---------------------------------------------------------------- SIGKILL and resume

KILL_SPEC = """
name = "kill_me"
base = "hover"
[overrides.mission]
hold_s = 6.0
[axes]
controller = ["casc", "pid"]
seeds = { start = 0, count = 6 }
"""


def test_a_sweep_killed_mid_way_resumes_without_losing_or_repeating(tmp_path: Path) -> None:
    spec = write_spec(tmp_path, KILL_SPEC)
    out = tmp_path / "out"
    folder = out / "flights"
    cmd = sweep_cmd(str(spec), "--out", str(out), "--workers", "1", "--quiet")
    log = tmp_path / "first_run.log"
    with log.open("w") as fh:
        proc = subprocess.Popen(cmd, start_new_session=True, stdout=fh, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 90.0
        while time.monotonic() < deadline and proc.poll() is None:
            if len(list(folder.glob("part-*.parquet"))) >= 2:
                break
            time.sleep(0.02)
        assert proc.poll() is None, f"the sweep ended before it was killed: {log.read_text()}"
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    before = {p.name: p.stat().st_mtime_ns for p in folder.glob("part-*.parquet")}
    assert 2 <= len(before) < 12
    # Every file that is visible is complete.
    assert len(rows_by_key(out)) == len(before)

    res = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert res.returncode == 0, res.stderr
    assert f"{len(before)} already done, {12 - len(before)} flown" in res.stdout
    rows = rows_by_key(out)
    assert set(rows) == manifest_keys(out) and len(rows) == 12
    assert all(r["error"] is None and r["status"] == "COMPLETED" for r in rows.values())
    # The flights done before the kill were kept, not flown again.
    assert {n: (folder / n).stat().st_mtime_ns for n in before} == before
    assert not [p for p in folder.iterdir() if not p.name.startswith("part-")]


# ---------------------------------------------------------------- Dask = local pool


def _dask(*args: str) -> list[str]:
    exe = BIN / "dask"
    if exe.exists():
        return [str(exe), *args]
    module = {
        "scheduler": "distributed.cli.dask_scheduler",
        "worker": "distributed.cli.dask_worker",
    }
    return [sys.executable, "-m", module[args[0]], *args[1:]]


@contextmanager
def dask_cluster(tmp_path: Path, n_workers: int = 2) -> Iterator[tuple[str, list]]:
    """A Dask scheduler and one-thread workers on 127.0.0.1, as subprocesses.

    Yields the scheduler's address and the processes (the scheduler first).
    """
    distributed = pytest.importorskip("distributed")
    scheduler_file = tmp_path / "scheduler.json"
    log = (tmp_path / "dask.log").open("w")
    procs: list[subprocess.Popen] = []

    def start(*args: str) -> None:
        procs.append(
            subprocess.Popen(
                _dask(*args),
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
                cwd=tmp_path,
            )
        )

    try:
        start(
            "scheduler",
            "--host",
            "127.0.0.1",
            "--port",
            "0",
            "--no-dashboard",
            "--scheduler-file",
            str(scheduler_file),
        )
        deadline = time.monotonic() + 60.0
        while not scheduler_file.exists() and time.monotonic() < deadline:
            assert procs[0].poll() is None, (tmp_path / "dask.log").read_text()
            time.sleep(0.1)
        for _ in range(n_workers):
            start(
                "worker",
                "--scheduler-file",
                str(scheduler_file),
                "--nworkers",
                "1",
                "--nthreads",
                "1",
                "--host",
                "127.0.0.1",
                "--no-dashboard",
            )
        with distributed.Client(scheduler_file=str(scheduler_file), timeout="30s") as client:
            client.wait_for_workers(n_workers, timeout=60)
            address = client.scheduler.address
        yield address, procs
    finally:
        for proc in reversed(procs):
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
        for proc in reversed(procs):
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=10)
        log.close()


@pytest.fixture
def dask_scheduler(tmp_path: Path) -> Iterator[str]:
    """A Dask scheduler and two one-thread workers on 127.0.0.1, as subprocesses."""
    with dask_cluster(tmp_path) as (address, _):
        yield address


def test_dask_cluster_flies_the_same_flights_as_the_local_pool(
    tmp_path: Path, dask_scheduler: str
) -> None:
    local, remote = tmp_path / "local", tmp_path / "dask"
    runner = CliRunner()
    res = runner.invoke(sweep, [str(SMOKE), "--out", str(local), "--workers", "2", "--quiet"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(
        sweep, [str(SMOKE), "--out", str(remote), "--scheduler", dask_scheduler, "--quiet"]
    )
    assert res.exit_code == 0, res.output
    a, b = rows_by_key(local), rows_by_key(remote)
    assert set(a) == set(b) == manifest_keys(local) and len(a) == 4
    for key, row in a.items():
        assert row["error"] is None and row["status"] == "COMPLETED"
        same = {k: v for k, v in row.items() if k not in RUN_FIELDS}
        assert same == {k: v for k, v in b[key].items() if k not in RUN_FIELDS}
    # Flown by the cluster's worker processes, not by the pool's nor by this one.
    local_pids = {r["flown_by"] for r in a.values()}
    dask_pids = {r["flown_by"] for r in b.values()}
    assert not local_pids & dask_pids
    assert all(not p.endswith(f":{os.getpid()}") for p in local_pids | dask_pids)
    # The report reads either.
    rep = runner.invoke(sweep_report, [str(remote), "--no-plots"])
    assert rep.exit_code == 0, rep.output
    assert "| casc | sine | 2 | 0 | 2/2 = 100.0 % [34.2, 100.0] |" in rep.output


# ---------------------------------------------------------------- issue 14: the machinery

LONG_SPEC = """
name = "long"
base = "hover"
[overrides.mission]
hold_s = {hold}
[axes]
seeds = {{ start = 0, count = {count} }}
"""


def children(pid: int) -> set[int]:
    """Processes whose parent is ``pid`` that are pool workers (not the resource tracker)."""
    out = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmdline = (stat.parent / "cmdline").read_bytes()
        except OSError:
            continue
        if int(fields[1]) == pid and b"resource_tracker" not in cmdline:
            out.add(int(stat.parent.name))
    return out


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def wait_for(predicate, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def test_pool_workers_end_when_the_sweep_is_killed(tmp_path: Path) -> None:
    spec = write_spec(tmp_path, LONG_SPEC.format(hold=600.0, count=4))
    cmd = sweep_cmd(str(spec), "--out", str(tmp_path / "out"), "--workers", "2", "--quiet")
    proc = subprocess.Popen(cmd, start_new_session=True, stderr=subprocess.DEVNULL)
    try:
        wait_for(lambda: len(children(proc.pid)) == 2, 60.0, "two pool workers")
        workers = children(proc.pid)
        time.sleep(2.0)  # flying
        os.kill(proc.pid, signal.SIGKILL)  # the parent only, as a crash or the OOM killer would
        proc.wait(timeout=10)
        t0 = time.monotonic()
        wait_for(lambda: not any(alive(p) for p in workers), 5.0, "the orphans to exit")
        assert time.monotonic() - t0 < 3.0
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def test_a_pool_worker_killed_mid_flight_does_not_end_the_sweep(tmp_path: Path) -> None:
    spec = write_spec(tmp_path, LONG_SPEC.format(hold=20.0, count=6))
    out = tmp_path / "out"
    cmd = sweep_cmd(str(spec), "--out", str(out), "--workers", "2", "--quiet")
    proc = subprocess.Popen(
        cmd, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        wait_for(lambda: len(children(proc.pid)) == 2, 60.0, "two pool workers")
        time.sleep(1.5)  # both flying their first flight
        os.kill(min(children(proc.pid)), signal.SIGKILL)
        _, stderr = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, stderr
    rows = rows_by_key(out)
    assert set(rows) == manifest_keys(out) and len(rows) == 6
    assert all(r["error"] is None and r["status"] == "COMPLETED" for r in rows.values())


def die_on_seed_1(task: sw.FlightTask) -> dict:
    """A pool task that kills its worker for seed 1 (a flight that crashes compiled code)."""
    from tubefly.experiments.sweeps.store import _base_row

    if task.inputs.scenario.seed == 1:
        os._exit(9)
    return {**_base_row(task), "status": "COMPLETED"}


def test_a_flight_that_always_kills_its_worker_is_recorded_and_the_rest_fly(
    tmp_path: Path,
) -> None:
    from tubefly.experiments.sweeps import runner

    spec = sw.parse_spec(
        {"base": "hover", "axes": {"seeds": [0, 1, 2, 3]}, "overrides": {"mission": {"hold_s": 1}}}
    )
    tasks = sw.build_tasks(spec)
    folder = tmp_path / "flights"
    folder.mkdir()
    outcome = sw.SweepOutcome(total=4, skipped=0)
    with runner._Recorder(folder, outcome, show=False) as recorder:
        runner._run_pool(tasks, 2, recorder, outcome, task_fn=die_on_seed_1)
    table = pads.dataset(folder, format="parquet").to_table().to_pylist()
    by_seed = {r["seed"]: r for r in table}
    assert sorted(by_seed) == [0, 1, 2, 3] and len(table) == 4
    assert by_seed[1]["error"].startswith("WorkerDiedError: ")
    assert all(by_seed[s]["status"] == "COMPLETED" for s in (0, 2, 3))
    assert outcome.pool_restarts >= 2


def test_dask_workers_elsewhere_fly_a_spec_with_relative_paths(
    tmp_path: Path, dask_scheduler: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    spec_dir = tmp_path / "spec"  # the workers run in tmp_path, not here
    spec_dir.mkdir()
    (spec_dir / "myquad.toml").write_text(
        (SMOKE.parents[1] / "vehicles/paper_quad.toml").read_text()
    )
    (spec_dir / "s.toml").write_text(
        "base = 'hover'\n[overrides]\nvehicle = 'myquad.toml'\n[overrides.mission]\nhold_s = 1.0\n"
        "[axes]\nseeds = [0, 1]\n"
    )
    monkeypatch.chdir(spec_dir)
    res = CliRunner().invoke(
        sweep, ["s.toml", "--out", str(tmp_path / "out"), "--scheduler", dask_scheduler, "--quiet"]
    )
    rows = rows_by_key(tmp_path / "out")
    assert res.exit_code == 0, [r["traceback"] for r in rows.values()]
    assert len(rows) == 2 and all(r["error"] is None for r in rows.values())


def test_a_killed_sweep_leaves_no_flight_running_on_dask(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    with dask_cluster(tmp_path) as (address, _):
        spec = write_spec(tmp_path, LONG_SPEC.format(hold=1800.0, count=2))
        cmd = sweep_cmd(
            str(spec), "--out", str(tmp_path / "out"), "--scheduler", address, "--quiet"
        )
        proc = subprocess.Popen(cmd, start_new_session=True, stderr=subprocess.DEVNULL)
        with distributed.Client(address, timeout="30s") as client:

            def executing() -> int:
                per = client.run(lambda dask_worker: len(dask_worker.state.executing))
                return sum(per.values())

            try:
                wait_for(lambda: executing() == 2, 60.0, "two flights on the cluster")
                time.sleep(1.0)
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=10)
                t0 = time.monotonic()
                wait_for(lambda: executing() == 0, 40.0, "the cluster to stop flying")
                # a flight of 1800 s lasts a minute or more; stopped within seconds (more
                # on a loaded machine), it was cancelled, not finished
                assert time.monotonic() - t0 < 30.0
            finally:
                if proc.poll() is None:
                    os.killpg(proc.pid, signal.SIGKILL)


def test_a_killed_scheduler_ends_the_sweep_in_one_clean_line(tmp_path: Path) -> None:
    with dask_cluster(tmp_path, n_workers=1) as (address, procs):
        spec = write_spec(tmp_path, LONG_SPEC.format(hold=20.0, count=8))
        out = tmp_path / "out"
        cmd = sweep_cmd(str(spec), "--out", str(out), "--scheduler", address, "--quiet")
        proc = subprocess.Popen(
            cmd, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        try:
            wait_for(lambda: len(list((out / "flights").glob("part-*"))) >= 1, 90.0, "a row")
            os.killpg(procs[0].pid, signal.SIGKILL)  # the scheduler
            _, stderr = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 1, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --scheduler"), stderr
    assert "Traceback" not in stderr
    assert len(rows_by_key(out)) >= 1  # what was finished is kept
