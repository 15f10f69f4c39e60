"""The fleet on real Dask clusters: an embedded LocalCluster (processes, 2 workers) and a scheduler and
workers as separate processes, all on 127.0.0.1. Every run is compared byte for byte with the same work
done alone in this process (the sequential runner), in shuffled order; a worker is killed mid-task; Ctrl-C.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

distributed = pytest.importorskip("distributed")

from fleet_helpers import CONFIG, assert_same_files, make_log, tree_bytes  # noqa: E402

from dbw_bridge.cli import main  # noqa: E402
from dbw_bridge.fleet.engine import (  # noqa: E402
    EMBEDDED_ENGINE_CONFIG,
    LOCALHOST,
    TaskRun,
    dask_runner,
    embedded_engine_config,
    open_client,
    run_tasks,
    sequential_runner,
)
from dbw_bridge.fleet.logs import find_logs  # noqa: E402
from dbw_bridge.fleet.replays import fleet_replay  # noqa: E402
from dbw_bridge.fleet.sweep_file import load_sweep  # noqa: E402
from dbw_bridge.fleet.sweeps import run_sweep  # noqa: E402
from dbw_bridge.replay import ReplayOptions  # noqa: E402

OPTIONS = ReplayOptions()
#: metrics.json fields that are measurements of this run's machine, not of the drive
TIMING = ("wall_s", "cpu_s", "real_time_factor", "real_time_factor_cpu", "peak_rss_kb")


# ------------------------------------------------------------------ inputs and the runs alone


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("fleet")
    (root / "logs").mkdir()
    for i in range(5):
        make_log(root / "logs" / f"drive_{i}.log", 3.0, seed=i)
    (root / "logs" / "corrupt.log").write_text("(1000.000000) can0 100#0011\n(1000.010000) can0 100#ZZ\n")
    (root / "sweep.yaml").write_text("""
scenario: urban
duration: 3
seed: 11
expect: {switches_per_min_max: null}
vary:
  vehicle: {mass_kg: [1500, 2000], throttle_tau_s: [0.25, 0.4]}
  noise: {pitch_noise_deg: [0.1]}
""")
    return root


@pytest.fixture(scope="module")
def alone(work) -> dict[str, Path]:
    """The replay of every log and every variant, one after the other in this process."""
    fleet_replay(find_logs([str(work / "logs")]), CONFIG, work / "alone_replay", OPTIONS, sequential_runner())
    run_sweep(load_sweep(work / "sweep.yaml"), work / "alone_sweep", sequential_runner(), write_report=False)
    return {"replay": work / "alone_replay", "sweep": work / "alone_sweep"}


def shuffled(run: Any, seed: int) -> Any:
    """A runner that submits the tasks in a shuffled order (outcomes given back in the original order)."""
    def shuffled_run(fn, payloads, name, progress=None) -> TaskRun:
        order = list(range(len(payloads)))
        random.Random(seed).shuffle(order)
        result = run(fn, [payloads[i] for i in order], name, progress)
        back = [None] * len(payloads)
        for outcome, i in zip(result.outcomes, order):
            back[i] = outcome
        return TaskRun(back, result.interrupted)  # type: ignore[arg-type]
    return shuffled_run


def sweep_bytes(root: Path) -> dict[str, Any]:
    """A sweep's outputs byte for byte, metrics.json without its wall-clock measurements."""
    files: dict[str, Any] = tree_bytes(root)
    for name in list(files):
        if name.endswith("metrics.json"):
            metrics = json.loads(files[name])
            files[name] = {k: v for k, v in metrics.items() if k not in TIMING}
    return files


def assert_same_as_alone(work: Path, alone: dict[str, Path], run: Any, tag: str) -> None:
    logs = find_logs([str(work / "logs")])
    replay_out = work / f"{tag}_replay"
    result = fleet_replay(list(reversed(logs)), CONFIG, replay_out, OPTIONS, shuffled(run, 1))
    assert [r["name"] for r in result.failed] == ["corrupt"]
    assert_same_files(tree_bytes(replay_out), tree_bytes(alone["replay"]))
    sweep_out = work / f"{tag}_sweep"
    run_sweep(load_sweep(work / "sweep.yaml"), sweep_out, shuffled(run, 2), write_report=False)
    assert_same_files(sweep_bytes(sweep_out), sweep_bytes(alone["sweep"]))


def listening_addresses(pids: list[int]) -> set[str]:
    import psutil

    found = set()
    for pid in pids:
        with contextlib.suppress(psutil.Error):
            for conn in psutil.Process(pid).net_connections(kind="inet"):
                if conn.status == psutil.CONN_LISTEN:
                    found.add(conn.laddr.ip)
    return found


# ------------------------------------------------------------------ the embedded LocalCluster


@pytest.fixture(scope="module")
def local_client():
    with open_client(jobs=2) as client:
        client.wait_for_workers(2, timeout=60)
        yield client


