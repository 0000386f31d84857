"""Real-time benchmark (not a test): a 20 s real-time controller/emulator pair on the
configured bus (udp_multicast on loopback by default), and, when ``cyclictest`` (Debian
rt-tests) is installed, a cyclictest of the same length in the same run: the host's floor.

    .venv/bin/python benchmarks/bench_rt.py [--duration 20] [--case 1] [--config bus.yaml]
                                            [--idle-poll] [--no-ahead] [--no-cyclictest]
                                            [--no-fixed-work] [--pin] [--no-speed-probe] [--keep DIR]
                                            [--pieces | --pieces-only | --cpuidle-only | --speed-only]

Prints the controller's period error p50 / p99 / p99.9 (from its trace.csv, one sample per
cycle) beside cyclictest's (from its latency histogram, 1 kHz like the controller), their
ratio (target p99 ratio <= 2), and compute per cycle p50 / p99 / p99.9 of the controller
(trace.csv) and median / p99 of the emulator (summary.json). The figures are reported,
never asserted; the load average is printed with them (the machine may be shared).

Compute is the deadline's work; what each node prepared ahead when its input arrived (the
controller's step on a complete feedback set, the emulator's on a command: ``bus.prepare_ahead``,
the default; ``--no-ahead`` turns it off) is printed beside it, and the sum.
After the pair and cyclictest, a fixed piece of pure-Python work, calibrated (once per ms) to
the emulator's median compute, runs once per ms for as long in a SCHED_FIFO process that holds
/dev/cpu_dma_latency at 0 as the nodes do: its p99 is the host's spread on work of that size,
the floor for the emulator's compute p99 (``--no-fixed-work`` skips it).

Beside the pair, a host-speed probe (``SpeedProbe``; ``--no-speed-probe`` turns it off) times a
fixed pure-Python loop on each CPU every 100 ms (the fastest of 3, ~0.3 % of a CPU, preempted by
the nodes). On this VM that loop takes either its full-speed time or about twice it, for seconds
at a time, on each vCPU independently and whatever this machine itself runs (the host's other
tenants): the two modes are printed, and each node's compute p99 over the cycles that ran at
full speed and over the rest (``--speed-only``: the probe alone, with this machine idle and
with the other CPUs busy). ``--pin`` puts the controller on CPU 0 and the emulator on CPU 1
(``fjr-hil --cpus 0,1``), so that each node's cycles are judged by its own CPU's probes.

``--idle-poll`` runs the pair with ``configs/bus/idle_poll.yaml`` (no CPU halts between
cycles: fjr_rt.runtime.idle) and the floor twice: cyclictest under the same idle pollers, the
ratio's reference, and cyclictest on CPUs that may halt, for comparison.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np


IDLE_POLL_CONFIG = Path(__file__).resolve().parents[1] / "configs" / "bus" / "idle_poll.yaml"


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def pct(a: np.ndarray) -> tuple[float, float, float]:
    return tuple(float(np.percentile(a, q)) for q in (50, 99, 99.9))


def cpuidle() -> str:
    """The host's cpuidle driver and governor: where one runs, the nodes' /dev/cpu_dma_latency
    request of 0 µs keeps the CPUs polling instead of halting between cycles."""
    base = Path("/sys/devices/system/cpu/cpuidle")
    try:
        return (f"cpuidle {(base / 'current_driver').read_text().strip()} / "
                f"{(base / 'current_governor_ro').read_text().strip()}")
    except OSError:
        return "no cpuidle driver (cpu_dma_latency has no effect: the CPUs halt when idle)"


def idle_counts() -> dict[tuple[str, str], int]:
    """Entries into each cpuidle state since boot: (CPU, state name) -> count."""
    out = {}
    for state in sorted(Path("/sys/devices/system/cpu").glob("cpu[0-9]*/cpuidle/state[0-9]*")):
        try:
            out[(state.parent.parent.name, (state / "name").read_text().strip())] = int((state / "usage").read_text())
        except (OSError, ValueError):
            pass
    return out


def idle_entries() -> dict[str, int]:
    """Entries into each cpuidle state (name -> count, summed over the CPUs) since boot."""
    out: dict[str, int] = {}
    for (_cpu, name), n in idle_counts().items():
        out[name] = out.get(name, 0) + n
    return out


def cpuidle_check(seconds: float = 3.0) -> None:
    """Does the latency request keep the CPUs from halting? Entries into each cpuidle state per
    CPU over ``seconds`` idle, then over as long with /dev/cpu_dma_latency held at 0 as the
    nodes hold it (fjr_rt.runtime.idle.CpuDmaLatency)."""
    import time

    from fjr_rt.runtime.idle import CpuDmaLatency

    print(f"cpuidle check: {cpuidle()}")
    for label, hold in (("idle", False), ("cpu_dma_latency 0 held", True)):
        held = CpuDmaLatency(0) if hold else None
        a = idle_counts()
        time.sleep(seconds)
        b = idle_counts()
        if held is not None:
            print(f"  request: {held.granted}")
            held.close()
        print(f"  {label:<24} {seconds:g} s: " + (", ".join(f"{cpu} {name} {b[(cpu, name)] - a.get((cpu, name), 0)}"
                                                         for cpu, name in b) or "no cpuidle states"))


def cyclictest(duration: float) -> tuple[float, float, float, float] | None:
    """(p50, p99, p99.9, max) in us of a 1 kHz cyclictest of ``duration`` s, or None."""
    exe = shutil.which("cyclictest")
    if exe is None:
        return None
    cmd = [exe, "-q", "-m", "-p", "50", "-i", "1000", "-D", f"{int(round(duration))}",
           "-h", "20000"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=duration + 60)
    if proc.returncode != 0:  # no RT privileges: retry without -p / -m
        cmd = [exe, "-q", "-i", "1000", "-D", f"{int(round(duration))}", "-h", "20000"]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=duration + 60)
        if proc.returncode != 0:
            print(f"cyclictest failed: {proc.stderr.strip()[:200]}")
            return None
    counts = {}
    overflow = 0
    mx = None
    for line in proc.stdout.splitlines():
        parts = line.split()
        if line.startswith("#"):
            if "Histogram Overflows" in line:
                overflow = int(parts[-1])
            if "Max Latencies" in line:
                mx = float(parts[-1])
            continue
        if len(parts) == 2 and parts[0].isdigit():
            counts[int(parts[0])] = int(parts[1])
    if not counts:
        return None
    us = np.array(sorted(counts))
    n = np.array([counts[u] for u in us], dtype=float)
    total = n.sum() + overflow
    cdf = np.cumsum(n) / total

    def q(f):
        i = np.searchsorted(cdf, f)
        return float(us[i]) if i < len(us) else float("inf")

    return q(0.5), q(0.99), q(0.999), (mx if mx is not None else float(us[n > 0].max()))


#: the fixed-work floor's child: argv duration s, work µs; prints p50 p99 p99.9 (µs) and loops
FIXED_WORK = r"""
import os, select, sys, time
import numpy as np
from fjr_rt.runtime.idle import CpuDmaLatency
duration, work_us = float(sys.argv[1]), float(sys.argv[2])
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
except OSError:
    pass
