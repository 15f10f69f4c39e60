"""Benchmark the fleet runner: Dask throughput with 1 and N workers against the same work in one process.

Two workloads, each the real task functions of ``dbw-bridge replay --jobs`` and
``dbw-bridge bench --sweep``:

- replay: ``--logs`` generated reference-vehicle logs (tools/bench_replay_gen.py,
  2,000 frames/s) of ``--log-seconds`` each, one task per log;
- sweep: ``--variants`` variants of the urban scenario (vehicle mass and
  calibration-table scale), ``--duration`` simulated seconds each, no report.png.

Contenders, side by side in this run, each ``--repeat`` times interleaved (the
median counts): ``sequential`` (the same task functions one after the other in
this process, no Dask: the plain sequential run), ``N processes, no Dask`` (the
same tasks split over N plain processes forked from this one, each running its
share one after the other: what this machine gives for the work on N cores, a
reference only), ``dask 1 worker`` and ``dask N workers`` (embedded
LocalClusters on 127.0.0.1 as ``--jobs`` starts them, with the runner's engine
settings, ``EMBEDDED_ENGINE_CONFIG``), and the same two with Dask's own
defaults (``, Dask defaults``: the engine as it was before those settings, the
baseline). Each Dask run has a cluster of its own, closed before the next
contender runs; its start-up (the worker processes, and the imports a worker's first task would
do) is reported on its own, with its close, and in a whole-command figure
(start-up + run + close). Before each run this process's config and scenario
caches are cleared, as a fresh command and a Dask run's new workers start.

For each Dask contender the CPU time is split by where it is spent: the task
threads of the workers (the work), the rest of the worker processes (Dask's
event loop, heartbeats, monitors), the main thread of this process (config,
waiting, the fleet summary and fleet.png) and its other threads (the embedded
scheduler, the nannies and the client's event loop). On 2 cores every second
of CPU outside the task threads is taken from the tasks: the total CPU per
task against the sequential run's is the overhead that bounds the scaling,
and it can be read on a loaded machine, where the wall-time ratios cannot.
The wall time of each run is split too, from a record of every task's start
and end in the process that ran it: before the first task, in tasks, between
tasks, the tail (imbalance at the end) and after the last task (the results'
way back and the client's summary files and PNG), with one task's mean wall
and CPU time.

Goals (issue 14): N=2 workers give at least 1.7x the 1-worker throughput for
both workloads (needs an idle 2-core machine: on a shared one the ratio
measures the other jobs, and the output says so); the 1-worker run within
10 % of the sequential run (the engine's overhead per task). Also measured for
planning: CPU and wall time per task, the scheduler's cost per task (1,000
empty tasks), the peak RSS of each worker process.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))

from bench_replay_gen import generate_reference_log  # noqa: E402

from dbw_bridge.fleet import cache  # noqa: E402
from dbw_bridge.fleet.engine import (  # noqa: E402
    TaskOutcome,
    TaskRun,
    dask_runner,
    open_client,
    run_sequential,
    run_tasks,
    sequential_runner,
)
from dbw_bridge.fleet.logs import find_logs  # noqa: E402
from dbw_bridge.fleet.replays import fleet_replay  # noqa: E402
from dbw_bridge.fleet.sweep_file import load_sweep  # noqa: E402
from dbw_bridge.fleet.sweeps import run_sweep  # noqa: E402
from dbw_bridge.replay import ReplayOptions  # noqa: E402
from dbw_bridge.sim.memory import peak_rss_kb  # noqa: E402

CONFIG = ROOT / "configs" / "reference.yaml"
GOAL_SCALING = 1.7
GOAL_OVERHEAD = 0.10
#: The engine settings of the baseline contenders: Dask's own defaults (what the embedded cluster ran with before).
DASK_DEFAULTS: dict[str, Any] = {}
#: The modules a worker's first task imports (counted in the start-up here, in the first task of a CLI run);
#: dbw_bridge.sim.bench is imported by the sweep task itself (run_variant), not by dbw_bridge.fleet.sweeps.
TASK_MODULES = ("dbw_bridge.fleet.replays", "dbw_bridge.fleet.sweeps", "dbw_bridge.sim.bench")
#: CPU classes, in print order: (key, column heading).
CPU_CLASSES = (("tasks", "tasks"), ("worker_engine", "worker eng"), ("client_main", "client main"),
               ("client_engine", "client eng"))


def _noop(x: int) -> int:
    return x


def _worker_peak_rss_mib() -> float:
    return peak_rss_kb() / 1024.0


def _import_task_modules() -> None:
    import importlib

    for name in TASK_MODULES:
        importlib.import_module(name)


def _worker_cpu() -> tuple[float, float]:
    """(task threads, the rest of the process) CPU time [s] of the worker process this runs in."""
    import threading

    tasks = sum(time.clock_gettime(time.pthread_getcpuclockid(t.ident)) for t in threading.enumerate()
                if "Dask-Default-Threads" in t.name and t.ident is not None)
    return tasks, time.process_time() - tasks


def _sweep_file(path: Path, variants: int, duration: float) -> Path:
    masses = [1400 + 1000 * i / max(1, (variants + 3) // 4 - 1) for i in range(max(1, (variants + 3) // 4))]
    scales = [0.9, 0.95, 1.0, 1.05][: min(4, variants)]
    path.write_text(f"scenario: urban\nduration: {duration}\nseed: 1\nvary:\n"
                    f"  vehicle: {{mass_kg: {[round(m) for m in masses]}}}\n"
                    f"  calibration: {{command_scale: {scales}}}\n")
    return path


class _Recorded:
    """A task function that appends the process, start, end (time.time) and thread CPU of every call to a file,
    in whichever process runs it: where a run's wall time goes. (Pickled by value: this script is __main__.)"""

    def __init__(self, fn: Callable[[Any], Any], path: Path) -> None:
        self.fn, self.path = fn, str(path)

    def __call__(self, payload: Any) -> Any:
        start, cpu = time.time(), time.thread_time()
        try:
            return self.fn(payload)
        finally:
            end, cpu = time.time(), time.thread_time() - cpu
            with open(self.path, "a") as handle:
                handle.write(f"{os.getpid()} {start!r} {end!r} {cpu!r}\n")