def test_the_embedded_cluster_listens_on_localhost_only(local_client):
    import psutil

    assert local_client.scheduler.address.startswith(f"tcp://{LOCALHOST}:")
    pids = [os.getpid()] + [p.pid for p in psutil.Process().children(recursive=True)]
    assert listening_addresses(pids) == {LOCALHOST}
    assert set(local_client.nthreads().values()) == {1}


def _engine_state(dask_worker: Any = None, dask_scheduler: Any = None) -> dict[str, Any]:
    """A server's periodic callbacks [ms] (no "profile": the workers' stack sampler is off)."""
    server = dask_worker if dask_worker is not None else dask_scheduler
    return {name: pc.callback_time for name, pc in server.periodic_callbacks.items()}


def test_the_embedded_cluster_runs_with_dask_monitors_turned_down(local_client):
    workers = list(local_client.run(_engine_state).values())
    assert len(workers) == 2
    for callbacks in workers:
        assert "profile" not in callbacks and "profile-cycle" not in callbacks
        assert callbacks["tick"] == 500 and callbacks["monitor"] == 2000
        assert callbacks["memory_monitor"] == 500
    assert local_client.run_on_scheduler(_engine_state)["tick"] == 500
    nannies = local_client.cluster.workers.values()
    assert [n.periodic_callbacks["memory_monitor"].callback_time for n in nannies] == [500, 500]
    assert set(local_client.run(lambda: __import__("dask").config.get("distributed.admin.system-monitor.disk"))
               .values()) == {False}


def test_the_engine_config_leaves_alone_what_the_user_set(monkeypatch):
    import dask

    assert embedded_engine_config() == EMBEDDED_ENGINE_CONFIG
    monkeypatch.setenv("DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED", "True")  # the default value, set on purpose
    assert "distributed.worker.profile.enabled" not in embedded_engine_config()
    monkeypatch.delenv("DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED")
    with dask.config.set({"distributed.admin.tick.interval": "50ms"}):
        kept = embedded_engine_config()
    assert "distributed.admin.tick.interval" not in kept
    assert kept == {k: v for k, v in EMBEDDED_ENGINE_CONFIG.items() if k != "distributed.admin.tick.interval"}


def test_an_empty_engine_config_gives_dasks_defaults():
    """The baseline of tools/bench_fleet: the embedded cluster as Dask would start it."""
    with open_client(jobs=1, engine_config={}) as client:
        client.wait_for_workers(1, timeout=60)
        (callbacks,) = client.run(_engine_state).values()
    assert callbacks["profile"] == 10 and callbacks["tick"] == 20 and callbacks["memory_monitor"] == 100


def test_local_cluster_outputs_are_those_of_the_runs_alone(work, alone, local_client):
    assert_same_as_alone(work, alone, dask_runner(local_client), "local")


def _held_once(fn: Any, marker: str, name: str, payload: Any) -> Any:
    """The task ``name``'s first attempt writes its worker's pid to ``marker`` and waits to be killed."""
    if getattr(payload, "name", None) == name and not os.path.exists(marker):
        with open(marker + ".tmp", "w") as handle:
            handle.write(str(os.getpid()))
        os.replace(marker + ".tmp", marker)
        time.sleep(120)  # the test kills this process long before
    return fn(payload)


def test_a_worker_killed_during_a_task_is_retried_and_the_run_completes(work, alone, local_client):
    marker = str(work / "held.pid")
    inner = dask_runner(local_client)

    def run(fn, payloads, name, progress=None):
        return inner(functools.partial(_held_once, fn, marker, "drive_3"), payloads, name, progress)

    results: dict[str, Any] = {}
    thread = threading.Thread(target=lambda: results.setdefault("r", fleet_replay(
        find_logs([str(work / "logs")]), CONFIG, work / "killed", OPTIONS, run)))
    thread.start()
    deadline = time.monotonic() + 60
    while not os.path.exists(marker) and time.monotonic() < deadline:
        time.sleep(0.02)
    pid = int(Path(marker).read_text())
    assert pid != os.getpid()
    os.kill(pid, signal.SIGKILL)  # mid-task: drive_3's first attempt is sleeping in it
    thread.join(timeout=90)
    assert not thread.is_alive()
    result = results["r"]
    assert {r["name"]: r["status"] for r in result.rows}["drive_3"] == "ok"
    assert_same_files(tree_bytes(work / "killed"), tree_bytes(alone["replay"]))
    local_client.wait_for_workers(2, timeout=60)  # the nanny started a new worker


