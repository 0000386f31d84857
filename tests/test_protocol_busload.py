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


def test_fd_frame_bits_and_the_authenticated_table():
    from fjr_rt.protocol.busload import auth_table, fd_frame_bits, fd_frame_time

    # 16 data bytes: 34 bits nominal; data phase 1+4+128 + ceil(133/4)=34 + 4 + 17 + ceil(21/4)=6
    assert fd_frame_bits(16) == (34, 194)
    assert fd_frame_bits(8) == (34, 1 + 4 + 64 + 18 + 4 + 17 + 6)
    assert fd_frame_bits(64)[1] == 1 + 4 + 512 + 130 + 4 + 21 + 7
    assert abs(fd_frame_time(16, 1e6, 5e6) - (34e-6 + 194 / 5e6)) < 1e-12
    t = auth_table()
    assert "| real-time | CAN FD 16 B, data 5 Mbit/s | 4 | 291.2 us | 29.1% (ok)" in t
    assert "authenticator frame per sender | 6 | 810.0 us | 81.0% (over budget)" in t
