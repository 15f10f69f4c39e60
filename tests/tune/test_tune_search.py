"""The search without the bench: its steps, its moves, its order, and the perturbed twins."""

from __future__ import annotations

import math

import pytest

from dbw_bridge.control.conf import LonControllerConf
from dbw_bridge.errors import ConfigError
from dbw_bridge.sim.vehicle_model import VehicleParams
from dbw_bridge.tune.conf import SEARCHABLE, TuneConf, get_key, nested, with_values
from dbw_bridge.tune.cost import WORST, Cost
from dbw_bridge.tune.runs import perturbed_twins
from dbw_bridge.tune.search import neighbours, search
from tune_helpers import TaskRun


def test_neighbours_step_by_the_factor_within_the_range_and_flip_switches():
    assert neighbours("high_speed_pid_conf.kp", 1.5, 2.0) == [3.0, 0.75]
    assert neighbours("high_speed_pid_conf.kp", 6.0, 2.0) == [8.0, 3.0]  # clamped at the range's top
    assert neighbours("high_speed_pid_conf.kp", 8.0, 2.0) == [4.0]  # already at the top: one move
    assert neighbours("min_jerk", -5.0, 2.0) == [-10.0, -2.5]
    assert neighbours("max_jerk", 4.0, 1.6) == [6.4, 2.5]
    assert neighbours("enable_speed_station_preview", False, 2.0) == [True]


def test_neighbours_of_a_key_that_0_turns_off():
    """The delay compensation's lead: off (0) is turned on at its start; below its range it is off again."""
    assert neighbours("feedforward_lead_time", 0.0, 1.6) == [0.25]
    assert neighbours("feedforward_lead_time", 0.25, 1.6) == [0.4, 0.1562]
    assert neighbours("feedforward_lead_time", 0.06, 1.6) == [0.096, 0.0]
    assert neighbours("feedforward_lead_time", 1.2, 1.6) == [1.5, 0.75]  # clamped at the range's top


def test_every_searchable_key_is_a_controller_key_its_default_within_range():
    conf = LonControllerConf()
    for key, r in SEARCHABLE.items():
        value = get_key(conf, key)
        if r.switch:
            assert isinstance(value, bool), key
        elif r.start:  # 0 (off) or within its range, and its start within the controller's range too
            assert value == 0 or r.low <= value <= r.high, key
            assert r.low <= r.start <= r.high, key
            for v in (r.start, r.low, r.high):
                with_values(conf, {key: v})  # values the controller takes
        else:
            assert r.low <= value <= r.high, key


def test_dotted_values_become_a_control_mapping_the_controller_checks():
    assert nested({"a.b": 1, "a.c": 2, "d": 3}) == {"a": {"b": 1, "c": 2}, "d": 3}
    conf = with_values(LonControllerConf(), {"high_speed_pid_conf.kp": 2.5, "max_jerk": 3.0})
    assert conf.high_speed_pid_conf.kp == 2.5 and conf.high_speed_pid_conf.ki == 0.3 and conf.max_jerk == 3.0
    with pytest.raises(ConfigError, match="pedal_switch_hysteresis"):
        with_values(LonControllerConf(), {"pedal_switch_band": 0.04})  # narrower than the hysteresis


def test_tune_conf_refuses_unknown_and_repeated_keys():
    with pytest.raises(ConfigError, match=r"tune\.keys: 'high_speed_pid_conf\.kpp' is not a searchable .*did you mean"):
        TuneConf.from_mapping({"keys": ["high_speed_pid_conf.kpp"]})
    with pytest.raises(ConfigError, match="listed twice"):
        TuneConf.from_mapping({"keys": ["max_jerk", "max_jerk"]})
    with pytest.raises(ConfigError, match=r"tune\.rounds"):
        TuneConf.from_mapping({"rounds": -1})
    with pytest.raises(ConfigError, match=r"tune\.cycle: unknown key \(did you mean 'cycles'\?\)"):
        TuneConf.from_mapping({"cycle": ["udds"]})


