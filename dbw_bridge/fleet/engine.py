"""The Dask engine of the fleet runner: a client on an embedded cluster or a real one, and a task loop.

:func:`open_client` starts an embedded ``LocalCluster`` of worker processes
(one thread each, everything on 127.0.0.1, no dashboard) or connects to the
scheduler of a real cluster; both give a ``distributed.Client`` and the rest
of the code cannot tell them apart. :func:`run_tasks` maps one pure task
function over small payloads (paths and settings, never frames), collects the
results with ``as_completed`` (so one failed task is reported without losing
the others) and reports progress. :func:`run_sequential` runs the same task
functions in this process, without Dask: the baseline of ``tools/bench_fleet``
and the "ran alone" of the determinism tests.

A worker that dies during a task (killed, out of memory) is the scheduler's to
handle: it runs the task again elsewhere, up to its ``allowed-failures``
(default 3); after that the task is reported as failed with the reason.

The embedded cluster runs with :data:`EMBEDDED_ENGINE_CONFIG`: Dask's own
monitors (the workers' stack sampler, the 20 ms event-loop tick of every
server, the system and memory monitors) turned down to what a cluster without
a dashboard needs. With Dask's defaults a 2-worker cluster spent 11-12 % of a
core on them, which on a 2-core laptop the tasks lack (docs/fleet.md, "What
bounds the scaling on 2 cores"). A key the user set in their Dask
configuration is left as they set it.

``distributed`` is imported only here and only when a fleet command runs, so
the single-log replay and the single bench run never load it.
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from dbw_bridge.errors import FleetError, MissingExtra

__all__ = ["EMBEDDED_ENGINE_CONFIG", "LOCALHOST", "TaskOutcome", "TaskRun", "available_cores", "dask_runner",
           "embedded_engine_config", "open_client", "require_distributed", "run_sequential", "run_tasks",
           "sequential_runner"]

log = logging.getLogger(__name__)

#: Every socket of the embedded cluster binds here; tests and examples use nothing else.
LOCALHOST = "127.0.0.1"
#: How long a ``--scheduler`` run waits for a first worker [s].
WORKER_WAIT_S = 30.0

#: Dask settings of the embedded cluster (scheduler, nannies and workers read them as they start), each
#: a default of ``distributed`` turned down; none of what they feed is used without a dashboard:
EMBEDDED_ENGINE_CONFIG: dict[str, Any] = {
    # the workers' statistical profiler: a stack sample of the task thread every 10 ms (taking the GIL
    # from it), for the dashboard's profile page; 1.5-4 % of a core per worker
    "distributed.worker.profile.enabled": False,
    # every server's event-loop health check (scheduler, each nanny, each worker): 20 ms by default, 50
    # wake-ups a second each; at 500 ms (Dask's own test setting) a loop blocked for 3 s is still reported
    "distributed.admin.tick.interval": "500ms",
    # psutil readings of CPU, memory, network and host disk counters for the dashboard's graphs (0.5 s)
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.admin.system-monitor.disk": False,
    # the nannies' and workers' memory checks (spill, pause, restart a worker over its share): 100 ms
    # by default; a replay or a bench run holds a flat few tens of MiB, and 0.5 s still catches a runaway
    "distributed.worker.memory.monitor-interval": "500ms",
}

#: ``progress(done, failed, running, total)``: after every finished task (done counts the failed ones).
ProgressFn = Callable[[int, int, int, int], None]


def require_distributed() -> Any:
    """The ``distributed`` module, or :class:`MissingExtra` naming the ``fleet`` extra."""
    try:
        import distributed
    except ImportError as error:
        raise MissingExtra("running on Dask (--jobs, --scheduler, --sweep)", "fleet") from error
    return distributed


def available_cores() -> int:
    """Cores this process may run on (the embedded cluster's default worker count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def embedded_engine_config() -> dict[str, Any]:
    """The keys of :data:`EMBEDDED_ENGINE_CONFIG` the user has not set: in neither their Dask YAML files nor
    ``DASK_*`` variables, and still at ``distributed``'s default (not changed by ``dask.config.set``)."""
    import dask.config

    unset = object()
    defaults = dask.config.merge(*dask.config.defaults)
    user = dask.config.collect()  # the user's YAML files and DASK_* environment variables
    return {key: value for key, value in EMBEDDED_ENGINE_CONFIG.items()
            if dask.config.get(key, unset, config=user) is unset
            and dask.config.get(key, None) == dask.config.get(key, None, config=defaults)}


@contextlib.contextmanager
def open_client(jobs: int | None = None, scheduler: str | None = None,
                engine_config: dict[str, Any] | None = None) -> Iterator[Any]:
    """A ``distributed.Client``: on ``scheduler`` (an address such as ``tcp://10.0.0.5:8786``) or on an
    embedded ``LocalCluster`` of ``jobs`` worker processes (default: the cores available).

    The embedded cluster binds scheduler, nannies and workers to 127.0.0.1,
    starts no dashboard and runs with :func:`embedded_engine_config` (or
    ``engine_config``, Dask settings; ``{}`` for Dask's own defaults, the
    baseline of ``tools/bench_fleet``). A ``scheduler``'s cluster is its
    operator's: nothing is set there. Closing the context closes the client
    and, for the embedded cluster, stops its processes.

    :raises MissingExtra: ``distributed`` is not installed.
    :raises FleetError: the scheduler cannot be reached, or no worker joins it within 30 s.
    """
    distributed = require_distributed()
    if jobs is not None and jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    quiet_engine_logs()
    with contextlib.ExitStack() as stack:
        if scheduler is not None:
            try:
                client = distributed.Client(scheduler, timeout="10s", set_as_default=False)
            except (OSError, TimeoutError, ValueError) as error:
                raise FleetError(f"--scheduler {scheduler}: cannot connect: {error}") from None
            stack.callback(client.close)
            try:
                client.wait_for_workers(1, timeout=WORKER_WAIT_S)
            except TimeoutError:
                raise FleetError(f"--scheduler {scheduler}: no worker joined within {WORKER_WAIT_S:.0f} s "
                                 f"(start one with 'dask worker {scheduler}')") from None
        else:
            # dashboard_address=None turns the dashboard off, but the scheduler still serves its
            # health and metrics routes, by default on port 8787: on a free port of 127.0.0.1 instead
            import dask.config

            with dask.config.set(embedded_engine_config() if engine_config is None else engine_config):
                cluster = distributed.LocalCluster(
                    processes=True, n_workers=jobs or available_cores(), threads_per_worker=1,
                    host=LOCALHOST, dashboard_address=None, worker_dashboard_address=None,
                    scheduler_kwargs={"dashboard_address": f"{LOCALHOST}:0"},
                    preload=["dbw_bridge.fleet.worker_setup"])  # workers leave Ctrl-C to this process
            stack.callback(cluster.close)
            client = distributed.Client(cluster, set_as_default=False)
            stack.callback(client.close)
            stack.callback(_quiet_workers, client)
        yield client


def _quiet_workers(client: Any) -> None:
    """Before the embedded cluster stops (see :func:`dbw_bridge.fleet.worker_setup.quiet_shutdown`)."""
    from dbw_bridge.fleet.worker_setup import quiet_shutdown

    with contextlib.suppress(Exception):  # a worker already gone has nothing left to say
        client.run(quiet_shutdown)


def quiet_engine_logs() -> None:
    """Dask's own INFO lines (scheduler, nanny and worker start-up and shut-down) only when debugging.

    The embedded scheduler and nannies run in this process and log through the
    root logger the CLI configured; below DEBUG they are noise in a command's output.
    """
    if logging.getLogger().getEffectiveLevel() > logging.DEBUG:
        for name in ("distributed", "dask"):
            logger = logging.getLogger(name)
            if logger.getEffectiveLevel() < logging.WARNING:
                logger.setLevel(logging.WARNING)


def total_threads(client: Any) -> int:
    """Worker threads the scheduler has right now (tasks that can run at once)."""
    try:
        return sum(client.nthreads().values())
    except (OSError, TimeoutError):
        return 0


@dataclass(frozen=True, slots=True)
class TaskOutcome:
    """One task's result (``value``), or why it has none (``error``: one line)."""

    index: int
    value: Any = None
    error: str | None = None


@dataclass(slots=True)
class TaskRun:
    """Every task's outcome, in payload order; ``interrupted``: Ctrl-C cancelled the unfinished ones."""

    outcomes: list[TaskOutcome]
    interrupted: bool = False


def _describe(error: BaseException) -> str:
    name = type(error).__name__
    if name == "KilledWorker":  # distributed.scheduler.KilledWorker: the worker died every time it ran the task
        return "crashed: the worker running it died each time it was tried (killed, out of memory or a crash)"
    if name == "CancelledError":
        return "cancelled"
    return f"crashed: {name}: {error}"


def run_tasks(client: Any, fn: Callable[[Any], Any], payloads: Sequence[Any], name: str,
              progress: ProgressFn | None = None) -> TaskRun:
    """Run ``fn(payload)`` for every payload on the cluster; the outcomes in payload order.

    Tasks are submitted at once (``pure=False``: they read and write files),
    results are gathered as they complete and released at once (the scheduler
    keeps no result). A task that raises becomes an outcome with ``error``; the
    others go on. ``progress`` is called after every finished task; "running"
    is the number of tasks that can be on a worker thread right now
    (unfinished tasks, at most the cluster's threads).

    On KeyboardInterrupt the unfinished tasks are cancelled and their outcomes
    say ``"cancelled"``; the run is marked ``interrupted`` (the caller closes
    the cluster, cleans up and exits 130).
    """
    total = len(payloads)
    token = uuid.uuid4().hex[:8]
    keys = [f"{name}-{i}-{token}" for i in range(total)]
    outcomes: list[TaskOutcome | None] = [None] * total
    futures = client.map(fn, payloads, key=keys, pure=False)
    index = {future.key: i for i, future in enumerate(futures)}
    distributed = require_distributed()
    done = failed = 0
    threads, threads_at = total_threads(client), time.monotonic()
    try:
        if progress is not None:
            progress(0, 0, min(total, threads), total)
        # results fetched by the client's event loop as tasks finish (not one request at a time from
        # here), handed over in batches: a fleet of short tasks is not paced by this loop
        completed = distributed.as_completed(futures, loop=client.loop, with_results=True, raise_errors=False)
        for batch in completed.batches():
            for future, value in batch:
                i = index[future.key]
                if future.status == "finished":
                    outcomes[i] = TaskOutcome(i, value)
                else:
                    error = value if isinstance(value, BaseException) else future.exception()
                    outcomes[i] = TaskOutcome(i, error=_describe(error))
                    log.debug("task %s failed: %r", future.key, error)
                    failed += 1
                future.release()
                done += 1
            if progress is not None:
                if time.monotonic() - threads_at > 1.0:
                    threads, threads_at = total_threads(client), time.monotonic()
                progress(done, failed, min(total - done, threads), total)
    except KeyboardInterrupt:
        log.warning("interrupted: cancelling %d unfinished tasks", total - done)
        client.cancel([f for f in futures if not f.done()], force=True)
        interrupted = True
    else:
        interrupted = False
    return TaskRun([o if o is not None else TaskOutcome(i, error="cancelled") for i, o in enumerate(outcomes)],
                   interrupted)


def run_sequential(fn: Callable[[Any], Any], payloads: Sequence[Any], name: str = "",
                   progress: ProgressFn | None = None) -> TaskRun:
    """The same tasks one after the other in this process (no Dask): the baseline, and "ran alone"."""
    outcomes: list[TaskOutcome] = []
    failed = 0
    total = len(payloads)
    try:
        for i, payload in enumerate(payloads):
            try:
                outcomes.append(TaskOutcome(i, fn(payload)))
            except Exception as error:  # noqa: BLE001 (as a worker would: reported, the rest goes on)
                outcomes.append(TaskOutcome(i, error=_describe(error)))
                failed += 1
            if progress is not None:
                progress(i + 1, failed, min(1, total - i - 1), total)
    except KeyboardInterrupt:
        outcomes += [TaskOutcome(i, error="cancelled") for i in range(len(outcomes), total)]
        return TaskRun(outcomes, interrupted=True)
    return TaskRun(outcomes)


def dask_runner(client: Any) -> Callable[..., TaskRun]:
    """``run(fn, payloads, name, progress)`` on ``client``'s cluster (see :func:`run_tasks`)."""

    def run(fn: Callable[[Any], Any], payloads: Sequence[Any], name: str,
            progress: ProgressFn | None = None) -> TaskRun:
        return run_tasks(client, fn, payloads, name, progress)

    return run


def sequential_runner() -> Callable[..., TaskRun]:
    """``run(fn, payloads, name, progress)`` in this process (see :func:`run_sequential`)."""
    return run_sequential