held = CpuDmaLatency(0)

def work(n):
    s = 0
    for i in range(n):
        s += i & 7
    return s

def paced(loops, n):
    ts = np.zeros(n)
    deadline = time.monotonic()
    for i in range(n):
        deadline += 0.001
        r = deadline - time.monotonic()
        if r > 0:
            select.select([], [], [], r)
        t0 = time.perf_counter(); work(loops); ts[i] = time.perf_counter() - t0
    return ts

# calibrated once per ms (as the work runs: the CPU idles in between), to the median asked for
loops = 16
while np.median(paced(loops, 20)) < work_us * 1e-6 / 2:
    loops *= 2
for _ in range(3):
    loops = max(1, round(loops * work_us * 1e-6 / np.median(paced(loops, 200))))
ts = paced(loops, int(duration * 1000)) * 1e6
held.close()
print(loops, np.median(ts), np.percentile(ts, 99), np.percentile(ts, 99.9))
"""


def fixed_work(duration: float, work_us: float) -> tuple[int, float, float, float] | None:
    """(loop count, p50, p99, p99.9 µs) of the fixed-work floor (FIXED_WORK), or None."""
    proc = subprocess.run([sys.executable, "-c", FIXED_WORK, str(duration), str(work_us)],
                          capture_output=True, text=True, timeout=duration * 5 + 60,
                          cwd=Path(__file__).resolve().parents[1])
    if proc.returncode != 0:
        print(f"fixed work failed: {proc.stderr.strip()[-300:]}")
        return None
    loops, p50, p99, p999 = proc.stdout.split()
    return int(loops), float(p50), float(p99), float(p999)


#: the host-speed probe's child: argv interval s, loops; every interval, on each CPU in turn,
#: the fastest of 3 runs of a fixed pure-Python loop; prints "wall cpu µs" lines when stopped
SPEED_PROBE = r"""
import os, signal, sys, time
interval, loops = float(sys.argv[1]), int(sys.argv[2])
signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
cpus = sorted(os.sched_getaffinity(0))