class FakeEvaluator:
    """A cost with a known optimum at kp = 3.0, max_jerk = 8.0 (and a refused region), counting calls."""

    def __init__(self, guarded=lambda values: [], good_enough=lambda values: False) -> None:
        self.calls: list[dict] = []
        self.guarded = guarded
        self.guard_calls: list[dict] = []
        self.good_enough = good_enough

    def meets_with_margin(self, values):
        return self.good_enough(values)

    def limit_switches_to(self, values):
        pass

    def prefetch(self, guard, candidates=(), final=None):
        pass

    def guard(self, values):
        self.guard_calls.append(dict(values))
        return self.guarded(values)

    def cost(self, values):
        return self.costs([values])[0]

    def costs(self, candidates):
        out = []
        for c in candidates:
            self.calls.append(dict(c))
            if c["max_jerk"] > 12.0:
                out.append(WORST)
                continue
            rmse = 0.1 + (math.log(c["high_speed_pid_conf.kp"] / 3.0)) ** 2 + (math.log(c["max_jerk"] / 8.0)) ** 2
            out.append(Cost(0, 0.0, 0.0, round(rmse / 0.001), 3.0, 0.5, rmse))
        return out


def test_the_search_improves_every_round_it_can_and_ends_near_the_optimum():
    conf = TuneConf(keys=("high_speed_pid_conf.kp", "max_jerk"), rounds=6, step_factor=2.0)
    fake = FakeEvaluator()
    best, start_cost, best_cost, rounds = search({"high_speed_pid_conf.kp": 0.75, "max_jerk": 2.0}, fake, conf)
    assert best_cost < start_cost
    assert best == {"high_speed_pid_conf.kp": 3.0, "max_jerk": 8.0}
    assert [r.improved for r in rounds][:2] == [True, True]
    costs = [r.best_cost for r in rounds]
    assert costs == sorted(costs, reverse=True)  # never worse
    # the first round moved both keys at once (the combined move beat each alone)
    assert rounds[0].best == {"high_speed_pid_conf.kp": 1.5, "max_jerk": 4.0}


def test_the_search_is_a_pure_function_of_its_costs():
    conf = TuneConf(keys=("high_speed_pid_conf.kp", "max_jerk"), rounds=3, step_factor=1.6)
    runs = []
    for _ in range(2):
        fake = FakeEvaluator()
        runs.append((search({"high_speed_pid_conf.kp": 1.0, "max_jerk": 4.0}, fake, conf)[0], fake.calls))
    assert runs[0] == runs[1]


def test_no_round_improves_when_the_start_is_best_and_the_step_shrinks():
    conf = TuneConf(keys=("high_speed_pid_conf.kp", "max_jerk"), rounds=2, step_factor=4.0)
    best, start_cost, best_cost, rounds = search({"high_speed_pid_conf.kp": 3.0, "max_jerk": 8.0},
                                                 FakeEvaluator(), conf)
    assert best == {"high_speed_pid_conf.kp": 3.0, "max_jerk": 8.0} and best_cost == start_cost
    assert [r.step for r in rounds] == [4.0, 2.0]


def test_a_move_that_fails_a_check_scenario_is_passed_over_for_the_next_best():
    conf = TuneConf(keys=("high_speed_pid_conf.kp", "max_jerk"), rounds=1, step_factor=2.0)
    # a hill start that fails with a higher jerk limit (as a too fast brake release would)
    hills = lambda values: ["hills: band violation time"] if values["max_jerk"] > 4.0 else []  # noqa: E731
    fake = FakeEvaluator(hills)
    best, start_cost, best_cost, rounds = search({"high_speed_pid_conf.kp": 0.75, "max_jerk": 4.0}, fake, conf)
    # unguarded, the combined move (kp 1.5, max_jerk 8) would win; it fails the hills, kp 1.5 alone is next
    assert best == {"high_speed_pid_conf.kp": 1.5, "max_jerk": 4.0} and best_cost < start_cost
    assert [(g["key"], g["value"]) for g in rounds[0].guarded] == [("high_speed_pid_conf.kp+max_jerk", None)]
    assert fake.guard_calls[0] == {"high_speed_pid_conf.kp": 0.75, "max_jerk": 4.0}  # the start's, first
    # nothing passes the guard: the round improves nothing and the step shrinks
    fake = FakeEvaluator(lambda values: [] if values == {"high_speed_pid_conf.kp": 0.75, "max_jerk": 4.0}
                         else ["hills: ran"])
    best, start_cost, best_cost, rounds = search({"high_speed_pid_conf.kp": 0.75, "max_jerk": 4.0}, fake, conf)
    assert best == {"high_speed_pid_conf.kp": 0.75, "max_jerk": 4.0} and best_cost == start_cost
    assert not rounds[0].improved