def test_ctrl_c_cancels_the_rest_and_marks_the_summary_partial(work, local_client):
    calls = []

    def progress(done, failed, running, total):
        calls.append(done)
        if done >= 1 and calls.count(-1) == 0:  # the first call after a result (a batch may hold several)
            calls.append(-1)
            raise KeyboardInterrupt  # as Ctrl-C in the as_completed loop

    logs = find_logs([str(work / "logs")])
    result = fleet_replay(logs, CONFIG, work / "interrupted", OPTIONS, dask_runner(local_client), progress=progress)
    assert result.partial
    statuses = [r["status"] for r in result.rows]
    assert "cancelled" in statuses and len(statuses) == len(logs)
    document = json.loads((work / "interrupted" / "fleet.json").read_text())
    assert document["partial"] is True and document["totals"]["cancelled"] == statuses.count("cancelled")


def test_run_tasks_reports_a_task_that_raises_and_finishes_the_others(local_client):
    outcomes = run_tasks(local_client, functools.partial(divmod, 10), [2, 0, 5], "divmod").outcomes
    assert [o.value for o in outcomes] == [(5, 0), None, (2, 0)]
    assert outcomes[1].error == "crashed: ZeroDivisionError: integer division or modulo by zero"


# ------------------------------------------------------------------ a scheduler and workers as processes


class ProcessCluster:
    """``dask scheduler`` and ``dask worker`` processes on 127.0.0.1 (no dashboard, free ports)."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.dask = str(Path(sys.executable).with_name("dask"))
        self.file = root / "scheduler.json"
        self.procs: list[subprocess.Popen] = []
        self.procs.append(self._start("scheduler", "--host", LOCALHOST, "--port", "0", "--no-dashboard",
                                      "--dashboard-address", f"{LOCALHOST}:0", "--scheduler-file", str(self.file),
                                      "--idle-timeout", "300s"))
        deadline = time.monotonic() + 60
        while not self.file.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        self.address = json.loads(self.file.read_text())["address"]

    def _start(self, *args: str) -> subprocess.Popen:
        log = open(self.root / f"{args[0]}-{len(self.procs)}.log", "w")
        return subprocess.Popen([self.dask, *args], stdout=log, stderr=subprocess.STDOUT, cwd=self.root)

    def add_worker(self) -> None:
        """One more worker process (one thread; its working directory is not the tests')."""
        self.procs.append(self._start("worker", "--scheduler-file", str(self.file), "--host", LOCALHOST,
                                      "--nthreads", "1", "--nworkers", "1", "--no-nanny", "--no-dashboard",
                                      "--dashboard-address", f"{LOCALHOST}:0", "--death-timeout", "30",
                                      "--name", f"w{len(self.procs)}"))

    def close(self) -> None:
        for proc in reversed(self.procs):
            proc.terminate()
        for proc in self.procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


@pytest.fixture(scope="module")
def process_cluster(tmp_path_factory):
    cluster = ProcessCluster(tmp_path_factory.mktemp("cluster"))
    try:
        cluster.add_worker()
        yield cluster
    finally:
        cluster.close()


def test_separate_processes_one_worker_then_two_give_the_outputs_alone(work, alone, process_cluster):
    with open_client(scheduler=process_cluster.address) as client:
        assert len(client.nthreads()) == 1
        assert_same_as_alone(work, alone, dask_runner(client), "one_worker")
        process_cluster.add_worker()
        client.wait_for_workers(2, timeout=60)
        assert_same_as_alone(work, alone, dask_runner(client), "two_workers")
    assert listening_addresses([p.pid for p in process_cluster.procs]) == {LOCALHOST}


def test_the_cli_on_a_scheduler_address(work, alone, process_cluster, capsys):
    status = main(["replay", str(work / "logs"), "--config", str(CONFIG), "--out", str(work / "cli_replay"),
                   "--scheduler", process_cluster.address, "--no-progress"])
    out = capsys.readouterr().out
    assert status == 1  # the corrupt log
    assert "fleet replay: 6 logs, 5 replayed, 1 unreadable" in out
    assert "corrupt  error" in out and "expected data as pairs of hex digits" in out
    assert_same_files(tree_bytes(work / "cli_replay"), tree_bytes(alone["replay"]))
    status = main(["replay", str(work / "logs" / "drive_1.log"), "--config", str(CONFIG), "--out",
                   str(work / "cli_compare"), "--scheduler", process_cluster.address, "--compare",
                   str(work / "cli_replay"), "--no-progress"])
    assert status == 0 and "commands same as reference" in capsys.readouterr().out
    status = main(["bench", "--sweep", str(work / "sweep.yaml"), "--out", str(work / "cli_sweep"), "--no-report",
                   "--scheduler", process_cluster.address, "--progress", "never"])
    out = capsys.readouterr().out
    passed = (alone["sweep"] / "sweep.csv").read_text().count(",PASS,")
    assert f"{passed} pass, {4 - passed} fail" in out
    assert status == (0 if passed == 4 else 1)
    assert_same_files(sweep_bytes(work / "cli_sweep"), sweep_bytes(alone["sweep"]))
