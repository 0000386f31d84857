"""Issue 13 on SocketCAN: the rogue-node attack tests of tests/test_security_attacks.py
(real processes, a rogue third node with python-can + the DBC) on vcan0, with the key
(CAN FD frames on a vcan0 with MTU 72), in a subprocess pytest run of that module.

Only the authenticated mode runs here (the tier is slow in the emulated guest); the
main suite runs both modes on udp_multicast."""

from __future__ import annotations

import os
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_attacks_with_a_key_on_vcan0(vcan_channel, run_proc, time_scale, vcan_report, tmp_path):
    env = dict(os.environ, FJR_TEST_BUS="socketcan", FJR_TEST_CHANNEL=vcan_channel,
               FJR_TIMEOUT_SCALE=str(max(1.0, time_scale)))
    r = run_proc([sys.executable, "-m", "pytest", "-q", "-s", "-p", "no:cacheprovider",
                  f"--basetemp={tmp_path / 'pt'}", str(REPO / "tests" / "test_security_attacks.py"),
                  "-k", "auth or replay or key_never or with_a_key"], timeout=900, check=False, cwd=REPO, env=env)
    out = r.stdout or ""
    assert r.returncode == 0, out[-6000:]
    assert f"attacks on socketcan:{vcan_channel} (with a key)" in out, out[-3000:]
    last = [line for line in out.splitlines() if " passed" in line][-1:]
    assert last and "failed" not in last[0] and "error" not in last[0], out[-3000:]
    vcan_report(f"security (issue 13) on {vcan_channel} with a key: {last[0].strip()}")
