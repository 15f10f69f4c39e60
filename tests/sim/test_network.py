"""SimNetwork: virtual time, delivery rules, wake-ups, determinism, node loading."""

from __future__ import annotations

import can
import pytest

from dbw_bridge.sim.faults import Drop
from dbw_bridge.sim.network import SimNetwork, load_node_class, periodic_wakeup


class Ticker:
    """Sends one frame with its own id every ``period`` (or every tick without one); records what it hears."""

    def __init__(self, frame_id: int, period: float | None = None) -> None:
        self.frame_id = frame_id
        self.period = period
        self.polls: list[float] = []
        self.heard: list[tuple[float, int, bytes]] = []
        self.started_at: float | None = None
        if period is not None:
            self.next_wakeup = lambda now: periodic_wakeup(now, period)

    def start(self, now: float) -> None:
        self.started_at = now

    def on_frame(self, msg: can.Message, now: float) -> None:
        self.heard.append((now, msg.arbitration_id, bytes(msg.data)))

    def poll(self, now: float):
        self.polls.append(now)
        n = len(self.polls)
        return [can.Message(arbitration_id=self.frame_id, data=n.to_bytes(2, "little"), is_extended_id=False)]


def test_every_node_hears_the_others_but_never_itself():
    a, b, c = Ticker(0x1, 0.01), Ticker(0x2, 0.01), Ticker(0x3, 0.01)
    net = SimNetwork({"a": a, "b": b, "c": c})
    net.run(0.05)
    for node in (a, b, c):
        ids = {fid for _, fid, _ in node.heard}
        assert node.frame_id not in ids
        assert ids == {0x1, 0x2, 0x3} - {node.frame_id}
        assert node.started_at == 0.0
    # 6 polls each (t = 0, 10, ..., 50 ms), each heard by two others.
    assert [len(n.polls) for n in (a, b, c)] == [6, 6, 6]
    assert net.frames_delivered == 18


def test_wakeups_and_every_tick_polling():
    slow, fast = Ticker(0x10, 0.02), Ticker(0x11)
    net = SimNetwork({"slow": slow, "fast": fast}, step_s=0.001)
    net.run(0.1)
    assert slow.polls == pytest.approx([0.02 * k for k in range(6)])
    assert len(fast.polls) == 101  # every millisecond, 0..100 ms inclusive
    assert net.now == pytest.approx(0.1)


def test_step_advances_one_tick():
    node = Ticker(0x1)
    net = SimNetwork({"n": node}, step_s=0.005)
    net.step()
    net.step()
    assert node.polls == pytest.approx([0.0, 0.005])


def test_taps_see_delivered_frames_with_timestamps():
    seen = []
    extra = []
    net = SimNetwork({"a": Ticker(0x1, 0.01), "b": Ticker(0x2, 0.01)},
                     taps=[lambda s, m, t: seen.append((s, m.arbitration_id, m.timestamp, t))])
    net.run(0.01, on_frame=lambda s, m, t: extra.append(t))
    assert seen == [("a", 1, 0.0, 0.0), ("b", 2, 0.0, 0.0), ("a", 1, 0.01, 0.01), ("b", 2, 0.01, 0.01)]
    assert len(extra) == 4
    net.run(0.02)
    assert len(extra) == 4  # the run's own tap is gone afterwards


def _record(seed: int) -> list[tuple[float, str, int, bytes]]:
    frames = []
    net = SimNetwork({"a": Ticker(0x1, 0.001), "b": Ticker(0x2, 0.002)},
                     faults=[Drop(probability=0.3, burst_length=2)], seed=seed,
                     taps=[lambda s, m, t: frames.append((t, s, m.arbitration_id, bytes(m.data)))])
    net.run(1.0)
    return frames


def test_same_seed_gives_identical_frame_sequence():
    first, second = _record(7), _record(7)
    assert first == second
    assert len(first) < 1001 + 501  # some were dropped
    assert _record(8) != first


def test_bad_arguments():
    with pytest.raises(ValueError, match="step_s"):
        SimNetwork({"a": Ticker(1)}, step_s=0)
    with pytest.raises(ValueError, match="at least one node"):
        SimNetwork({})


def test_load_node_class_finds_a_node():
    cls = load_node_class("dbw_bridge.sim.vehicle:SimVehicle")
    assert cls.__name__ == "SimVehicle"
    assert load_node_class("test_network:Ticker") is Ticker


@pytest.mark.parametrize("path, message", [
    ("no_colon_here", "expected 'package.module:ClassName'"),
    ("dbw_bridge.sim.nonexistent:Node", "cannot import module"),
    ("dbw_bridge.sim.vehicle:Missing", "has no attribute 'Missing'"),
    ("dbw_bridge.sim.network:periodic_wakeup", "is not a class"),
    ("dbw_bridge.sim.faults:Drop", "not a Node, missing method"),
])
def test_load_node_class_errors(path, message):
    with pytest.raises(ValueError, match=message):
        load_node_class(path)