def test_perturbed_twins_move_each_key_the_way_that_makes_the_car_harder_or_easier():
    p = VehicleParams()
    se = {"throttle_tau_s": 0.002, "brake_dead_time_s": 0.001, "max_drive_force_n": 10.0,
          "throttle_deadzone_pct": 0.05}
    twins = dict(perturbed_twins(p, se, 2.0))
    assert list(twins) == ["harder (2 sigma)", "easier (2 sigma)"]
    assert dict(twins["harder (2 sigma)"]) == {
        "throttle_tau_s": pytest.approx(p.throttle_tau_s + 0.004),
        "brake_dead_time_s": pytest.approx(p.brake_dead_time_s + 0.002),
        "throttle_deadzone_pct": pytest.approx(p.throttle_deadzone_pct + 0.1),
        "max_drive_force_n": pytest.approx(p.max_drive_force_n - 20.0)}
    assert dict(twins["easier (2 sigma)"]) == {
        "throttle_tau_s": pytest.approx(p.throttle_tau_s - 0.004),
        "brake_dead_time_s": pytest.approx(p.brake_dead_time_s - 0.002),
        "throttle_deadzone_pct": pytest.approx(p.throttle_deadzone_pct - 0.1),
        "max_drive_force_n": pytest.approx(p.max_drive_force_n + 20.0)}
    assert perturbed_twins(p, {}, 2.0) == []
    assert dict(perturbed_twins(VehicleParams(brake_deadzone_pct=0.0), {"brake_deadzone_pct": 0.1}, 2.0)
                [1][1]) == {"brake_deadzone_pct": 0.0}  # never below 0


def test_a_move_that_misses_a_goal_on_a_whole_cycle_the_start_meets_is_refused_and_its_runs_reused():
    """The shortened cycles can hide pedal switches of the whole ones: the guard runs the cycles whole (the
    before/after table's runs, remembered) and refuses a move that adds a missed goal there; a goal the start
    already misses (here the RMSE) may stay missed."""
    from dbw_bridge.tune.search import Cycle, Evaluator
    from dbw_bridge.tune.runs import RunTask

    calls = []

    def run(fn, tasks, name, progress=None):
        calls.append((name, len(tasks)))
        out = []
        for t in tasks:
            band = dict(t.control)["pedal_switch_band"]
            out.append({"error": None, "speed_rmse_kmh": 0.3, "band_violation_s": 0.0, "overlap_cycles": 0,
                        "pedal_switches_per_min": 0.6 / band if t.duration is None else 4.0})
        return TaskRun(out)

    conf = TuneConf(keys=("pedal_switch_band",))
    ev = Evaluator(run, RunTask("s", None, None, "c", "v"), LonControllerConf(), [Cycle("udds", "u.csv", 1370.0)],
                   conf, 0.0)
    assert ev.guard({"pedal_switch_band": 0.15}) == []  # the start: 4 switches/min whole, RMSE missed
    assert ev.guard({"pedal_switch_band": 0.12}) == []  # 5/min
    assert ev.guard({"pedal_switch_band": 0.08}) == ["udds whole: pedal switches"]  # 7.5/min
    assert ev.guard({"pedal_switch_band": 0.15}) == []
    assert calls == [("tune-whole-cycles", 1)] * 3  # each candidate's whole cycles once
    assert ev.whole_runs({"pedal_switch_band": 0.12})[0]["pedal_switches_per_min"] == pytest.approx(5.0)
    assert len(calls) == 3
    off = Evaluator(run, RunTask("s", None, None, "c", "v"), LonControllerConf(),
                    [Cycle("udds", "u.csv", 1370.0)], TuneConf(keys=("pedal_switch_band",), check_whole_cycles=False),
                    0.0)
    assert off.guard({"pedal_switch_band": 0.15}) == [] and off.guard({"pedal_switch_band": 0.08}) == []
    assert len(calls) == 3  # nothing run without check scenarios and whole-cycle checks


