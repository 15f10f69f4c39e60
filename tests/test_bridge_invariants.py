"""The safety invariants under random frame streams, timing and faults (hypothesis, stateful).

The world and the oracle are in tests/invariants.py (tools/fuzz runs the same for a million frames):
every cycle's frames are decoded with cantools and checked against what the world sent, never
against the bridge's own view. Any exception from on_frame, on_raw or step fails the run.
"""

from __future__ import annotations

import random

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule
from invariants import GLITCH, MESSAGES, PERIODS, TX_IDS, World, clean, run_random
from dbw_bridge.safety import DbwState

DT = st.sampled_from([0.01, 0.01, 0.01, 0.0103, 0.0097, 0.001, 0.0, 0.02, 0.05, 0.3])


class BridgeUnderAttack(RuleBasedStateMachine):
    """Random actions of an attacker, a failing sensor and a bad clock against an engaged bridge."""

    @initialize()
    def start(self) -> None:
        self.world = World()
        self.world.engage()

    @rule(dt=DT, burst=st.booleans(), n=st.integers(1, 20))
    def drive(self, dt, burst, n) -> None:
        for _ in range(n):
            self.world.advance(dt, burst=burst)

    @rule(throttle=st.sampled_from([0.0, 5.0, 30.0, 100.0, 150.0, float("nan")]),
          brake=st.sampled_from([0.0, 0.0, 10.0, 60.0, float("nan")]), accel=st.floats(-3.0, 2.0))
    def controller_asks(self, throttle, brake, accel) -> None:
        c = self.world.controller
        c.throttle, c.brake, c.accel = throttle, brake, accel

    @rule(accel=st.floats(-4.0, 4.0), grade=st.sampled_from([0.0, 3.4, -3.4, 8.0]))
    def road(self, accel, grade) -> None:
        self.world.accel, self.world.grade_goal = accel, grade

    @rule(offset=st.floats(GLITCH, 30.0), sign=st.sampled_from([-1.0, 1.0]))
    def speed_jumps(self, offset, sign) -> None:
        self.world.glitch(sign * offset)

    @rule(on=st.booleans())
    def speed_freezes(self, on) -> None:
        self.world.freeze(on)

    @rule(deg=st.sampled_from([0.0, 3.0, 12.0, -12.0, 20.0]))
    def pitch_wrong(self, deg) -> None:
        self.world.set_pitch_offset(deg)

    @rule(signal=st.sampled_from(["SPEED_VALID", "IMU_VALID", "GEAR_STATE", "DIRECTION"]))
    def invalid_report(self, signal) -> None:
        self.world.invalid(signal)

    @rule(name=st.sampled_from(MESSAGES), kind=st.sampled_from(["corrupt", "stale", "silenced"]))
    def message_fault(self, name, kind) -> None:
        getattr(self.world, kind).symmetric_difference_update({name})

    @rule(name=st.sampled_from(MESSAGES), seconds=st.sampled_from([0.01, 0.5, 30.0]))
    def from_the_future(self, name, seconds) -> None:
        self.world.future(name, seconds)

    @rule(name=st.sampled_from(MESSAGES))
    def nan_stamp(self, name) -> None:
        self.world.nan_stamp(name)

    @rule(seconds=st.sampled_from([-60.0, -0.05, 0.5, 30.0]))
    def clock_steps(self, seconds) -> None:
        self.world.clock_step(seconds)

    @rule(fid=st.sampled_from(TX_IDS), data=st.binary(min_size=8, max_size=8))
    def second_sender(self, fid, data) -> None:
        self.world.foreign(fid, data)

    @rule()
    def own_echo(self) -> None:
        self.world.echo()

    @rule(kind=st.sampled_from(["brake", "button", "pedal", "throttle"]), on=st.booleans(),
          pedal=st.sampled_from([40.0, 110.0, 127.5]))
    def driver(self, kind, on, pedal) -> None:
        self.world.override(kind, on, pedal)

    @rule(request=st.sampled_from([0, 1]), speed=st.sampled_from([0.0, 10.0, 30.0, 655.35]))
    def planner(self, request, speed) -> None:
        self.world.target.update(ENGAGE_REQUEST=request, TARGET_SPEED=speed)

    @rule(failed=st.booleans())
    def bus(self, failed) -> None:
        self.world.bus(failed)

    @rule()
    def error_frame(self) -> None:
        self.world.error_frame()

    @rule(kind=st.sampled_from(["error_frame", "unknown", "echo"]), seconds=st.sampled_from([0.0015, 0.01, 5.0]))
    def other_frame_from_the_future(self, kind, seconds) -> None:
        self.world.other_future(kind, seconds)

    @rule(name=st.sampled_from(MESSAGES), back=st.integers(1, 12), silenced=st.booleans())
    def replayed_frame(self, name, back, silenced) -> None:
        if silenced:  # the message's own stream stopped: a replay must not keep it fresh
            self.world.silenced.add(name)
        self.world.replay(name, back)

    @rule(now=st.sampled_from([float("nan"), float("inf"), float("-inf")]))
    def non_finite_step(self, now) -> None:
        self.world.bad_step(now)

    @rule()
    def clean_and_engage(self) -> None:
        clean(self.world)
        self.world.engage()

    @invariant()
    def never_raised_inside_the_bridge(self) -> None:
        errors = [e for e in self.world.bridge.drain_events() if e.kind == "internal_error"]
        assert all(e.detail.startswith("controller") for e in errors), errors


