"""Fill numba's on-disk cache with every kernel the SocketCAN tier's processes call.

Run by tools/vcan/test_vcan.sh on the *host*, before the guest boots, with the
guest's NUMBA_CACHE_DIR and NUMBA_CPU_NAME=generic (the tier sets the same in the
guest).  numba keys a cache entry by (signature, target triple, CPU name, CPU
features): with a fixed ``generic`` CPU the entries compiled here, in seconds, are
the ones the guest looks up, so the guest (TCG, ~14x slower, where compiling the
plant and controller kernels takes minutes) only loads them.  Generic x86-64 code
runs on the emulated CPU and gives the same numbers in every guest process
(fjr-sim, fjr-controller, fjr-emulator), which is what the bit-for-bit test needs.

Compiles exactly what the processes compile: the controller and emulator nodes'
``_warm_up`` (through their constructors, on a python-can virtual bus) and
fjr-sim's closed loop (fjr_rt.sim.simulate), for case 1.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import tempfile
import time


def main() -> int:
    t0 = time.perf_counter()
    import can

    from fjr_rt.config import load_config
    from fjr_rt.runtime.controller_node import TRACE_COLUMNS as CTL_COLUMNS
    from fjr_rt.runtime.controller_node import ControllerNode
    from fjr_rt.runtime.emulator_node import TRACE_COLUMNS as EMU_COLUMNS
    from fjr_rt.runtime.emulator_node import EmulatorNode
    from fjr_rt.runtime.options import runtime_options
    from fjr_rt.runtime.recorder import RunRecorder
    from fjr_rt.sim import simulate

    cfg = load_config(case=1)
    opts = runtime_options(cfg)
    with tempfile.TemporaryDirectory(prefix="fjr-warm-numba-") as tmp:
        for role, node_cls, columns in (("controller", ControllerNode, CTL_COLUMNS),
                                        ("emulator", EmulatorNode, EMU_COLUMNS)):
            bus = can.Bus(interface="virtual", channel="fjr-warm-numba")
            rec = RunRecorder(os.path.join(tmp, role), columns, channel="vcan0")
            try:
                node_cls(bus, rec, cfg, opts, "lockstep", 0.01)  # the constructor compiles
            finally:
                rec.close()
                bus.shutdown()
    short = dataclasses.replace(cfg, simulation=dataclasses.replace(cfg.simulation, duration=0.01))
    simulate(short)
    print(f"warm_numba: kernels cached in {os.environ.get('NUMBA_CACHE_DIR', '(default)')} for CPU "
          f"{os.environ.get('NUMBA_CPU_NAME', '(host)')} in {time.perf_counter() - t0:.1f} s",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
