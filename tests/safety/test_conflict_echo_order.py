"""Our own echoes come back in the order the bridge sent them, once each: a copy of a frame no newer than one
already echoed is a replay, a transmit-ID conflict (the echo item of docs/safety.md "Limits", closed).

The red team's case: a node replaying the bridge's last engaged throttle frame within 80 ms of a
disengagement was taken as our echo (byte-identical to one of the last 8 frames built). On a shell that
echoes (python-can's ``receive_own_messages``), that frame's own echo came back first, so the replay is
now a conflict at once. What must never become a conflict: every frame echoed once, in order, late, in a
burst, or not at all; frames given back unsent (``Bridge.not_sent``); a counterless output whose frames are
all alike. Driven with the scripted reference car (cantools, bitwise CRC).
"""

from __future__ import annotations

import can
from hypothesis import given, settings
from hypothesis import strategies as st
from reference_car import CYCLE, decode, engaged, load_reference_config

from dbw_bridge.bridge import Bridge
from dbw_bridge.safety import DbwState, Fault
from dbw_bridge.safety.conflict import ECHO_DEPTH, TxConflictMonitor

CONFIG = load_reference_config()
ECHO_AFTER = 0.001  # [s] an echo arrives this long after its cycle's step


def copy(frame: can.Message) -> can.Message:
    """The frame's bytes on its ID, as another node (or our own bus) delivers them."""
    return can.Message(arbitration_id=frame.arbitration_id, is_extended_id=frame.is_extended_id,
                       data=bytes(frame.data))


def echoing(h, cycles: int) -> None:
    """``cycles`` cycles of a shell whose bus echoes every frame it sends, right after the step."""
    for _ in range(cycles):
        for frame in h.run(CYCLE)[0].frames:
            h.bridge.on_frame(copy(frame), h.t + ECHO_AFTER)


def counts(h) -> tuple[int, int]:
    return h.bridge.stats.own_echoes, h.bridge.stats.tx_conflicts


# --- the monitor ------------------------------------------------------------------------------------------


def test_a_match_drops_the_frames_up_to_it_and_only_those():
    m = TxConflictMonitor([0x200], 1.0)
    for k in range(5):
        m.sent(0x200, bytes([k]))
    assert not m.received(0x200, bytes([2]), 0.0)  # our echo of frame 2 (the echoes of 0 and 1 were lost)
    assert list(m.history(0x200)) == [bytes([3]), bytes([4])]
    assert m.received(0x200, bytes([2]), 0.0)  # the same frame again: a replay
    assert m.received(0x200, bytes([0]), 0.0)  # one older than an echo: a replay
    assert m.faulted(0.0)
    assert not m.received(0x200, bytes([3]), 0.5) and not m.received(0x200, bytes([4]), 0.5)
    assert list(m.history(0x200)) == []
    assert m.received(0x200, bytes([4]), 0.6)


def test_frames_alike_are_matched_oldest_first_each_once():
    """A counterless output sends the same bytes every cycle: each echo takes the oldest copy, so late echoes
    of all of them are ours, and one copy more than were sent is a conflict."""
    m = TxConflictMonitor([0x300], 1.0)
    for _ in range(3):
        m.sent(0x300, b"\x00\x10")
    assert not m.received(0x300, b"\x00\x10", 0.0)
    m.sent(0x300, b"\x00\x10")  # built while the other echoes were still on their way
    assert [m.received(0x300, b"\x00\x10", 0.0) for _ in range(3)] == [False, False, False]
    assert m.received(0x300, b"\x00\x10", 0.0)
    assert m.last_id == 0x300


# --- the red team's case and its relatives ------------------------------------------------------------------


def test_a_replay_of_the_last_engaged_throttle_frame_after_a_disengagement_is_a_conflict():
    for built in (1, 4, ECHO_DEPTH - 1):  # within the 80 ms the old window took it as our echo
        h = engaged(Bridge(CONFIG), 36.0)
        h.inputs.TARGET_SPEED = 15.0  # [m/s] faster: the throttle is applied
        echoing(h, 30)
        engaged_frame = h.cycles[-1].by_name("THROTTLE_CMD")
        assert decode(engaged_frame)["THROTTLE_ENABLE"] == 1 and decode(engaged_frame)["THROTTLE_PEDAL_CMD"] > 0
        h.inputs.DISENGAGE_BUTTON = 1  # the driver takes the car back
        echoing(h, built)
        assert h.bridge.state == DbwState.OFF
        echoes, conflicts = counts(h)
        h.bridge.on_frame(copy(engaged_frame), h.t + CYCLE / 2)
        assert counts(h) == (echoes, conflicts + 1), built
        h.inputs.DISENGAGE_BUTTON = 0
        echoing(h, 1)
        assert h.bridge.last_cycle.faults & Fault.TX_CONFLICT and h.bridge.state != DbwState.READY