def _run_share(job: tuple[Callable[[Any], Any], list[Any]]) -> TaskRun:
    fn, payloads = job
    cache.clear()  # as a fresh process's
    return run_sequential(fn, payloads)


def _processes_runner(pool: Any, n: int) -> Callable[..., Any]:
    """A runner of the tasks on ``pool``, ``n`` plain processes forked from this one before any Dask cluster
    started (imports done, no Dask), each running every n-th task one after the other: the machine's own
    ceiling for this work on n cores, a reference for the Dask contenders only (the fleet commands run on Dask)."""

    def run(fn: Callable[[Any], Any], payloads: Any, name: str, progress: Any = None) -> TaskRun:
        shares = [list(range(i, len(payloads), n)) for i in range(n)]
        runs = pool.map(_run_share, [(fn, [payloads[i] for i in share]) for share in shares], chunksize=1)
        outcomes: list[TaskOutcome | None] = [None] * len(payloads)
        for share, part in zip(shares, runs):
            for i, outcome in zip(share, part.outcomes):
                outcomes[i] = dataclasses.replace(outcome, index=i)
        return TaskRun([o for o in outcomes if o is not None])

    return run


def _recording(run: Callable[..., Any], path: Path) -> Callable[..., Any]:
    """``run`` (a runner) with every task recorded into ``path`` (see :class:`_Recorded`)."""

    def recorded(fn: Callable[[Any], Any], payloads: Any, name: str, progress: Any = None) -> Any:
        return run(_Recorded(fn, path), payloads, name, progress)

    return recorded


#: The wall-time split of a run, in print order: (key, column heading).
WALL_CLASSES = (("before", "to 1st task"), ("in_tasks", "in tasks"), ("gaps", "between"), ("tail", "tail"),
                ("after", "after last"))


