"""The simulated network never hands a node its own frames (a bus does not echo a sender's frames unless
asked): the bridge on it sees no echo and, on a clean drive, no transmit-ID conflict; with a second sender
on its throttle ID, every frame of that node is a conflict (the echo order rule of
dbw_bridge/safety/conflict.py changes neither)."""

from __future__ import annotations

import dataclasses

from dbw_bridge.safety import DbwState
from dbw_bridge.sim.nodes import build_network
from dbw_bridge.sim.scenario import SCENARIO_DIR, load_scenario


def test_the_bridge_on_the_simulated_network_gets_no_echo_and_no_conflict():
    bench = build_network(dataclasses.replace(load_scenario(SCENARIO_DIR / "urban.yaml"), duration=15.0))
    bench.network.run(15.0)
    bridge = bench.bridge_node.bridge
    assert bridge.stats.own_echoes == 0 and bridge.stats.tx_conflicts == 0
    assert bridge.state == DbwState.ENGAGED


def test_a_second_sender_is_a_conflict_with_every_frame():
    scenario = load_scenario(SCENARIO_DIR / "second_sender_engaged.yaml")
    bench = build_network(dataclasses.replace(scenario, duration=21.0))
    bench.network.run(21.0)
    bridge = bench.bridge_node.bridge
    assert bridge.stats.own_echoes == 0
    assert 95 <= bridge.stats.tx_conflicts <= 101  # one every 10 ms from 20 s
    assert bridge.state == DbwState.SAFE_STOP
