"""Why configs/toyota_rav4.yaml maps no ``cruise_active``: the facts its comment states, pinned against the log.

opendbc's toyota_2017.dbc (the copy beside the log) has no PCM_CRUISE (0x1D2), the message whose
CRUISE_ACTIVE bit later opendbc DBCs define (bit 5 of byte 0), although the log carries it on can0 at
31.5 Hz; what the DBC does define is no flag at a usable rate: PCM_CRUISE_2.MAIN_ON (the main switch,
on throughout) and PCM_CRUISE_SM.CRUISE_CONTROL_STATE (an enum, about 1 Hz). Read by hand from the raw
bytes in that later layout, the car's cruise control was active for most of the segment.
"""

from __future__ import annotations

import csv
from collections import Counter
from pathlib import Path

import pytest
from paths import RAV4_DBC, RAV4_FULL

from dbw_bridge.cli import main


@pytest.mark.shared
def test_the_rav4_log_has_cruise_frames_its_dbc_does_not_describe(tmp_path: Path, capsys):
    if not RAV4_FULL.path.is_file():
        pytest.skip(f"needs {RAV4_FULL.path} (the whole 60 s RAV4 log; only the workplace's ../shared has it)")
    dbc = RAV4_DBC.read_text()
    assert "BO_ 466 " not in dbc and "CRUISE_ACTIVE" not in dbc
    raw: dict[int, list[bytes]] = {}
    for line in RAV4_FULL.path.read_text().splitlines():
        _, channel, frame = line.split()
        can_id, data = frame.split("#")
        if channel == "can0":
            raw.setdefault(int(can_id, 16), []).append(bytes.fromhex(data))
    pcm_cruise = raw[0x1D2]
    assert len(pcm_cruise) == 1890  # 31.5 Hz over the 60 s
    assert sum(1 for p in pcm_cruise if p[0] & 0x20) == 1606  # bit 5 of byte 0 set: 85 % of the frames

    out = tmp_path / "cruise.csv"
    assert main(["decode", str(RAV4_FULL.path), "--dbc", str(RAV4_DBC), "--messages", "PCM_CRUISE_2",
                 "PCM_CRUISE_SM", "--out", str(out)]) == 0
    assert "Traceback" not in capsys.readouterr().err
    rows = list(csv.DictReader(out.open()))
    main_on = Counter(r["PCM_CRUISE_2.MAIN_ON"] for r in rows if r["message"] == "PCM_CRUISE_2")
    state = Counter(r["PCM_CRUISE_SM.CRUISE_CONTROL_STATE"] for r in rows if r["message"] == "PCM_CRUISE_SM")
    assert main_on == {"1": 1890}
    assert state == {"6": 53, "2": 9}  # VAL_ 921: 6 "enabled", 2 "disabled"; 62 frames in 60 s
    assert 'VAL_ 921 CRUISE_CONTROL_STATE 2 "disabled"' in dbc and ' 6 "enabled"' in dbc