def _wall_split(path: Path, start: float, end: float) -> dict[str, float]:
    """A run's wall time [s] by phase, from its task records: before the first task starts (the client's
    preparation and the dispatch), in tasks and between tasks (per worker, the mean over the workers), the
    tail (the last task's end after the first worker ran out of work: imbalance), after the last task ends
    (the result's way back and the client's summary: sweep.csv, sweep.png, fleet.*); also the mean wall and
    thread CPU of one task."""
    records: dict[str, list[tuple[float, float, float]]] = {}
    for line in path.read_text().splitlines():
        pid, t0, t1, cpu = line.split()
        records.setdefault(pid, []).append((float(t0), float(t1), float(cpu)))
    spans = [sorted(r) for r in records.values()]
    every = [t for r in spans for t in r]
    ends = [r[-1][1] for r in spans]
    return {"before": min(t[0] for t in every) - start,
            "in_tasks": statistics.mean(sum(t1 - t0 for t0, t1, _ in r) for r in spans),
            "gaps": statistics.mean(sum(b[0] - a[1] for a, b in zip(r, r[1:])) for r in spans),
            "tail": max(ends) - min(ends), "after": end - max(ends),
            "task_wall": statistics.mean(t1 - t0 for t0, t1, _ in every),
            "task_cpu": statistics.mean(cpu for _, _, cpu in every), "tasks_cpu": sum(cpu for _, _, cpu in every)}


@dataclasses.dataclass
class Run:
    """One timed run: wall time, CPU time [s] per class (CPU_CLASSES) and the wall split (_wall_split)."""

    wall: float
    cpu: dict[str, float]
    split: dict[str, float] = dataclasses.field(default_factory=dict)

    @property
    def total(self) -> float:
        return sum(self.cpu.values())


def _cpu_now(client: Any) -> dict[str, float]:
    here_main, here_all = time.thread_time(), time.process_time()
    tasks = worker_engine = 0.0
    if client is not None:
        for t, rest in client.run(_worker_cpu).values():
            tasks += t
            worker_engine += rest
    return {"tasks": tasks, "worker_engine": worker_engine, "client_main": here_main,
            "client_engine": here_all - here_main}


def _timed(fn: Callable[[Path], Any], client: Any, records: Path, forked: bool = False) -> Run:
    """Wall time, CPU split and wall split of one run, ``fn(records)`` (for ``sequential``, client is None and
    the work is client_main)."""
    before = _cpu_now(client)
    start, wall = time.time(), time.perf_counter()
    fn(records)
    wall, end = time.perf_counter() - wall, time.time()
    after = _cpu_now(client)
    cpu, split = {k: after[k] - before[k] for k in after}, _wall_split(records, start, end)
    if forked:  # the no-Dask processes' CPU: their task threads', as recorded
        cpu["tasks"] = split.pop("tasks_cpu")
    split.pop("tasks_cpu", None)
    return Run(wall, cpu, split)


def _key(name: str) -> str:
    return name.replace(" ", "_").replace(",", "")