def test_a_replay_of_one_of_our_last_frames_while_engaged_stops_the_car():
    h = engaged(Bridge(CONFIG), 36.0)
    echoing(h, 10)
    replay = h.cycles[-3].by_name("THROTTLE_CMD")  # two cycles old, well inside the last 8
    h.bridge.on_frame(copy(replay), h.t + CYCLE / 2)
    echoing(h, 1)
    assert h.bridge.state == DbwState.SAFE_STOP and h.bridge.last_cycle.faults & Fault.TX_CONFLICT


def test_without_echoes_a_copy_of_one_of_our_frames_is_ours_once_then_a_conflict():
    """A shell whose bus does not echo: the first copy of one of the last 8 frames cannot be told from a late
    echo (what is left of the limit); a second copy, or a copy of an older frame, is a conflict."""
    h = engaged(Bridge(CONFIG), 36.0)
    older, engaged_frame = h.cycles[-3].by_name("THROTTLE_CMD"), h.cycles[-1].by_name("THROTTLE_CMD")
    h.inputs.DISENGAGE_BUTTON = 1
    h.run(2 * CYCLE)
    echoes, conflicts = counts(h)
    h.bridge.on_frame(copy(engaged_frame), h.t + CYCLE / 2)
    assert counts(h) == (echoes + 1, conflicts)
    h.bridge.on_frame(copy(engaged_frame), h.t + CYCLE / 2)
    assert counts(h) == (echoes + 1, conflicts + 1)
    h.bridge.on_frame(copy(older), h.t + CYCLE / 2)
    assert counts(h) == (echoes + 1, conflicts + 2)


# --- what must never be a conflict -------------------------------------------------------------------------


def test_a_shell_that_never_echoes_sees_no_conflict():
    h = engaged(Bridge(CONFIG), 36.0)
    h.run(2.0)
    assert counts(h) == (0, 0) and h.bridge.state == DbwState.ENGAGED


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["echoed", "echoed", "echoed", "lost", "not_sent"]),
                          st.integers(0, ECHO_DEPTH - 2)), min_size=20, max_size=60))
def test_echoes_late_lost_in_bursts_and_frames_given_back_are_never_a_conflict(cycles):
    """Each cycle's frames are sent and echoed after 0 to 6 cycles (in order: a later frame's echo never
    before an earlier one's), sent with their echoes lost, or not sent at all (given back: the next frames
    carry the same counters, and often the same bytes). Echoes due together arrive in a burst."""
    h = engaged(Bridge(CONFIG), 36.0)
    pending: list[tuple[int, can.Message]] = []  # (cycle its echo is due, frame), in send order
    due_last = 0
    for index, (fate, delay) in enumerate(cycles):
        frames = h.run(CYCLE)[0].frames
        if fate == "not_sent":
            h.bridge.not_sent(frames)
        elif fate == "echoed":
            due_last = max(due_last, index + delay)  # in order: never due before an earlier frame's echo
            pending += [(due_last, f) for f in frames]
        while pending and pending[0][0] <= index:
            h.bridge.on_frame(copy(pending.pop(0)[1]), h.t + ECHO_AFTER)
    assert h.bridge.stats.tx_conflicts == 0, h.bridge.drain_events()[-3:]
    assert h.bridge.state == DbwState.ENGAGED


def test_python_can_virtual_bus_echoes_each_frame_once_in_order():
    """The real path of ``receive_own_messages`` on the virtual bus (the frames go out on it, the echoes come
    back from it); a second node on the channel sees them all once, and never echoes them."""
    channel = "dbw-echo-order-test"
    with can.Bus(interface="virtual", channel=channel, receive_own_messages=True) as bus, \
            can.Bus(interface="virtual", channel=channel) as other:
        h = engaged(Bridge(CONFIG), 36.0)
        sent = 0
        for _ in range(100):
            for frame in h.run(CYCLE)[0].frames:
                bus.send(frame)
                sent += 1
            while (echo := bus.recv(0.0)) is not None:
                h.bridge.on_frame(echo, h.t + ECHO_AFTER)
        seen = 0
        while other.recv(0.0) is not None:
            seen += 1
    assert counts(h) == (sent, 0) and seen == sent
    assert h.bridge.state == DbwState.ENGAGED