def test_the_search_stops_after_a_round_whose_best_meets_the_goals_with_margin():
    conf = TuneConf(keys=("high_speed_pid_conf.kp", "max_jerk"), rounds=6, step_factor=2.0)
    fake = FakeEvaluator(good_enough=lambda values: values["high_speed_pid_conf.kp"] >= 1.5)
    best, start_cost, best_cost, rounds = search({"high_speed_pid_conf.kp": 0.75, "max_jerk": 2.0}, fake, conf)
    assert len(rounds) == 1 and rounds[0].stopped and best == {"high_speed_pid_conf.kp": 1.5, "max_jerk": 4.0}


def _goal_runs(rmse, switches):
    return {"error": None, "speed_rmse_kmh": rmse, "band_violation_s": 0.0, "overlap_cycles": 0,
            "pedal_switches_per_min": switches}


def test_meeting_the_goals_with_margin_is_judged_on_the_whole_cycles():
    from dbw_bridge.tune.runs import RunTask
    from dbw_bridge.tune.search import Cycle, Evaluator

    def run(fn, tasks, name, progress=None):
        return TaskRun([_goal_runs(0.3 * dict(t.control)["pedal_switch_band"] / 0.15, 5.0) for t in tasks])

    def evaluator(**conf):
        return Evaluator(run, RunTask("s", None, None, "c", "v"), LonControllerConf(),
                         [Cycle("udds", "u.csv", 1370.0)], TuneConf(keys=("pedal_switch_band",), **conf), 0.0)

    ev = evaluator()
    assert ev.guard({"pedal_switch_band": 0.15}) == []  # the start: RMSE 0.3, missed
    assert not ev.meets_with_margin({"pedal_switch_band": 0.125})  # 0.25: met, without the 5 % margin
    assert ev.meets_with_margin({"pedal_switch_band": 0.1})  # 0.2 km/h, 5 switches/min: with it
    assert not evaluator(early_stop=False).meets_with_margin({"pedal_switch_band": 0.1})
    assert not evaluator(early_stop_margin=0.2).meets_with_margin({"pedal_switch_band": 0.1})  # 5 > 4.8/min


def test_running_ahead_fills_the_other_worker_while_the_whole_cycle_runs_and_never_runs_a_task_twice():
    """The guard's runs go with as many next-round candidates as fit beside its longest run (a 1370 s
    cycle whole against candidates of 200 s: 7 on the second worker, none with one worker), longest first;
    what ran ahead is not run again."""
    from dbw_bridge.tune.runs import RunTask
    from dbw_bridge.tune.search import Cycle, Evaluator

    batches = []

    def run(fn, tasks, name, progress=None):
        batches.append([(t.duration, dict(t.control)["pedal_switch_band"]) for t in tasks])
        return TaskRun([_goal_runs(0.2, 3.0) for _ in tasks])

    candidates = [{"pedal_switch_band": round(0.06 + 0.01 * i, 3)} for i in range(10)]
    for workers, ahead in ((2, 7), (1, 0)):
        batches.clear()
        ev = Evaluator(run, RunTask("s", None, None, "c", "v"), LonControllerConf(),
                       [Cycle("udds", "u.csv", 1370.0)], TuneConf(keys=("pedal_switch_band",)), 0.0,
                       workers=workers)
        ev.prefetch({"pedal_switch_band": 0.15}, candidates)
        assert batches[0][0] == (None, 0.15)  # the whole cycle first
        assert [b for _, b in batches[0][1:]] == [c["pedal_switch_band"] for c in candidates[:ahead]]
        assert all(d == 200.0 for d, _ in batches[0][1:])
        ev.guard({"pedal_switch_band": 0.15})
        ev.costs(candidates)
        assert len(batches) == 2 and len(batches[1]) == 10 - ahead  # only what had not run
        assert ev.runs == ev.ran == 11