def _verdict(met: bool) -> str:
    return "met" if met else "NOT met"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--logs", type=int, default=20, help="logs of the replay workload (default: 20)")
    parser.add_argument("--log-seconds", type=float, default=60.0, help="seconds of bus per log (default: 60)")
    parser.add_argument("--variants", type=int, default=16, help="variants of the sweep workload (default: 16)")
    parser.add_argument("--duration", type=float, default=30.0, help="simulated seconds per variant (default: 30)")
    parser.add_argument("--workers", type=int, default=2, help="N, the workers of the scaled run (default: 2)")
    parser.add_argument("--repeat", type=int, default=3, help="runs per contender; the median counts (default: 3)")
    parser.add_argument("--workloads", default="replay,sweep", help="replay, sweep or both (default: replay,sweep)")
    parser.add_argument("--no-baseline", action="store_true",
                        help="leave out the two contenders with Dask's default engine settings")
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    chosen = [w.strip() for w in args.workloads.split(",") if w.strip()]
    if not chosen or set(chosen) - {"replay", "sweep"}:
        parser.error(f"--workloads {args.workloads}: replay, sweep or both")

    figures: dict[str, Any] = {"cores": len(os.sched_getaffinity(0)), "load_before": os.getloadavg()[0]}
    scaled = f"dask {args.workers} workers" if args.workers > 1 else "dask 1 worker"
    with tempfile.TemporaryDirectory(prefix="bench_fleet.") as tmp_text:
        tmp = Path(tmp_text)
        start = time.perf_counter()
        (tmp / "logs").mkdir()
        for i in range(args.logs if "replay" in chosen else 0):
            generate_reference_log(tmp / "logs" / f"drive_{i:03d}.log", args.log_seconds, seed=i)
        logs = find_logs([str(tmp / "logs")]) if "replay" in chosen else []
        # matplotlib imported once before every contender (the client's PNG), not by whichever runs first
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot  # noqa: F401
        spec = load_sweep(_sweep_file(tmp / "sweep.yaml", args.variants, args.duration))
        spec = dataclasses.replace(spec, variants=spec.variants[: args.variants])
        print(f"replay: {len(logs)} logs x {args.log_seconds:g} s of bus; sweep: "
              f"{len(spec.variants) if 'sweep' in chosen else 0} variants of urban x {args.duration:g} s simulated "
              f"(inputs made in {time.perf_counter() - start:.1f} s); {figures['cores']} cores, "
              f"load average {figures['load_before']:.1f}")

        all_workloads: dict[str, Callable[[Any, Path], Any]] = {
            "replay": lambda run, out: fleet_replay(logs, CONFIG, out, ReplayOptions(), run),
            "sweep": lambda run, out: run_sweep(spec, out, run, write_report=False),
        }
        workloads = {w: all_workloads[w] for w in chosen}
        tasks = {"replay": len(logs), "sweep": len(spec.variants)}
        engines = [("", None)] + ([] if args.no_baseline else [(", Dask defaults", DASK_DEFAULTS)])
        dask_contenders = {f"dask {n} worker{'s' if n > 1 else ''}{suffix}": (n, engine)
                           for suffix, engine in engines for n in sorted({1, args.workers})}
        processes = f"{args.workers} processes, no Dask"
        names = ["sequential", *([processes] if args.workers > 1 else []), *dask_contenders]
        # the no-Dask processes forked now, before any Dask cluster's threads exist in this process
        pool = multiprocessing.get_context("fork").Pool(args.workers) if args.workers > 1 else None
        times: dict[tuple[str, str], list[Run]] = {}
        startup: dict[str, list[float]] = {name: [] for name in dask_contenders}
        closing: dict[str, list[float]] = {name: [] for name in dask_contenders}
        for r in range(args.repeat):
            for workload, run_workload in workloads.items():
                for name in names:
                    out = tmp / f"{workload}-{_key(name)}-{r}"
                    records = tmp / f"tasks-{workload}-{_key(name)}-{r}.txt"
                    # every run as a fresh process would: its config and scenarios loaded again (a Dask run's
                    # new workers do too), the imports kept (the Dask contenders' are in their start-up)
                    cache.clear()
                    if name in ("sequential", processes):
                        runner = sequential_runner() if name == "sequential" else _processes_runner(pool, args.workers)
                        times.setdefault((workload, name), []).append(
                            _timed(lambda rec: run_workload(_recording(runner, rec), out), None, records,
                                   forked=name == processes))
                        continue
                    # a cluster per run, closed before the next contender runs: an idle cluster's scheduler,
                    # nannies and workers still take CPU, and on 2 cores that is CPU the running one lacks
                    n, engine = dask_contenders[name]
                    t0 = time.perf_counter()
                    with open_client(jobs=n, engine_config=engine) as client:
                        client.wait_for_workers(n, timeout=120)
                        client.run(_import_task_modules)
                        startup[name].append(time.perf_counter() - t0)
                        times.setdefault((workload, name), []).append(
                            _timed(lambda rec: run_workload(_recording(dask_runner(client), rec), out), client,
                                   records))
                        t0 = time.perf_counter()
                        if r == 0 and workload == chosen[0] and name == scaled:
                            t1 = time.perf_counter()
                            run_tasks(client, _noop, list(range(1000)), "noop")
                            figures["scheduler_s_per_task"] = (time.perf_counter() - t1) / 1000
                            figures["worker_peak_rss_mib"] = sorted(client.run(_worker_peak_rss_mib).values())
                            t0 = time.perf_counter()
                    closing[name].append(time.perf_counter() - t0)
        if pool is not None:
            pool.terminate()
        contenders = names
        clusters = dask_contenders

    ok = True
    for workload in workloads:
        n_tasks = tasks[workload]
        print(f"\n== {workload}: {n_tasks} tasks (median of {args.repeat}; CPU [s] by where it is spent) ==")
        print(f"  {'contender':<29} {'wall [s]':>8} {'tasks/s':>8} "
              + " ".join(f"{h:>11}" for _, h in CPU_CLASSES) + f" {'CPU/task':>9} {'vs seq':>7}")
        med: dict[str, dict[str, float]] = {}
        for name in contenders:
            runs = times[(workload, name)]
            m = {"wall": statistics.median(x.wall for x in runs), "total": statistics.median(x.total for x in runs)}
            m.update({k: statistics.median(x.cpu[k] for x in runs) for k, _ in CPU_CLASSES})
            med[name] = m
        seq_cpu = med["sequential"]["total"] / n_tasks
        for name, m in med.items():
            per_task = m["total"] / n_tasks
            print(f"  {name:<29} {m['wall']:>8.2f} {n_tasks / m['wall']:>8.2f} "
                  + " ".join(f"{m[k]:>11.2f}" for k, _ in CPU_CLASSES)
                  + f" {per_task:>9.3f} {per_task / seq_cpu - 1:>+7.1%}")
            key = f"{workload}_{_key(name)}"
            figures[f"{key}_wall_s"] = m["wall"]
            figures[f"{key}_cpu_s_per_task"] = per_task
            figures.update({f"{key}_cpu_{k}_s": m[k] for k, _ in CPU_CLASSES})
        figures[f"{workload}_cpu_s_per_task"] = seq_cpu
        print("  (tasks: the workers' task threads; worker eng: the rest of the worker processes; client main: "
              "this process's main thread, config, summary, PNG; client eng: its scheduler, nannies and client loop)")
        print(f"  wall [s] by phase (median of {args.repeat}; in tasks and between: per worker, mean over the workers)"
              " and one task's mean wall and thread CPU [ms]:")
        print(f"  {'contender':<29} " + " ".join(f"{h:>11}" for _, h in WALL_CLASSES)
              + f" {'task wall':>10} {'task CPU':>9}")
        splits: dict[str, dict[str, float]] = {}
        for name in contenders:
            runs = times[(workload, name)]
            split = splits[name] = {k: statistics.median(x.split[k] for x in runs) for k in runs[0].split}
            print(f"  {name:<29} " + " ".join(f"{split[k]:>11.2f}" for k, _ in WALL_CLASSES)
                  + f" {split['task_wall'] * 1000:>10.0f} {split['task_cpu'] * 1000:>9.0f}")
            figures.update({f"{workload}_{_key(name)}_wall_{k}_s": v for k, v in split.items()})
        print("  (to 1st task: the client's preparation and the dispatch; tail: the last task's end after the first "
              "worker ran out of work; after last: the result's way back and the summary files and PNG)")
        one, seq = splits["dask 1 worker"], splits["sequential"]
        print("  dask 1 worker against sequential, per task [ms]: "
              + ", ".join(f"{h} {(one[k] - seq[k]) / n_tasks * 1000:+.0f}" for k, h in WALL_CLASSES)
              + f"; one task's wall {(one['task_wall'] - seq['task_wall']) * 1000:+.0f}, "
              f"CPU {(one['task_cpu'] - seq['task_cpu']) * 1000:+.0f}")
        for suffix, _ in engines:
            one, many = f"dask 1 worker{suffix}", f"{scaled}{suffix}"
            scaling = med[one]["wall"] / med[many]["wall"]
            overhead = med[one]["wall"] / med["sequential"]["wall"] - 1.0
            per_task = (med[one]["wall"] - med["sequential"]["wall"]) / n_tasks
            engine_share = 1.0 - med[many]["tasks"] / med[many]["total"]
            label = suffix.lstrip(", ") or "the runner's engine settings"
            tag = _key(suffix.lstrip(", ")).lower() if suffix else ""
            figures.update({f"{workload}_scaling{'_' + tag if tag else ''}": scaling,
                            f"{workload}_overhead{'_' + tag if tag else ''}": overhead,
                            f"{workload}_overhead_s_per_task{'_' + tag if tag else ''}": per_task,
                            f"{workload}_outside_tasks_share{'_' + tag if tag else ''}": engine_share})
            line = (f"  {label}: {args.workers} workers / 1 worker {scaling:.2f}x; 1 worker vs sequential "
                    f"{overhead:+.1%} ({per_task * 1000:+.0f} ms per task); CPU outside the tasks with "
                    f"{args.workers} workers {engine_share:.1%} of the total")
            if suffix:
                print(line + "  (baseline)")
                continue
            met_scaling, met_overhead = scaling >= GOAL_SCALING, overhead <= GOAL_OVERHEAD
            ok = ok and met_scaling and met_overhead
            print(line)
            print(f"    goal {args.workers} workers / 1 worker >= {GOAL_SCALING}x: {_verdict(met_scaling)}; "
                  f"goal 1 worker vs sequential <= +{GOAL_OVERHEAD:.0%}: {_verdict(met_overhead)}")
        if processes in med:
            ceiling = med["sequential"]["wall"] / med[processes]["wall"]
            figures[f"{workload}_processes_scaling"] = ceiling
            print(f"  {processes} / sequential (this machine's own ceiling for the work, the same summary): "
                  f"{ceiling:.2f}x; {scaled} / 1 worker reaches "
                  f"{med['dask 1 worker']['wall'] / med[scaled]['wall'] / ceiling:.0%} of it")
        if not args.no_baseline:
            new, old = med[scaled], med[f"{scaled}, Dask defaults"]
            print(f"  {scaled}, the runner's settings against Dask defaults: wall {old['wall'] / new['wall']:.2f}x, "
                  f"CPU per task {new['total'] / old['total'] - 1:+.1%}, CPU outside the tasks "
                  f"{(new['total'] - new['tasks']) / n_tasks * 1000:.0f} ms per task against "
                  f"{(old['total'] - old['tasks']) / n_tasks * 1000:.0f} ms")
        whole = {name: statistics.median(startup[name]) + med[name]["wall"] + statistics.median(closing[name])
                 for name in clusters}
        figures[f"{workload}_whole_command_s"] = whole
        print("  whole command (start-up + run + close): " + ", ".join(
            f"{name} {w:.1f} s" for name, w in whole.items())
            + f"; {args.workers} workers / 1 worker {whole['dask 1 worker'] / whole[scaled]:.2f}x")
    print("\ncluster start-up (processes and the task modules' imports), close; medians: " + ", ".join(
        f"{name} {statistics.median(startup[name]):.1f} s, {statistics.median(closing[name]):.1f} s"
        for name in clusters))
    figures["cluster_start_s"] = {name: statistics.median(v) for name, v in startup.items()}
    figures["cluster_close_s"] = {name: statistics.median(v) for name, v in closing.items()}
    print(f"scheduler and transport per task (1,000 empty tasks on {args.workers} workers): "
          f"{figures['scheduler_s_per_task'] * 1000:.2f} ms")
    print(f"peak RSS per worker process: {', '.join(f'{m:.0f} MiB' for m in figures['worker_peak_rss_mib'])}")
    figures["load_after"] = os.getloadavg()[0]
    busy = max(figures["load_before"], figures["load_after"]) > 0.5 * figures["cores"]
    print(f"load average after: {figures['load_after']:.1f} (on {figures['cores']} cores"
          + ("; the machine was busy: the wall-time ratios and goals above measure the other jobs too, the CPU "
             "split does not)" if busy else "; the wall-time ratios mean something only on an otherwise idle machine)"))
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