_QUIET = {"deadline": None, "suppress_health_check": [HealthCheck.too_slow, HealthCheck.filter_too_much]}
# bounded for tools/test; `pytest tests/test_bridge_invariants.py --hypothesis-profile=attack` (tests/conftest.py)
# runs the state machine with many more examples and longer attacks
if settings.get_current_profile_name() == "attack":
    BridgeUnderAttack.TestCase.settings = settings(settings.get_profile("attack"), **_QUIET)
else:
    BridgeUnderAttack.TestCase.settings = settings(max_examples=25, stateful_step_count=40, **_QUIET)
test_bridge_under_attack = BridgeUnderAttack.TestCase


def test_a_future_stamp_on_a_rejected_frame_is_a_clock_fault():
    """The state machine's counterexample: the future-stamped frame was rejected by E2E (corrupt), so the
    supervisor never saw its stamp, and the bridge re-engaged with throttle within fault_hold."""
    state = BridgeUnderAttack()
    state.start()
    state.message_fault(kind="corrupt", name="VEHICLE_SPEED_RPT")
    state.from_the_future(name="VEHICLE_SPEED_RPT", seconds=0.01)
    state.clean_and_engage()
    state.drive(dt=0.01, burst=False, n=120)  # past the hold: the bridge drives again
    state.never_raised_inside_the_bridge()
    assert state.world.counts.throttle_cycles > 0
    state.teardown()


def test_a_replayed_driver_report_does_not_hide_the_next_override():
    """The state machine's counterexample (mutation session, on 904f8ff): a DRIVER_RPT replayed three
    frames back was taken by the E2E receiver as a resync, so the genuine report after it was rejected,
    and the driver's override in clean_and_engage did not give OFF within the cycle."""
    state = BridgeUnderAttack()
    state.start()
    state.clean_and_engage()
    state.never_raised_inside_the_bridge()
    state.from_the_future(name="VEHICLE_SPEED_RPT", seconds=0.01)
    state.never_raised_inside_the_bridge()
    state.replayed_frame(back=3, name="DRIVER_RPT", silenced=False)
    state.never_raised_inside_the_bridge()
    state.clean_and_engage()  # the machine's own check: an override pending gives OFF
    state.never_raised_inside_the_bridge()
    state.teardown()


def test_a_seeded_random_run_engages_and_keeps_every_invariant():
    """The tools/fuzz driver, short: the invariants hold and the run really drove an engaged bridge."""
    world = run_random(random.Random(12), 15_000)
    counts = world.counts
    assert counts.frames >= 15_000 and counts.checks > 4000
    assert counts.engaged_cycles > 200 and counts.throttle_cycles > 100
    assert counts.faults_injected > 20 and counts.conflicts > 0 and counts.clock_steps > 0


