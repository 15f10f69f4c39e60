"""The rate check's width to one quantum: two speed reports received at once may differ by
``2 * width`` (docs/safety.md "Plausibility on arrival": one report period at the rate limit plus
1.5 times the resolution) and not by one resolution step more. The neighbouring test's margin of
0.03 m/s is ten quanta of the reference speed report; this one is half a quantum either side."""

from __future__ import annotations

from reference_car import load_reference_config
from test_samples_rate_width import speed_scale_si, two_speed_reports, width


def test_one_quantum_beyond_twice_the_width_is_implausible() -> None:
    config = load_reference_config()
    quantum = speed_scale_si()  # 0.01 km/h in m/s
    w = width(config.safety.max_speed_jump_accel, config.messages["VEHICLE_SPEED_RPT"].period, quantum)
    first_kmh = 36.0
    beyond_kmh = round(first_kmh + (2 * w + quantum) * 3.6, 2)  # 2 * width + 0.5..1.5 quanta
    inside_kmh = round(first_kmh + (2 * w - quantum) * 3.6, 2)  # 2 * width - 0.5..1.5 quanta
    assert 2 * w + 0.4 * quantum < (beyond_kmh - first_kmh) / 3.6 < 2 * w + 1.6 * quantum
    assert two_speed_reports(config, first_kmh / 3.6, inside_kmh / 3.6)
    assert not two_speed_reports(config, first_kmh / 3.6, beyond_kmh / 3.6)
