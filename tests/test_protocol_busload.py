"""Bus budget: the worst-case stuffing formula and the configured frame sets."""

from __future__ import annotations

import pytest

from fjr_rt.protocol import LOCKSTEP_SET, REALTIME_SET, load_database
from fjr_rt.protocol.busload import bus_load, fastest_period, frame_bits, main, table


def test_frame_bits_formula():
    # 47 + 8n fixed bits, worst case floor((34 + 8n - 1)/4) stuff bits
    assert frame_bits(8, stuffing=False) == 111
    assert frame_bits(8) == 135
    assert frame_bits(0) == 47 + 8  # floor(33/4) = 8
    assert [frame_bits(n) for n in range(9)] == [47 + 8 * n + (33 + 8 * n) // 4 for n in range(9)]
    with pytest.raises(ValueError):
        frame_bits(9)


def test_realtime_set_fits_the_budget_at_1mbit_1khz():
    db = load_database()
    dlcs = [db.get_message_by_name(n).length for n in REALTIME_SET]
    assert dlcs == [8, 8, 8, 8]
    load = bus_load(dlcs, period=1e-3, bitrate=1e6)
    assert load == pytest.approx(0.540)
    assert load <= 0.60
    assert fastest_period(dlcs, 1e6, 0.60) == pytest.approx(900e-6)
    assert bus_load(dlcs, 1e-3, 500e3) == pytest.approx(1.08)  # would not fit at 500 kbit/s


def test_lockstep_set_and_heartbeats():
    lock = [8] * len(LOCKSTEP_SET)
    assert bus_load(lock, 1e-3, 1e6) == pytest.approx(0.675)
    assert fastest_period(lock, 1e6, 0.60) == pytest.approx(1125e-6)
    assert bus_load([8] * 4 + [(8, 0.1), (8, 0.1)], 1e-3, 1e6) == pytest.approx(0.5427)


def test_table_and_cli(capsys):
    text = table()
    assert "54.0% (ok)" in text and "67.5% (over budget)" in text and "900 us" in text
    main(["--period", "0.002"])
    assert "27.0% (ok)" in capsys.readouterr().out