def work(n):
    s = 0
    for i in range(n):
        s += i & 7
    return s

def timed():
    t0 = time.perf_counter(); work(loops); return time.perf_counter() - t0

out = []
try:
    nxt = time.monotonic()
    while True:
        for cpu in cpus:
            os.sched_setaffinity(0, {cpu})
            best = min(timed() for _ in range(3))
            out.append(f"{time.time():.6f} {cpu} {best * 1e6:.2f}")
        nxt += interval
        time.sleep(max(0.0, nxt - time.monotonic()))
finally:
    print("\n".join(out), flush=True)
"""
#: probe period, s; loop count (~40-50 µs of work at this VM's full speed); a probe at
#: SLOW_FACTOR x the run's fastest counts as a CPU running slow
PROBE_INTERVAL, PROBE_LOOPS, SLOW_FACTOR = 0.1, 1500, 1.4


class SpeedProbe:
    """The host's CPU speed during the pair, measured beside it (SPEED_PROBE, SCHED_OTHER:
    the nodes preempt it; ~0.3 % of each CPU). On this VM the same loop runs at one speed or
    at about half of it, for seconds at a time, on each vCPU independently: the host's other
    tenants. Cycles are then split into those at full speed and the rest."""

    def __init__(self, cpus: list[int] | None = None) -> None:
        """Probe every CPU this process may run on, or only ``cpus``."""
        self.proc = subprocess.Popen([sys.executable, "-c", SPEED_PROBE, str(PROBE_INTERVAL), str(PROBE_LOOPS)],
                                     stdout=subprocess.PIPE, text=True,
                                     preexec_fn=(lambda: os.sched_setaffinity(0, cpus)) if cpus else None)

    def stop(self) -> np.ndarray:
        """(wall s, CPU, µs) per probe, rows sorted by time."""
        self.proc.terminate()
        out, _ = self.proc.communicate(timeout=30)
        rows = [tuple(map(float, line.split())) for line in out.splitlines() if line.strip()]
        return np.array(sorted(rows), dtype=float).reshape(-1, 3)


def full_speed(probes: np.ndarray, wall: np.ndarray, cpu: int | None = None) -> tuple[np.ndarray, float]:
    """Which of the cycles at ``wall`` (s) ran while CPU ``cpu`` (None: every CPU) was at full
    speed (no probe of it within one probe interval was slow), and the full-speed probe time
    (µs: the 1st percentile of all probes)."""
    ref = float(np.percentile(probes[:, 2], 1))
    mine = probes if cpu is None else probes[probes[:, 1] == cpu]
    slow_t = mine[mine[:, 2] > SLOW_FACTOR * ref, 0]
    if slow_t.size == 0:
        return np.ones(wall.shape, bool), ref
    i = np.searchsorted(slow_t, wall)
    before = np.abs(wall - slow_t[np.clip(i - 1, 0, slow_t.size - 1)])
    after = np.abs(slow_t[np.clip(i, 0, slow_t.size - 1)] - wall)
    return np.minimum(before, after) > PROBE_INTERVAL, ref


def report_speed(probes: np.ndarray, ctl: tuple[list[str], np.ndarray],
                 emu: tuple[list[str], np.ndarray], cpus: tuple[int, int] | None) -> None:
    """Print the probe's view of the pair and each node's p99s at full speed and otherwise
    (``cpus``: the controller's and the emulator's CPU when pinned; else every CPU counts)."""
    if probes.shape[0] < 10:
        print("host speed probe: too few samples")
        return
    c_cpu, e_cpu = cpus if cpus else (None, None)
    ok_c, ref = full_speed(probes, ctl[1][:, ctl[0].index("wall")], c_cpu)
    slow = probes[:, 2] > SLOW_FACTOR * ref
    per_cpu = ", ".join(f"CPU {int(c)} {100 * slow[probes[:, 1] == c].mean():.0f} %"
                        for c in np.unique(probes[:, 1]))
    print(f"host speed probe ({PROBE_LOOPS} loops per CPU every {PROBE_INTERVAL * 1e3:g} ms, fastest of 3): "
          f"full speed {ref:.1f} us; probes at >= {SLOW_FACTOR:g}x that: {per_cpu}; "
          f"controller cycles at full speed ({'its CPU' if cpus else 'every CPU'}): {100 * ok_c.mean():.0f} %")
    cols, e = emu
    ew = e[:, cols.index("wall")]
    ec = e[:, cols.index("compute_us")]
    have = np.isfinite(ec)
    ok_e, _ = full_speed(probes, ew[have], e_cpu)
    c_comp, c_late = ctl[1][:, ctl[0].index("compute_us")], ctl[1][:, ctl[0].index("late_us")]
    for label, mc, me in (("full speed", ok_c, ok_e), ("the rest", ~ok_c, ~ok_e)):
        if mc.sum() < 100 or me.sum() < 100:
            print(f"  {label:<10}: fewer than 100 cycles")
            continue
        print(f"  {label:<10}: controller compute p99 {np.percentile(c_comp[mc], 99):6.1f}  period error p99 "
              f"{np.percentile(c_late[mc], 99):6.1f} us ({mc.sum()} cycles); emulator compute p99 "
              f"{np.percentile(ec[have][me], 99):6.1f} us ({me.sum()} cycles)")


def speed_check(seconds: float = 15.0) -> None:
    """The probe alone (no pair): the distribution of its times over ``seconds`` with this
    machine idle, then as long with a busy loop on every other CPU than the one probed (is the
    slow mode this machine's own load, a sibling vCPU sharing a core? not if it is as frequent)."""
    import time

    cpus = sorted(os.sched_getaffinity(0))
    probe = SpeedProbe()
    time.sleep(seconds)
    idle = probe.stop()
    busy_rows = []
    for cpu in cpus:
        others = [c for c in cpus if c != cpu]
        hogs = [subprocess.Popen([sys.executable, "-c", f"import os\nos.sched_setaffinity(0, {{{c}}})\nwhile True: pass"])
                for c in others]
        probe = SpeedProbe(cpus=[cpu])
        time.sleep(seconds / len(cpus))
        busy_rows.append(probe.stop())
        for h in hogs:
            h.kill()
            h.wait()
    busy = np.concatenate(busy_rows)
    if idle.shape[0] < 10 or busy.shape[0] < 10:
        print("speed check: too few probes")
        return
    ref = float(np.percentile(np.concatenate([idle[:, 2], busy[:, 2]]), 1))
    edges = [1.0, 1.2, 1.4, 1.6, 1.8, 2.0, 2.2, 2.5, np.inf]
    print(f"speed check: {PROBE_LOOPS} loops, fastest of 3, every {PROBE_INTERVAL * 1e3:g} ms per CPU; "
          f"full speed {ref:.1f} us (1st percentile)")
    print("  probe time / full speed  " + "  ".join(f"{a:g}-{b:g}" for a, b in zip(edges, edges[1:])))
    for label, a in (("this machine idle", idle), ("other CPUs busy", busy)):
        h, _ = np.histogram(a[:, 2] / ref, bins=edges)
        slow = 100 * float(np.mean(a[:, 2] > SLOW_FACTOR * ref))
        print(f"  {label:<22}  " + "  ".join(f"{n:>{len(f'{x:g}-{y:g}')}d}" for n, x, y in zip(h, edges, edges[1:]))
              + f"   at >= {SLOW_FACTOR:g}x: {slow:.0f} % of {a.shape[0]}")


def read_trace(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path) as f:
        cols = f.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return cols, data


def cycle_pieces(n: int = 3000) -> None:
    """The cycle's pieces alone, in this process (SCHED_FIFO if allowed): µs per call, p50 / p99
    of ``n`` calls, back to back, then once per 1 ms with a sleep in between (as the cycle runs:
    the CPU may halt), then the same with idle pollers (fjr_rt.runtime.idle)."""
    import tempfile
    import time

    import can

    from fjr_rt.config import load_config
    from fjr_rt.controller import N_DIAG, controller_step_inplace, initial_state
    from fjr_rt.protocol import FB_ENC1, Protocol
    from fjr_rt.runtime.busio import data_frame
    from fjr_rt.runtime.guard import GuardedBus
    from fjr_rt.runtime.idle import IdlePollers
    from fjr_rt.runtime.recorder import RunRecorder
    from fjr_rt.sim import kernel_args
    from plant_emulator.sensors import command_on_bus

    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
    except OSError:
        pass
    ka = kernel_args(load_config(case=1))
    st, z = initial_state(), np.zeros(2)
    th, thm, ia, u, ub = z.copy(), z.copy(), z.copy(), z.copy(), z.copy()
    thd, diag = np.array([0.1, 0.2]), np.zeros((2, N_DIAG))
    proto = Protocol()
    encode = proto.encoder(FB_ENC1)
    fid = proto.frame_id(FB_ENC1)
    port = 41077 + os.getpid() % 1000
    tx = GuardedBus(can.Bus(interface="udp_multicast", channel="239.255.77.7", port=port, fd=True, hop_limit=0),
                    proto.by_id)
    rx = can.Bus(interface="udp_multicast", channel="239.255.77.7", port=port, fd=True, hop_limit=0)
    tmp = tempfile.TemporaryDirectory(prefix="fjr-pieces-")
    rec = RunRecorder(tmp.name, tuple(f"c{i}" for i in range(26)), writer_thread=False)
    row = tuple(float(i) for i in range(26))
    pieces = {
        "controller_step_inplace": lambda: controller_step_inplace(ka.kind, st, th, thm, ia, thd, ka.cp, u, diag),
        "command_on_bus (quantize)": lambda: command_on_bus(u, ka.q, True, ub),
        "encode one frame (E2E)": lambda: encode(0.1, 0.2),
        "can.Message(...)": lambda: data_frame(0x10, bytes(16), time.time(), True, "udp0"),
        "trace row queued": lambda: rec.row(row),
        "guard.send_data (1 listener)": lambda: tx.send_data(fid, bytes(16), time.time(), True, "udp0"),
    }

    def run(fn, paced: bool) -> tuple[float, float]:
        ts = np.zeros(n)
        t = time.monotonic()
        for i in range(n):
            if paced:
                t += 0.001
                time.sleep(max(0.0, t - time.monotonic()))
            t0 = time.perf_counter()
            fn()
            ts[i] = time.perf_counter() - t0
            while rx.recv(0.0) is not None:  # keep the sockets' queues short
                pass
            while tx.recv(0.0) is not None:
                pass
            if i % 100 == 0:
                rec.flush()
        return float(np.median(ts)) * 1e6, float(np.percentile(ts, 99)) * 1e6

    try:
        results = {name: [run(fn, False), run(fn, True)] for name, fn in pieces.items()}
        policy = os.sched_getscheduler(0)
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))  # a poller inherits the policy
        pollers = IdlePollers(os.sched_getaffinity(0))
        if policy == os.SCHED_FIFO:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
        with pollers:
            for name, fn in pieces.items():
                results[name].append(run(fn, True))
        print(f"cycle pieces, us per call p50 / p99 ({n} calls; idle pollers: {pollers.granted})")
        print(f"  {'piece':<30} {'back to back':>14} {'once per ms':>14} {'once per ms, polled':>20}")
        for name, r in results.items():
            print(f"  {name:<30} " + " ".join(f"{a:6.1f} / {b:6.1f}".rjust(w) for (a, b), w in zip(r, (14, 14, 20))))
    finally:
        rec.close()
        tmp.cleanup()
        tx.shutdown()
        rx.shutdown()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--case", type=int, default=1)
    ap.add_argument("--config", help="YAML overlay for both processes (e.g. a vcan0 bus)")
    ap.add_argument("--idle-poll", action="store_true",
                    help="keep the CPUs from halting (configs/bus/idle_poll.yaml), for the pair and the floor")
    ap.add_argument("--no-ahead", action="store_true",
                    help="each node computes its cycle at the deadline (bus.prepare_ahead: false)")
    ap.add_argument("--no-cyclictest", action="store_true")
    ap.add_argument("--no-fixed-work", action="store_true", help="no fixed-work floor after the pair")
    ap.add_argument("--pin", action="store_true",
                    help="pin the controller to CPU 0 and the emulator to CPU 1 (fjr-hil --cpus 0,1)")
    ap.add_argument("--speed-only", action="store_true",
                    help="only the host-speed probe: 15 s idle, 15 s with the other CPUs busy (no pair)")
    ap.add_argument("--no-speed-probe", action="store_true",
                    help="no host-speed probe beside the pair (SpeedProbe)")
    ap.add_argument("--keep", help="run directory to keep (default: a temporary one)")
    ap.add_argument("--pieces", action="store_true",
                    help="also time the cycle's pieces alone: back to back, once per ms, once per ms with idle pollers")
    ap.add_argument("--pieces-only", action="store_true", help="only time the cycle's pieces (no pair)")
    ap.add_argument("--cpuidle-only", action="store_true",
                    help="only count the cpuidle entries per CPU, idle and with cpu_dma_latency held at 0 (no pair)")
    args = ap.parse_args(argv)
    if args.pieces_only:
        cycle_pieces()
        return 0
    if args.cpuidle_only:
        cpuidle_check()
        return 0
    if args.speed_only:
        speed_check()
        return 0

    hil = Path(sys.executable).with_name("fjr-hil")
    print(f"bench_rt: {os.cpu_count()} CPUs, case {args.case}, {args.duration:g} s real time, "
          f"load average {load()}, {cpuidle()}")
    with tempfile.TemporaryDirectory(prefix="fjr-bench-rt-") as tmp:
        out = Path(args.keep) if args.keep else Path(tmp) / "run"
        cmd = [str(hil), "--case", str(args.case), "--mode", "realtime", "--duration",
               str(args.duration), "--out", str(out)]
        if args.config:
            cmd += ["--config", args.config]
        if args.idle_poll:
            cmd += ["--config", str(IDLE_POLL_CONFIG)]
        if args.pin:
            cmd += ["--cpus", "0,1"]
        if args.no_ahead:
            overlay = Path(tmp) / "no_ahead.yaml"
            overlay.write_text("bus:\n  prepare_ahead: false\n")
            cmd += ["--config", str(overlay)]
        idle0 = idle_entries()
        probe = None if args.no_speed_probe else SpeedProbe()
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=args.duration * 10 + 300)
        finally:
            probes = probe.stop() if probe is not None else None
        idle1 = idle_entries()
        if proc.returncode != 0:
            kept = out
            if not args.keep:  # the run's record outlives the temporary directory
                kept = Path(tempfile.mkdtemp(prefix="fjr-bench-rt-failed-")) / "run"
                if out.exists():
                    shutil.copytree(out, kept)
                else:
                    kept.mkdir(parents=True)
                (kept / "fjr-hil.stderr").write_text(proc.stderr)
                (kept / "fjr-hil.stdout").write_text(proc.stdout)
            print(f"fjr-hil failed ({proc.returncode}): {proc.stderr.strip()[-400:]}\n"
                  f"  the run's record: {kept}")
            return 1
        cols, c = read_trace(out / "controller" / "trace.csv")
        emu_trace = read_trace(out / "emulator" / "trace.csv")
        late = c[:, cols.index("late_us")]
        comp = c[:, cols.index("compute_us")]
        esum = json.loads((out / "emulator" / "summary.json").read_text())
        csum = json.loads((out / "controller" / "summary.json").read_text())
    print(f"  load average after the pair {load()}")
    if idle1:  # did the CPUs halt? (the pair's start and end, without its request, included)
        print("  cpuidle entries during the pair (all CPUs): "
              + ", ".join(f"{k} {idle1[k] - idle0.get(k, 0)}" for k in idle1))
    l50, l99, l999 = pct(late)
    c50, c99, c999 = pct(comp)
    print(f"controller period error  p50 {l50:8.1f}  p99 {l99:8.1f}  p99.9 {l999:8.1f}  max "
          f"{late.max():8.1f} us  ({len(late)} cycles)")
    print(f"controller compute       p50 {c50:8.1f}  p99 {c99:8.1f}  p99.9 {c999:8.1f} us "
          f"(target p99 <= 100 us)")
    ec = _find(esum, "compute")
    if ec:
        print(f"emulator   compute       p50 {ec.get('median_us', float('nan')):8.1f}  p99 "
              f"{ec.get('p99_us', float('nan')):8.1f}  max {ec.get('max_us', float('nan')):8.1f} us "
              f"(target p99 <= 150 us)")
    # the work prepared ahead (bus.prepare_ahead): when the input arrived, not in compute
    for role, summ, when in (("controller", csum, "feedback set"), ("emulator", esum, "command")):
        t = summ["timing"]
        ahead, whole = t.get("prepared_ahead") or {}, t.get("compute_with_ahead") or {}
        if ahead.get("cycles"):
            print(f"  {role:<10} cycles prepared ahead {ahead['cycles']} of {t['cycles']}: that work p50 "
                  f"{ahead['median_us']:6.1f}  p99 {ahead['p99_us']:6.1f} us (when the {when} arrived); "
                  f"compute + it p50 {whole['median_us']:6.1f}  p99 {whole['p99_us']:6.1f} us")
    # where compute goes: inside the interface's send calls (kernel + python-can packing, per
    # cycle) and the rest, the node's own work
    for role, summ in (("controller", csum), ("emulator", esum)):
        t = summ["timing"]
        snd, own = t["compute_sending"], t["compute_own"]
        if t["cycles"]:
            print(f"  {role:<10} of compute: in bus.send p50 {snd['median_us']:7.1f}  p99 {snd['p99_us']:7.1f} us; "
                  f"own work p50 {own['median_us']:7.1f}  p99 {own['p99_us']:7.1f} us, "
                  f"{summ['frames_sent_total'] / t['cycles']:.2f} frames sent per cycle")
    if probes is not None:
        report_speed(probes, (cols, c), emu_trace, (0, 1) if args.pin else None)
    if not args.no_cyclictest:
        floors = [("", False)] if not args.idle_poll else [(" (idle pollers)", True), (" (no pollers)", False)]
        for i, (label, poll) in enumerate(floors):
            from fjr_rt.runtime.idle import IdlePollers

            with IdlePollers(os.sched_getaffinity(0)) if poll else contextlib.nullcontext():
                ct = cyclictest(args.duration)
            if ct is None:
                print("cyclictest: not installed (apt-get install rt-tests) or failed: no floor")
                break
            print(f"cyclictest 1 kHz{label:<16} p50 {ct[0]:6.1f}  p99 {ct[1]:8.1f}  p99.9 {ct[2]:8.1f}  "
                  f"max {ct[3]:8.1f} us  (load average {load()})")
            if i == 0:  # the floor of the pair's own conditions
                print(f"ratio controller / cyclictest{label}: p50 {l50 / max(ct[0], 1):.2f}  p99 "
                      f"{l99 / max(ct[1], 1):.2f} (target <= 2)  p99.9 {l999 / max(ct[2], 1):.2f}")
    if not args.no_fixed_work and ec and ec.get("median_us"):
        fw = fixed_work(args.duration, ec["median_us"])
        if fw is not None:
            loops, f50, f99, f999 = fw
            print(f"fixed work 1 kHz ({loops} loops)   p50 {f50:6.1f}  p99 {f99:8.1f}  p99.9 {f999:8.1f} us "
                  f"(pure Python, the emulator's median; SCHED_FIFO, cpu_dma_latency 0)")
            print(f"ratio emulator compute / fixed work: p50 {ec['median_us'] / f50:.2f}  p99 "
                  f"{ec['p99_us'] / f99:.2f}")
    if args.pieces:
        cycle_pieces()
    return 0


def _find(d, key):
    """The first dict value under ``key`` anywhere in a nested summary."""
    if isinstance(d, dict):
        if key in d and isinstance(d[key], dict):
            return d[key]
        for v in d.values():
            r = _find(v, key)
            if r:
                return r
    return None


if __name__ == "__main__":
    sys.exit(main())
