"""The tuning: a deterministic coordinate search on the twin, then the before/after and robustness runs.

Each round tries every searched key one step up and one step down from the
best candidate so far (all of them at once, in parallel), then takes the best
improving move, or all the improving keys' best moves together when that is
better still. The ways back of the last move (a key it changed, set back to
its value before it) are tried only when nothing else improves: after a move of
three keys or more they are new candidates, and they seldom win. A round that
improves nothing, the ways back included, halves the step (in log scale: the
factor's square root). Candidates the controller refuses (out of range,
a hysteresis wider than its band) cost the most and run nothing. The search
runs each cycle's first :attr:`TuneConf.search_duration_s`; the result is
then run on every cycle whole, before and after, and on the perturbed twins.

A move is taken only when the check scenarios (:attr:`TuneConf.check_scenarios`,
by default ``hills``: launches and stops on +-6 % grades, run whole on the
twin) fail none of their own checks that the start passes: keys such as
``standstill_release_rate`` act on hill starts, which the flat cycles never
show. An improving candidate that fails them is passed over for the next one.
With :attr:`TuneConf.check_whole_cycles` (the default) the move must also miss
no goal on the cost's cycles run whole that the start meets: the search's
shortened cycles do not show every pedal switch of the whole ones. Those
whole runs are the before/after table's, so they are not run twice.

The search runs on the harder perturbed twin (:attr:`TuneConf.search_on_harder_twin`)
when the twin has standard errors: the goals must hold on every perturbed twin.
It stops early after a round whose best meets every goal on the whole cycles with
:attr:`TuneConf.early_stop_margin` to spare. Every run is kept by its task and
never run twice; the evaluator runs ahead (:meth:`Evaluator.prefetch`: the next
round's first candidates beside the guard's whole cycles), which changes the
time, never a result.

Nothing depends on the order tasks finish in: candidates are built in key
order, results are taken in that order and ties go to the first.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dbw_bridge.config import BridgeConfig
from dbw_bridge.errors import ConfigError
from dbw_bridge.tune.conf import SEARCHABLE, TuneConf, get_key, with_values
from dbw_bridge.tune.cost import WORST, Cost, cost_of, goal_misses
from dbw_bridge.tune.runs import RunTask, perturbed_twins, run_task

__all__ = ["Cycle", "TuneResult", "neighbours", "round_moves", "search", "tune"]

log = logging.getLogger(__name__)

Values = dict[str, Any]
#: A candidate move: (the key it moves, the key's new value, the candidate's values).
Move = tuple[str, Any, Values]
#: ``run(fn, payloads, name, progress)`` -> TaskRun: :func:`dbw_bridge.fleet.engine.sequential_runner` or
#: :func:`~dbw_bridge.fleet.engine.dask_runner`.
Runner = Callable[..., Any]
Say = Callable[[str], None]

#: The batch name of the search's candidate runs (:meth:`Evaluator.costs`), by which :meth:`Evaluator.kind`
#: knows them.
SEARCH_BATCH = "tune-search"


@dataclass(frozen=True, slots=True)
class Cycle:
    """A drive cycle of the cost: its name, its CSV (None: the scenario's own profile), its length [s]."""

    name: str
    path: str | None
    seconds: float
    top_speed: float = 0.0  #: the cycle's highest speed [m/s]


def _round(value: float) -> float:
    return float(f"{value:.4g}")


def neighbours(key: str, value: Any, step: float) -> list[Any]:
    """The values one step from ``value`` for ``key``: up and down by ``step`` (within its range), or flipped; for a
    key that 0 turns off (:attr:`KeyRange.start`), its start from 0 and 0 from below its range."""
    r = SEARCHABLE[key]
    if r.switch:
        return [not value]
    if r.start and value == 0:
        return [r.start]
    out = []
    for candidate in (value * step, value / step):
        if r.start and candidate < r.low:
            candidate = 0.0  # below the range of a key that 0 turns off: off
        else:
            candidate = _round(min(max(candidate, r.low), r.high))
        if candidate != value and candidate not in out:
            out.append(candidate)
    return out


@dataclass(frozen=True, slots=True)
class Check:
    """A check scenario: its name and its absolute path (run whole, its own ``expect:`` checks)."""

    name: str
    path: str


@dataclass
class Round:
    """One search round: the step, every candidate tried and its cost, the best after it."""

    index: int
    step: float
    tried: list[dict[str, Any]] = field(default_factory=list)
    best: Values = field(default_factory=dict)
    best_cost: Cost | None = None
    improved: bool = False
    #: candidates that improved the cost but failed a check scenario: {key, value, failed}
    guarded: list[dict[str, Any]] = field(default_factory=list)
    #: the search stopped after this round: the goals were met with the margin to spare
    stopped: bool = False
    #: the ways back of the last move (:func:`round_moves`), {key, value}: left out of the round
    deferred: list[dict[str, Any]] = field(default_factory=list)
    #: nothing else improved, so the ways back were tried too (they are then in :attr:`tried`)
    deferred_tried: bool = False


@dataclass
class TuneResult:
    """What :func:`tune` found and measured."""

    conf: TuneConf
    cycles: list[Cycle]
    start: Values
    best: Values
    start_cost: Cost
    best_cost: Cost
    rounds: list[Round]
    evaluations: int
    before: dict[str, dict[str, Any]]  #: cycle -> metrics, the start values, whole cycles
    after: dict[str, dict[str, Any]]  #: cycle -> metrics, the tuned values, whole cycles
    robustness: list[dict[str, Any]]  #: {name, changes, runs, misses: {cycle: [...]}, checks, check_failures}
    interrupted: bool = False
    checks: list[Check] = field(default_factory=list)
    checks_before: dict[str, dict[str, Any]] = field(default_factory=dict)  #: scenario -> metrics, the start
    checks_after: dict[str, dict[str, Any]] = field(default_factory=dict)  #: scenario -> metrics, the tuned values
    #: (the table's last row, control.vehicle_max_speed) [m/s] when the table stops short of it, else None
    table_short: tuple[float, float] | None = None
    #: runs, simulated seconds and wall seconds of each kind of run (:meth:`Evaluator.kind`)
    work: dict[str, dict[str, float]] = field(default_factory=dict)
    #: the twin the search ran on: "the twin", or a perturbed twin's name
    searched_on: str = "the twin"

    def new_check_failures(self, runs: Mapping[str, Mapping[str, Any] | None]) -> list[str]:
        """The checks of the check scenarios ``runs`` fail that the start passes on the twin."""
        return sorted(check_failures(runs) - check_failures(self.checks_before))

    @property
    def changed(self) -> Values:
        """The tuned keys whose value differs from the start."""
        return {k: v for k, v in self.best.items() if self.start.get(k) != v}

    def misses(self, runs: Mapping[str, Mapping[str, Any]]) -> dict[str, list[str]]:
        """Each cycle's missed goals."""
        return {name: goal_misses(m, self.conf) for name, m in runs.items()}

    @property
    def passed(self) -> bool:
        """The tuned values meet every goal on every cycle, on the twin and on every perturbed twin."""
        if self.interrupted:
            return False
        if any(self.misses(self.after).values()) or self.new_check_failures(self.checks_after):
            return False
        return all(not any(r["misses"].values()) and not r["check_failures"] for r in self.robustness)


def check_failures(runs: Mapping[str, Mapping[str, Any] | None]) -> set[str]:
    """``scenario: check`` for every check a check scenario's run failed (``scenario: ran``: it crashed)."""
    out = set()
    for name, m in runs.items():
        if m is None or m.get("error"):
            out.add(f"{name}: ran")
            continue
        out.update(f"{name}: {c}" for c in m.get("failed_checks") or ())
    return out


class Evaluator:
    """Candidates -> costs, through the runner, remembering every candidate already run."""

    def __init__(self, run: Runner, base: RunTask, base_control: Any, cycles: Sequence[Cycle], conf: TuneConf,
                 start_of_profile: float, progress: Any = None, checks: Sequence[Check] = (),
                 twins: Sequence[tuple[str, tuple[tuple[str, float], ...]]] = (), workers: int = 2) -> None:
        self.run = run
        self.base = base
        self.base_control = base_control
        self.cycles = list(cycles)
        self.conf = conf
        self.lead_in = start_of_profile
        self.progress = progress
        #: the runs of every candidate already run (None: refused), by its values
        self.known: dict[tuple[tuple[str, Any], ...], list[dict[str, Any] | None] | None] = {}
        #: each cycle's pedal-switch limit for the cost (None: the goal; see :func:`search`)
        self.switch_limits: list[float] | None = None
        self.checks = list(checks)
        #: the check scenarios' runs of every candidate guarded so far, by its values
        self.checked: dict[tuple[tuple[str, Any], ...], dict[str, dict[str, Any] | None]] = {}
        #: the whole cycles' runs of every candidate guarded so far, by its values (with plot samples)
        self.whole: dict[tuple[tuple[str, Any], ...], list[dict[str, Any] | None]] = {}
        #: the check scenarios' failures and the whole cycles' goal misses of the start (a move may not add to them)
        self.allowed_failures: set[str] | None = None
        self.ran = 0  #: bench runs run (:attr:`runs`: those the search used)
        self.interrupted = False
        #: every task run so far, by task: its metrics (a task is never run twice)
        self.results: dict[RunTask, dict[str, Any] | None] = {}
        #: every task the search used (in order), with the batch that first used it (:meth:`kind`), and each
        #: run's share of its batch's wall seconds
        self.used: dict[RunTask, str] = {}
        self.wall: dict[RunTask, float] = {}
        self.cycle_seconds: dict[str | None, float] = {c.path: c.seconds for c in self.cycles}
        #: the perturbed twins of the robustness check: (name, VehicleParams changes)
        self.twins: list[tuple[str, tuple[tuple[str, float], ...]]] = list(twins)
        #: the runner's workers: how many candidates :meth:`prefetch` runs beside the guard's runs
        self.workers = max(1, workers)

    def refused(self, values: Values) -> str | None:
        """Why the controller refuses ``values`` (None: it takes them)."""
        try:
            with_values(self.base_control, values)
        except ConfigError as error:
            return str(error)
        return None

    def tasks(self, values: Values, whole: bool, plot: bool = False,
              vehicle: tuple[tuple[str, float], ...] | None = None) -> list[RunTask]:
        """One task per cycle for the candidate ``values`` (on ``vehicle``; None: the twin the search runs on)."""
        vehicle = self.base.vehicle if vehicle is None else vehicle
        out = []
        for c in self.cycles:
            duration = None
            if not whole and c.seconds > self.conf.search_duration_s:
                duration = self.lead_in + self.conf.search_duration_s
            # a cycle the search runs whole is also the guard's whole run: one task (with the plot samples,
            # which cost nothing beside the run), so the guard never runs it a second time
            out.append(dataclasses.replace(self.base, cycle=c.path, duration=duration,
                                           plot=plot or duration is None, vehicle=vehicle,
                                           control=tuple(sorted(values.items()))))
        return out

    def check_tasks(self, values: Values, vehicle: tuple[tuple[str, float], ...] | None = None) -> list[RunTask]:
        """One task per check scenario (whole, its own profile) for the candidate ``values`` (``vehicle`` as in
        :meth:`tasks`)."""
        vehicle = self.base.vehicle if vehicle is None else vehicle
        return [dataclasses.replace(self.base, scenario=c.path, cycle=None, duration=None, vehicle=vehicle,
                                    control=tuple(sorted(values.items()))) for c in self.checks]

    def check_runs(self, values: Values) -> dict[str, dict[str, Any] | None]:
        """The check scenarios' runs of ``values`` on the twin (run once, then remembered)."""
        key = tuple(sorted(values.items()))
        if key not in self.checked:
            results = self.execute(self.check_tasks(values), "tune-check-scenarios")
            self.checked[key] = dict(zip((c.name for c in self.checks), results))
        return self.checked[key]

    def whole_runs(self, values: Values) -> list[dict[str, Any] | None]:
        """The cost's cycles run whole with ``values`` on the twin, with plot samples (run once, then remembered)."""
        key = tuple(sorted(values.items()))
        if key not in self.whole:
            self.whole[key] = self.execute(self.tasks(values, whole=True, plot=True), "tune-whole-cycles")
        return self.whole[key]

    def guard(self, values: Values) -> list[str]:
        """The checks of the check scenarios ``values`` fails that the start passes, and with
        :attr:`TuneConf.check_whole_cycles` the goals it misses on the whole cycles that the start meets (empty:
        the move may be taken).

        The first call is the start's: it sets what the later ones are compared with.
        """
        if not self.checks and not self.conf.check_whole_cycles:
            return []
        failures = check_failures(self.check_runs(values)) if self.checks else set()
        if self.conf.check_whole_cycles:
            for c, m in zip(self.cycles, self.whole_runs(values)):
                failures.update(f"{c.name} whole: {miss}" for miss in goal_misses(m, self.conf))
        if self.allowed_failures is None:
            self.allowed_failures = failures
        return sorted(failures - self.allowed_failures)

    def execute(self, tasks: Sequence[RunTask], name: str, use: bool = True) -> list[dict[str, Any] | None]:
        """Run ``tasks``; each one's metrics, or None when it crashed (a one-line error logged).

        A task already run (:meth:`prefetch`, or an earlier call) is not run again: every result is kept by its
        task. The tasks that run are submitted longest first, so the last short ones fill the other workers
        while a whole cycle finishes. ``use``: the search uses these results (:attr:`used`; the prefetch's
        are used when a later call asks for them).
        """
        missing: list[RunTask] = []
        for task in tasks:
            if task not in self.results and task not in missing:
                missing.append(task)
        if missing:
            missing.sort(key=self.length, reverse=True)
            started = time.perf_counter()
            outcome = self.run(run_task, list(missing), name, self.progress)
            self.ran += len(missing)
            total = sum(self.length(t) for t in missing) or 1.0
            wall = time.perf_counter() - started
            for task in missing:
                self.wall[task] = wall * self.length(task) / total
            if outcome.interrupted:
                self.interrupted = True
                raise KeyboardInterrupt
            for task, o in zip(missing, outcome.outcomes):
                value = o.value if o.error is None else {"error": o.error}
                if value.get("error"):
                    log.warning("run %s: %s", task.cycle or "scenario profile", value["error"])
                self.results[task] = value
        if use:
            for task in tasks:
                self.used.setdefault(task, name)
        return [self.results[task] for task in tasks]

    @property
    def runs(self) -> int:
        """The bench runs the search used (the same whichever runner ran them, and however far ahead)."""
        return len(self.used)

    @property
    def work(self) -> dict[str, dict[str, float]]:
        """The runs the search used, by kind (:meth:`kind`): runs and simulated seconds (each run's own
        ``sim_seconds``; deterministic), and the wall seconds of the batches they ran in, shared out by the
        expected simulated seconds (not deterministic)."""
        out: dict[str, dict[str, float]] = {}
        for task in self.used:
            row = out.setdefault(self.kind(task), {"runs": 0, "sim_s": 0.0, "wall_s": 0.0})
            row["runs"] += 1
            simulated = (self.results.get(task) or {}).get("sim_seconds")
            row["sim_s"] += simulated if isinstance(simulated, (int, float)) else self.length(task)
            row["wall_s"] += self.wall.get(task, 0.0)
        return out

    def unused(self) -> tuple[int, float]:
        """The runs made ahead that the search never asked for: (runs, wall seconds)."""
        tasks = [t for t in self.results if t not in self.used]
        return len(tasks), sum(self.wall.get(t, 0.0) for t in tasks)

    def length(self, task: RunTask) -> float:
        """A task's simulated seconds (expected; a check scenario: the search's duration)."""
        if task.duration is not None:
            return task.duration
        if task.scenario != self.base.scenario:
            return self.conf.search_duration_s
        return self.cycle_seconds.get(task.cycle, self.conf.search_duration_s)

    def kind(self, task: RunTask) -> str:
        """Which part of the work a task is (:attr:`work`): the search's candidates (first used by
        :meth:`costs`; a cycle no longer than the search's duration runs whole there), the cost's cycles
        whole (the guard, the before/after table, the robustness check), the check scenarios; on a perturbed
        twin or the twin itself."""
        if task.scenario != self.base.scenario:
            kind = "check scenarios"
        elif self.used.get(task) == SEARCH_BATCH:
            kind = "search (the candidates' runs)"
        else:
            kind = "whole cycles"
        return kind + (", perturbed twin" if task.vehicle else "")

    def guard_tasks(self, values: Values) -> list[RunTask]:
        """The runs :meth:`guard` needs for ``values``."""
        out = self.check_tasks(values) if self.checks else []
        if self.conf.check_whole_cycles:
            out += self.tasks(values, whole=True, plot=True)
        return out

    def final_tasks(self, start: Values, best: Values) -> list[RunTask]:
        """The runs of the before/after table and the robustness check (:func:`tune`): the cycles whole and the
        check scenarios of ``start`` and ``best`` on the twin itself, then of ``best`` on each perturbed twin."""
        out: list[RunTask] = []
        for values in (start, best):
            out += self.tasks(values, whole=True, plot=True, vehicle=())
        for values in (start, best):
            out += self.check_tasks(values, vehicle=())
        for _, changes in self.twins:
            out += self.tasks(best, whole=True, plot=True, vehicle=changes) + self.check_tasks(best, vehicle=changes)
        return out

    def prefetch(self, guard: Values | None, candidates: Sequence[Values] = (),
                 final: tuple[Values, Values] | None = None) -> None:
        """Run ahead, in one batch: the guard's runs of ``guard``, as many of ``candidates`` (the next round's,
        should the guard take the move) as fill the other workers while the guard's longest run finishes, and
        the :meth:`final_tasks` of ``final`` ((start, best)).

        The search waits for the guard's whole cycles anyway (one UDDS whole is as long as 3-4 candidates);
        the candidates keep the other workers busy meanwhile, and no more of them run than that, so a move
        the guard refuses, or a search that stops there, loses little. Nothing it runs changes a result (a
        run is a function of its task).
        """
        tasks = self.guard_tasks(guard) if guard is not None else []
        tasks = [t for t in tasks if t not in self.results]
        if final is not None:
            tasks += self.final_tasks(*final)
        lengths = sorted((self.length(t) for t in tasks), reverse=True)
        # what the other workers can run while the longest guard run goes on
        gap = (self.workers - 1) * lengths[0] - sum(lengths[1:]) if lengths else 0.0
        for values in candidates:
            if gap <= 0:
                break
            key = tuple(sorted(values.items()))
            if key in self.known or self.refused(values) is not None:
                continue
            more = self.tasks(values, whole=False)
            tasks += more
            gap -= sum(self.length(t) for t in more)
        self.execute(tasks, "tune-ahead", use=False)

    def meets_with_margin(self, values: Values) -> bool:
        """Whether ``values`` meets every goal on the cost's cycles whole (on the twin the search runs on) with
        :attr:`TuneConf.early_stop_margin` to spare, and its check scenarios fail nothing the start passes
        (:meth:`guard` ran both)."""
        margin = self.conf.early_stop_margin
        if not self.conf.early_stop or not self.conf.check_whole_cycles:
            return False
        tight = dataclasses.replace(self.conf, rmse_kmh_max=self.conf.rmse_kmh_max * (1.0 - margin),
                                    switches_per_min_max=self.conf.switches_per_min_max * (1.0 - margin))
        return not any(goal_misses(m, tight) for m in self.whole_runs(values)) and not self.guard(values)

    def limit_switches_to(self, values: Values) -> None:
        """Take the pedal-switch limit of each cycle from the runs of ``values`` where they are above the goal.

        The shortened cycles can have more pedal switches per minute than the whole ones (their launches
        and stops are closer together): where the start is above the goal there, its figure is the limit
        instead, so the search neither trades RMSE for switches the whole cycle never had nor makes them
        worse. (The goal itself is judged on the whole cycles.)
        """
        runs = self.known.get(tuple(sorted(values.items()))) or []
        self.switch_limits = [max(self.conf.switches_per_min_max, (m or {}).get("pedal_switches_per_min") or 0.0)
                              for m in runs] or None

    def cost(self, values: Values) -> Cost:
        """The cost of a candidate already run (:meth:`costs`)."""
        runs = self.known[tuple(sorted(values.items()))]
        return WORST if runs is None else cost_of(runs, self.conf, self.switch_limits)

    def costs(self, candidates: Sequence[Values]) -> list[Cost]:
        """The cost of each candidate on the search's shortened cycles (each candidate run once)."""
        todo: list[tuple[tuple[tuple[str, Any], ...], list[RunTask]]] = []
        for values in candidates:
            key = tuple(sorted(values.items()))
            if key in self.known or any(key == k for k, _ in todo):
                continue
            if self.refused(values) is not None:
                self.known[key] = None
            else:
                todo.append((key, self.tasks(values, whole=False)))
        results = self.execute([t for _, ts in todo for t in ts], SEARCH_BATCH)
        at = 0
        for key, ts in todo:
            self.known[key] = results[at:at + len(ts)]
            at += len(ts)
        return [self.cost(values) for values in candidates]


def moves_from(best: Values, conf: TuneConf, step: float) -> list[Move]:
    """A round's candidates from ``best``: every key one ``step`` up and down, in key order."""
    return [(key, value, {**best, key: value}) for key in conf.keys for value in neighbours(key, best[key], step)]


def round_moves(best: Values, before: Values | None, conf: TuneConf, step: float) -> tuple[list[Move], list[Move]]:
    """A round's candidates from ``best`` (:func:`moves_from`), split into those tried first and the ways back:
    the moves that set a key the last move changed (from ``before``; None: the last round took no move) back
    to its value before it.

    A key the last move improved seldom improves by going straight back, so its way back is tried only
    when nothing else improves (:func:`search`): a round that takes no move has tried every move.
    """
    moves = moves_from(best, conf, step)
    if before is None:
        return moves, []
    # values are kept to 4 significant digits (_round), so the way back may miss the old value by one unit in
    # the last digit (0.07812 / 1.6 * 1.6 = 0.07811); a step is at least 1 % (TuneConf.step_factor)
    back = [m for m in moves if before[m[0]] != best[m[0]] and math.isclose(m[1], before[m[0]], rel_tol=1e-3)]
    return [m for m in moves if m not in back], back


def search(start: Values, evaluator: Evaluator, conf: TuneConf, say: Say = lambda text: None
           ) -> tuple[Values, Cost, Cost, list[Round]]:
    """The coordinate search from ``start`` (see the module docstring): (best, start's cost, best's cost, rounds).

    Before each guard the evaluator runs ahead (:meth:`Evaluator.prefetch`): the guard's runs together with
    the next round's first candidates from the move (or, in the last round, the final runs with it as the
    best), which the search needs next whenever the guard takes the move. The moves taken are the same
    either way.
    """
    best = dict(start)
    step = conf.step_factor
    evaluator.costs([best])
    evaluator.prefetch(best, [m[2] for m in round_moves(best, None, conf, step)[0]] if conf.rounds else [],
                       None if conf.rounds else (start, best))
    evaluator.limit_switches_to(best)
    start_cost = evaluator.cost(best)
    evaluator.guard(best)  # the start's: what every move is compared with
    allowed = sorted(getattr(evaluator, "allowed_failures", None) or ())
    say(f"start: {start_cost.describe()}" + (f"; it already fails {', '.join(allowed)} (a move may too)" if allowed
                                            else ""))
    state = _SearchState(evaluator, conf, start, say, best, start_cost, step)
    rounds: list[Round] = []
    for index in range(1, conf.rounds + 1):
        record = state.play_round(index)
        rounds.append(record)
        if record.improved and index < conf.rounds and evaluator.meets_with_margin(state.best):
            record.stopped = True
            say(f"stopped after round {index}: the goals are met on the cycles whole with "
                f"{conf.early_stop_margin:.0%} to spare (tune.early_stop)")
            break
    return state.best, start_cost, state.best_cost, rounds


@dataclass
class _SearchState:
    """What :func:`search` carries from round to round: the best candidate so far, its cost, the step, and
    the best before the last move taken (whose ways back the next round defers)."""

    evaluator: Evaluator
    conf: TuneConf
    start: Values
    say: Say
    best: Values
    best_cost: Cost
    step: float
    #: the best before the last move taken (None: the last round took none)
    before: Values | None = None

    def play_round(self, index: int) -> Round:
        """Round ``index`` (from 1): the moves, then, when none is taken, the ways back; no move taken halves
        the step."""
        moves, back = round_moves(self.best, self.before, self.conf, self.step)
        record = Round(index, self.step, deferred=[{"key": k, "value": v} for k, v, _ in back])
        last = index == self.conf.rounds
        taken = self.take_a_move(moves, record, last)
        if taken is None and back:
            record.deferred_tried = True
            taken = self.take_a_move(back, record, last)
        if taken is None:
            self.step = math.sqrt(self.step)
            self.before = None
        else:
            self.before, (self.best, self.best_cost) = self.best, taken
            record.improved = True
        record.best, record.best_cost = dict(self.best), self.best_cost
        changed = ", ".join(f"{k} {self.start[k]}->{v}" for k, v in self.best.items() if self.start[k] != v)
        tried = len(moves) + (len(back) if record.deferred_tried else 0)
        deferred = "" if not back else (f", {len(back)} way(s) back tried last" if record.deferred_tried
                                        else f", {len(back)} way(s) back left out")
        self.say(f"round {index}/{self.conf.rounds} (step x{record.step:.3g}, {tried} candidates{deferred}): "
                 f"{self.best_cost.describe()}; changed: {changed or 'none'}")
        return record

    def take_a_move(self, moves: Sequence[Move], record: Round, last: bool) -> tuple[Values, Cost] | None:
        """Run ``moves`` and take the best improving one that the guard lets through (:meth:`improving`
        gives the order): (the new best, its cost), or None. ``last``: the last round (the final runs go
        ahead instead of the next round's candidates)."""
        for new_cost, key, value, new in self.improving(moves, record):
            ahead = [] if last else [m[2] for m in round_moves(new, self.best, self.conf, self.step)[0]]
            self.evaluator.prefetch(new, ahead, (self.start, new) if last else None)
            failed = self.evaluator.guard(new)
            if not failed:
                return new, new_cost
            record.guarded.append({"key": key, "value": value, "failed": failed})
            self.say(f"  {key} {value}: improves the cost but fails {', '.join(failed)}: passed over")
        return None

    def improving(self, moves: Sequence[Move], record: Round) -> list[tuple[Cost, str, Any, Values]]:
        """The moves of ``moves`` that improve on the best, each with its cost, in the order they are offered
        to the guard: the cheapest first (ties: the first in ``moves``), and before them the combined move of
        every improving key's best value when it is cheaper still. Every candidate run goes in ``record``."""
        costs = self.evaluator.costs([m[2] for m in moves])
        record.tried += [{"key": k, "value": v, "cost": c} for (k, v, _), c in zip(moves, costs)]
        improving = sorted((c, i) for i, c in enumerate(costs) if c < self.best_cost)
        order: list[tuple[Cost, str, Any, Values]] = [(c, *moves[i]) for c, i in improving]
        first: dict[str, int] = {}  # each improving key's cheapest move
        for _, i in improving:
            first.setdefault(moves[i][0], i)
        if len(first) > 1:
            combined = {**self.best, **{moves[i][0]: moves[i][1] for i in first.values()}}
            combined_cost = self.evaluator.costs([combined])[0]
            record.tried.append({"key": "+".join(first), "value": None, "cost": combined_cost})
            if combined_cost < order[0][0]:
                order.insert(0, (combined_cost, "+".join(first), None, combined))
        return order


def cycle_list(conf: TuneConf) -> list[Cycle]:
    """The cost's cycles: ``urban`` is the urban scenario's own profile, the rest bundled names or CSV paths.

    :raises ConfigError: a cycle that is neither bundled nor a readable CSV.
    """
    from dbw_bridge.data import find_cycle
    from dbw_bridge.sim.planner import load_profile

    out = []
    for name in conf.cycles:
        if name == "urban":
            profile = load_profile("urban")
            out.append(Cycle("urban", None, float(profile.duration), _top_speed(profile)))
            continue
        path = find_cycle(name, "tune.cycles")
        if not path.is_file():
            raise ConfigError(f"tune.cycles: {path}: no such file")
        try:
            profile = load_profile(path)
        except (ValueError, OSError) as error:
            raise ConfigError(f"tune.cycles: {path}: {error}") from None
        out.append(Cycle(Path(name).stem if path.suffix else name, str(path.resolve()), float(profile.duration),
                         _top_speed(profile)))
    if len({c.name for c in out}) != len(out):
        raise ConfigError(f"tune.cycles: two cycles have the same name: {[c.name for c in out]}")
    return out


def _top_speed(profile: Any) -> float:
    return round(max((abs(v) for v in profile.signed_speeds), default=0.0), 3)


def check_list(conf: TuneConf) -> list[Check]:
    """The check scenarios, resolved (bundled names or paths).

    :raises ConfigError: a scenario that is neither bundled nor a readable scenario file.
    """
    from dbw_bridge.data import find_scenario
    from dbw_bridge.sim.scenario import load_scenario

    out = []
    for name in conf.check_scenarios:
        path = Path(find_scenario(name, "tune.check_scenarios")).resolve()
        scenario = load_scenario(path)
        out.append(Check(scenario.name, str(path)))
    if len({c.name for c in out}) != len(out):
        raise ConfigError(f"tune.check_scenarios: two scenarios have the same name: {[c.name for c in out]}")
    return out


def tune(vehicle_file: str | Path, config_path: str | Path, conf: TuneConf, run: Runner,
         say: Say = lambda text: None, progress: Any = None, scenario: str | Path | None = None,
         workers: int = 2) -> TuneResult:
    """Tune the controller of ``config_path`` on the twin ``vehicle_file`` (see the module docstring);
    ``workers``: the runner's (how far the search runs ahead, :meth:`Evaluator.prefetch`).

    :raises ConfigError: a bad twin, config, scenario or cycle (before anything runs).
    :raises KeyboardInterrupt: interrupted (the runner cancelled the unfinished runs).
    """
    from dbw_bridge.config import load_config
    from dbw_bridge.data import find_scenario
    from dbw_bridge.sim.scenario import load_scenario
    from dbw_bridge.sim.twin import bridge_config, load_vehicle

    twin = load_vehicle(vehicle_file)
    base_config: BridgeConfig = load_config(config_path)
    table = bridge_config(base_config, twin).calibration
    max_speed = base_config.control.vehicle_max_speed
    table_short = (table.max_speed, max_speed) if table is not None and table.max_speed < max_speed else None
    scenario_path = Path(find_scenario(scenario if scenario is not None else "urban", "--scenario")).resolve()
    base_scenario = load_scenario(scenario_path)
    cycles = cycle_list(conf)
    checks = check_list(conf)
    start = {key: get_key(base_config.control, key) for key in conf.keys}
    twins = perturbed_twins(twin.params, twin.uncertainty, conf.perturbation_sigmas)
    # the search on the harder corner: the goals are to hold on every perturbed twin, and the harder one
    # binds (it is first)
    search_vehicle = twins[0][1] if twins and conf.search_on_harder_twin else ()
    base = RunTask(str(scenario_path), None, None, str(Path(base_config.source).resolve()),
                   str(Path(vehicle_file).resolve()), vehicle=search_vehicle)
    evaluator = Evaluator(run, base, base_config.control, cycles, conf, base_scenario.start_of_profile, progress,
                          checks, twins, workers)
    say(f"tuning {len(conf.keys)} keys on {twin.name}, cycles {', '.join(c.name for c in cycles)} "
        f"(the search runs the first {conf.search_duration_s:g} s of each), {conf.rounds} round(s)"
        + (f"; every move checked on {', '.join(c.name for c in checks)}" if checks else "")
        + (f"; the search runs on the perturbed twin {twins[0][0]}" if search_vehicle else ""))
    best, start_cost, best_cost, rounds = search(start, evaluator, conf, say)

    say(f"checking: before and after on the whole cycles, and on {len(twins)} perturbed twins")
    final = evaluator.final_tasks(start, best)
    results = evaluator.execute(final, "tune-check")
    n, k = len(cycles), len(checks)
    names = [c.name for c in cycles]
    check_names = [c.name for c in checks]
    before, after = dict(zip(names, results[:n])), dict(zip(names, results[n:2 * n]))
    checks_before = dict(zip(check_names, results[2 * n:2 * n + k]))
    checks_after = dict(zip(check_names, results[2 * n + k:2 * n + 2 * k]))
    results = results[2 * n + 2 * k:]
    robustness = []
    for j, (name, changes) in enumerate(twins):
        at = j * (n + k)
        runs = dict(zip(names, results[at:at + n]))
        check_runs = dict(zip(check_names, results[at + n:at + n + k]))
        robustness.append({"name": name, "changes": dict(changes), "runs": runs,
                           "misses": {c: goal_misses(m, conf) for c, m in runs.items()}, "checks": check_runs,
                           "check_failures": sorted(check_failures(check_runs) - check_failures(checks_before))})
    work = evaluator.work
    unused, unused_wall = evaluator.unused()
    say(f"work: {evaluator.runs} bench runs used; " + "; ".join(
        f"{kind} {w['runs']:.0f} runs, {w['sim_s']:.0f} s simulated, about {w['wall_s']:.0f} s wall"
        for kind, w in work.items()) + f"; run ahead and not used: {unused} runs, about {unused_wall:.0f} s wall")
    return TuneResult(conf, cycles, start, best, start_cost, best_cost, rounds, evaluator.runs,
                      before, after, robustness, checks=checks, checks_before=checks_before,
                      checks_after=checks_after, table_short=table_short,
                      work={kind: {"runs": w["runs"], "sim_s": w["sim_s"]} for kind, w in work.items()},
                      searched_on=twins[0][0] if search_vehicle else "the twin")

