"""A cycle the search runs whole is the guard's whole run too: it is run once."""

from __future__ import annotations

from dbw_bridge.control.conf import LonControllerConf
from dbw_bridge.tune.conf import TuneConf
from dbw_bridge.tune.runs import RunTask
from dbw_bridge.tune.search import Cycle, Evaluator
from tune_helpers import TaskRun


def test_the_guard_reuses_the_search_run_of_a_cycle_shorter_than_the_search_duration():
    ran: list[tuple[str | None, float | None, bool]] = []

    def run(fn, tasks, name, progress=None):
        ran.extend((t.cycle, t.duration, t.plot) for t in tasks)
        return TaskRun([{"error": None, "speed_rmse_kmh": 0.2, "band_violation_s": 0.0, "overlap_cycles": 0,
                          "pedal_switches_per_min": 3.0, "sim_seconds": 150.0 if t.cycle == "urban.csv" else 1370.0,
                          "plot": {"t": [0.0]} if t.plot else None} for t in tasks])

    cycles = [Cycle("urban", "urban.csv", 150.0), Cycle("udds", "udds.csv", 1370.0)]
    ev = Evaluator(run, RunTask("s", None, None, "c", "v"), LonControllerConf(), cycles,
                   TuneConf(keys=("max_jerk",), check_scenarios=()), 5.0)
    ev.costs([{"max_jerk": 4.0}])
    assert ran == [("udds.csv", 205.0, False), ("urban.csv", None, True)]  # urban whole, with its samples
    assert ev.guard({"max_jerk": 4.0}) == []
    assert ran[2:] == [("udds.csv", None, True)]  # only the cycle the search shortened runs again
    assert ev.whole_runs({"max_jerk": 4.0})[0]["plot"] == {"t": [0.0]}
    work = ev.work
    assert work["search (the candidates' runs)"]["runs"] == 2 and work["whole cycles"]["runs"] == 1