def test_future_stamped_content_counts_from_its_arrival() -> None:
    """hypothesis's counterexample to the oracle (not the bridge): a wrong pitch in an IMU frame stamped 30 s
    ahead was taken as a fault at 30 s, so an engagement a fault_hold after its arrival looked unsafe.

    The frame is a clock fault from its arrival and its content never data; the hold runs from then."""
    s = BridgeUnderAttack()
    s.start()
    s.pitch_wrong(deg=20.0)
    s.from_the_future(name="VEHICLE_SPEED_RPT", seconds=0.01)
    s.non_finite_step(now=float("nan"))
    s.from_the_future(name="IMU_RPT", seconds=30.0)
    s.drive(burst=False, dt=0.01, n=1)
    s.clean_and_engage()  # the oracle's checks run inside: throttle only after the hold from the arrival
    assert s.world.bridge.state is DbwState.ENGAGED
    s.teardown()


def test_a_non_finite_step_holds_from_the_next_finite_one() -> None:
    """hypothesis's counterexample (seed 1) to the oracle, not the bridge: a step(-inf), then the shell's
    clock goes back 50 ms before the next step. The bridge cannot date a non-finite time; it dates the clock
    fault at the next finite step, and the oracle dated it at the shell clock of the bad step, 50 ms later
    than anything the bridge saw, so a legal engagement a fault_hold after the next step looked unsafe.

    The oracle now dates such faults (non-finite step, future or NaN receive time) at the next cycle."""
    s = BridgeUnderAttack()
    s.start()
    s.clock_steps(seconds=30.0)
    s.non_finite_step(now=float("-inf"))
    s.clock_steps(seconds=-0.05)
    first = s.world.clock + 0.01  # the next finite step (clean_and_engage's first cycle)
    s.clean_and_engage()  # the oracle's checks run inside: no throttle before first + fault_hold
    assert s.world.bridge.state is DbwState.ENGAGED
    assert s.world.clock >= first + s.world.config.safety.fault_hold
    s.teardown()


def test_two_replayed_driver_frames_back_to_back_delay_the_override_by_one_report() -> None:
    """hypothesis's counterexample (seed 18) to the oracle: two old driver frames replayed back to back, in
    sequence with each other, are a resynchronisation (docs/safety.md, Limits: for any E2E receiver), so the
    next genuine frame, the driver's brake, is rejected as a counter jump and the override arrives with the
    genuine frame after it. The oracle now models that; the bridge's bound: OFF one report period late."""
    w = World()
    w.engage()
    for _ in range(40):  # a history of driver frames to replay
        w.advance(0.01)
    w.silenced.add("DRIVER_RPT")
    w.replay("DRIVER_RPT", 8)
    w.replay("DRIVER_RPT", 7)
    w.silenced.discard("DRIVER_RPT")
    w.override("brake", True)
    pressed = w.clock
    while w.bridge.state is not DbwState.OFF:  # the oracle checks every cycle inside advance
        w.advance(0.01)
        assert w.clock - pressed <= 2 * PERIODS["DRIVER_RPT"] + 0.01 + 1e-9, "the override came later than one report"
    assert w.bridge.stats.rejected[("DRIVER_RPT", "COUNTER_JUMP")] == 2  # the first replay and the first genuine frame


def test_a_pedal_override_beyond_the_dbc_range_gives_off_in_its_cycle() -> None:
    """The world pressed its pedals only to 40 %; a driver's pedal reported at 110 % (the 8-bit signal's
    overtravel beyond the DBC's [0|100]) gave SAFE_STOP instead of OFF before the fix (red team, session 7):
    the oracle's check of the override (OFF and ENABLE = 0 in the cycle) runs inside advance."""
    for kind in ("throttle", "pedal"):
        w = World()
        w.engage()
        while w.bridge.state is DbwState.ENGAGED and w.clock < 1.0:
            w.override(kind, True, 110.0)
            w.advance(0.01)
        assert w.bridge.state is DbwState.OFF
