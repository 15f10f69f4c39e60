"""The ways back of the last move: left out of a round, tried only when nothing else improves."""

from __future__ import annotations

from dbw_bridge.tune.conf import TuneConf
from dbw_bridge.tune.cost import Cost
from dbw_bridge.tune.search import round_moves, search

A, B, C = "high_speed_pid_conf.kp", "max_jerk", "station_pid_conf.kp"
KEYS = (A, B, C)
START = {A: 1.0, B: 2.0, C: 0.5}
MOVED = {A: 2.0, B: 4.0, C: 1.0}  # every key one step (x2) up


def _cost(rmse: float) -> Cost:
    return Cost(0, 0.0, 0.0, round(rmse / 0.001), 3.0, 0.5, rmse)


class TableEvaluator:
    """Costs from a table (anything else: 1 km/h), every candidate asked for recorded in order."""

    def __init__(self, table: dict[tuple[float, ...], float]) -> None:
        self.table = table
        self.asked: list[tuple[float, ...]] = []

    def meets_with_margin(self, values):
        return False

    def limit_switches_to(self, values):
        pass

    def prefetch(self, guard, candidates=(), final=None):
        pass

    def guard(self, values):
        return []

    def cost(self, values):
        return self.costs([values])[0]

    def costs(self, candidates):
        out = []
        for c in candidates:
            point = tuple(c[k] for k in KEYS)
            self.asked.append(point)
            out.append(_cost(self.table.get(point, 1.0)))
        return out


def test_the_ways_back_are_the_moves_that_set_a_key_the_last_move_changed_back():
    conf = TuneConf(keys=KEYS, step_factor=2.0)
    first, back = round_moves(MOVED, START, conf, 2.0)
    assert [(k, v) for k, v, _ in back] == [(A, 1.0), (B, 2.0), (C, 0.5)]
    assert [(k, v) for k, v, _ in first] == [(A, 4.0), (B, 8.0), (C, 2.0)]
    assert all(values == {**MOVED, k: v} for k, v, values in first + back)
    # a key the last move left alone keeps both moves; no last move: every move comes first
    first, back = round_moves(MOVED, {**START, C: 1.0}, conf, 2.0)
    assert [(k, v) for k, v, _ in back] == [(A, 1.0), (B, 2.0)] and (C, 0.5) in [(k, v) for k, v, _ in first]
    first, back = round_moves(MOVED, None, conf, 2.0)
    assert back == [] and len(first) == 6


def _round_one() -> dict[tuple[float, ...], float]:
    """From START, each key up alone improves, all three together more: the combined move to MOVED wins."""
    return {(1.0, 2.0, 0.5): 0.50, (2.0, 2.0, 0.5): 0.45, (1.0, 4.0, 0.5): 0.45, (1.0, 2.0, 1.0): 0.45,
            (2.0, 4.0, 1.0): 0.30}


def test_a_round_that_improves_without_them_never_runs_the_ways_back():
    table = {**_round_one(), (4.0, 4.0, 1.0): 0.20}  # after the move, A further up improves
    fake = TableEvaluator(table)
    best, _, best_cost, rounds = search(START, fake, TuneConf(keys=KEYS, rounds=2, step_factor=2.0))
    assert rounds[0].best == MOVED
    assert best == {**MOVED, A: 4.0} and best_cost.rmse_kmh == 0.20
    assert rounds[1].improved and not rounds[1].deferred_tried
    assert [(d["key"], d["value"]) for d in rounds[1].deferred] == [(A, 1.0), (B, 2.0), (C, 0.5)]
    for way_back in ((1.0, 4.0, 1.0), (2.0, 2.0, 1.0), (2.0, 4.0, 0.5)):
        assert way_back not in fake.asked  # never run
    assert len(rounds[1].tried) == 3  # the three moves further on, not the ways back


def test_when_nothing_else_improves_the_ways_back_are_tried_before_the_step_shrinks():
    # after the combined move, going further loses everywhere, but B alone back to 2.0 wins
    table = {**_round_one(), (2.0, 2.0, 1.0): 0.25}
    fake = TableEvaluator(table)
    best, _, best_cost, rounds = search(START, fake, TuneConf(keys=KEYS, rounds=2, step_factor=2.0))
    second = rounds[1]
    assert second.deferred_tried and second.improved and second.step == 2.0
    assert best == {A: 2.0, B: 2.0, C: 1.0} and best_cost.rmse_kmh == 0.25
    asked = fake.asked[fake.asked.index((4.0, 4.0, 1.0)):]
    further = {(4.0, 4.0, 1.0), (2.0, 8.0, 1.0), (2.0, 4.0, 2.0)}
    assert set(asked[:3]) == further  # the moves further on first, then the ways back
    assert (2.0, 2.0, 1.0) in asked[3:]


def test_a_round_where_not_even_the_ways_back_improve_shrinks_the_step_and_then_tries_everything():
    fake = TableEvaluator(_round_one())  # MOVED is the optimum on the x2 grid
    _, _, best_cost, rounds = search(START, fake, TuneConf(keys=KEYS, rounds=3, step_factor=2.0))
    assert best_cost.rmse_kmh == 0.30
    assert rounds[1].deferred_tried and not rounds[1].improved
    assert [r.step for r in rounds] == [2.0, 2.0, 2.0 ** 0.5]
    assert rounds[2].deferred == []  # no move last round: nothing left out
    assert len(rounds[2].tried) == 6
